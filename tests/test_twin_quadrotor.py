"""Tests of the quadrotor part: mixer, inertia, universal joint and motor lag."""

import mujoco
import numpy as np
import pytest
from rotor_fixtures import thrusts_for

from groundstation.geometry import rod_angles, rod_direction
from groundstation.model.params import HookRod, Quadrotor
from groundstation.model.rotors import allocation_matrix
from groundstation.twin.parts_quadrotor import quadrotor_part


def _world(gravity: float = 9.81, height: float = 1.0):
    spec = mujoco.MjSpec()
    spec.option.gravity = [0, 0, -gravity]
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    frame = spec.worldbody.add_frame(pos=[0, 0, height])
    spec.attach(quadrotor_part(), prefix="drone/", frame=frame)
    model = spec.compile()
    return model, mujoco.MjData(model)


def _set_thrusts(model, data, thrusts, settled: bool = True):
    for name, f in zip(("fl", "fr", "rr", "rl"), thrusts, strict=True):
        act = model.actuator(f"drone/thrust_{name}")
        data.ctrl[act.id] = f
        if settled:
            data.act[model.actuator_actadr[act.id]] = f


def test_the_asymmetric_frame_gives_unequal_hover_thrusts():
    """F is the sum of the thrusts, and the front rotors, nearer the CoM (0.074 m vs
    0.091 m), carry more of it."""
    quad = Quadrotor()
    hover = thrusts_for([6.0, 0, 0, 0], quad)
    assert hover.sum() == pytest.approx(6.0)
    assert hover[0] / hover[3] == pytest.approx(0.091 / 0.074)
    np.testing.assert_allclose(allocation_matrix(quad) @ hover, [6.0, 0, 0, 0], atol=1e-12)


def test_masses_and_inertia():
    model, _ = _world()
    quad, hook = Quadrotor(), HookRod()
    drone = model.body("drone/body")
    np.testing.assert_allclose(drone.mass, quad.mass)
    np.testing.assert_allclose(drone.inertia, [quad.inertia_x, quad.inertia_y, quad.inertia_z])
    rod = model.body("drone/rod")
    np.testing.assert_allclose(rod.mass, hook.hook_mass)
    np.testing.assert_allclose(rod.ipos, [0, 0, -hook.length])
    for name in ("drone/hook_x", "drone/hook_y"):
        dof = model.joint(name).dofadr[0]
        assert model.dof_damping[dof] == pytest.approx(hook.joint_damping)


@pytest.mark.parametrize(("alpha", "beta"), [(0.3, 0.0), (0.0, 0.4), (-0.25, 0.5), (0.4, -0.6)])
def test_hinges_give_paper_rod_direction(alpha, beta):
    """With the drone level, rod end − joint = L·q(α, β) of eq. (2b), and rod_angles inverts it."""
    model, data = _world()
    data.qpos[model.joint("drone/hook_x").qposadr[0]] = alpha
    data.qpos[model.joint("drone/hook_y").qposadr[0]] = beta
    mujoco.mj_forward(model, data)
    rel = data.site("drone/rod_end").xpos - data.body("drone/body").xpos
    np.testing.assert_allclose(rel, HookRod().length * rod_direction(alpha, beta), atol=1e-12)
    np.testing.assert_allclose(rod_angles(rel), (alpha, beta), atol=1e-12)


def test_hover_holds_for_one_second():
    """Mixer thrusts for (m + m_hook)·g keep drone and rod still to < 1 mm and 0.01 rad in 1 s."""
    model, data = _world()
    quad, hook = Quadrotor(), HookRod()
    _set_thrusts(model, data, thrusts_for([(quad.mass + hook.hook_mass) * 9.81, 0, 0, 0], quad))
    for _ in range(1000):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.body("drone/body").xpos, [0, 0, 1], atol=1e-3)
    assert abs(data.joint("drone/hook_x").qpos[0]) < 0.01
    assert abs(data.joint("drone/hook_y").qpos[0]) < 0.01


def test_motor_lag_is_first_order():
    """From rest, the thrust reaches 1 − e⁻¹ of a step command after one time constant."""
    model, data = _world()
    tau = Quadrotor().motor_time_constant
    _set_thrusts(model, data, [2.0] * 4, settled=False)
    for _ in range(round(tau / model.opt.timestep)):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.act, 2.0 * (1 - np.exp(-1)), rtol=1e-3)


def test_torques_accelerate_as_rigid_body():
    """Zero gravity: ω̇ = J⁻¹τ and z̈ = F/(m + m_hook) from the mixed rotor thrusts."""
    model, data = _world(gravity=0.0)
    quad, hook = Quadrotor(), HookRod()
    u = np.array([4.0, 0.02, -0.015, 0.01])
    _set_thrusts(model, data, thrusts_for(u, quad))
    mujoco.mj_forward(model, data)
    dof = model.joint("drone/free").dofadr[0]
    J = np.array([quad.inertia_x, quad.inertia_y, quad.inertia_z])
    np.testing.assert_allclose(data.qacc[dof + 3 : dof + 6], u[1:] / J, rtol=1e-3)
    assert data.qacc[dof + 2] == pytest.approx(u[0] / (quad.mass + hook.hook_mass), rel=1e-6)


def test_joint_damping_gives_the_papers_logarithmic_decrement():
    """Drone body held fixed, the hook swinging alone decays as exp(−b·t/2) (paper Sec. II).

    The paper measures b by the logarithmic decrement of exactly this experiment, so the
    hinge damping c = b·m_hook·L² must reproduce it: amplitude ratio over 10 s e^(−5b)."""
    part = quadrotor_part()
    part.delete(part.joint("free"))
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.attach(part, prefix="drone/", frame=spec.worldbody.add_frame(pos=[0, 0, 1]))
    model = spec.compile()
    data = mujoco.MjData(model)
    hinge = model.joint("drone/hook_y").qposadr[0]
    data.qpos[hinge] = 0.05
    peaks, previous, rising = [], 0.05, False
    for _ in range(12000):
        mujoco.mj_step(model, data)
        angle = data.qpos[hinge]
        if rising and angle < previous:
            peaks.append((data.time, previous))
        rising = angle > previous
        previous = angle
    (t0, a0), (t1, a1) = peaks[0], peaks[-1]
    b_measured = -2 * np.log(a1 / a0) / (t1 - t0)
    print(f"\nlog decrement: b = {b_measured:.4f} 1/s over {len(peaks)} periods")
    assert b_measured == pytest.approx(HookRod().friction, rel=0.02)
