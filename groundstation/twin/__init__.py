"""The MuJoCo digital twin: scene parts, the UGV's controller and the composed world.

Modules: :mod:`.path` (reference paths), :mod:`.bodies` (physical parameters of the parts),
:mod:`.parts_quadrotor`, :mod:`.parts_ugv`, :mod:`.terrain` (scene parts built with
``mujoco.MjSpec``), :mod:`.world` (their composition), :mod:`.ugv_controller` and
:mod:`.grasp_detector`, the digital twin's payload forecast :mod:`.predictor` (its lean
MuJoCo model in :mod:`.prediction_model`, the measured state it starts from in
:mod:`.measurement`), and :mod:`.render` (a contact sheet of one lap, off-screen).
"""
