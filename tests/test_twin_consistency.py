"""Consistency of the MuJoCo quadrotor-with-hook part and the CasADi model (paper eq. 6).

Both start from the same state and get the same inputs u = [F, τ] for 1 s: hover plus a
seeded piecewise-constant excitation. MuJoCo's rotors lag their commands (first-order,
``Quadrotor.motor_time_constant``); the CasADi model has no motors, so it is fed the thrusts
the MuJoCo rotors actually produce, step by step, mapped to u by the allocation matrix.
What is compared is then the mechanics: rigid drone, massless rod on a universal joint with
a point mass at its end, joint friction.

Tolerance: 3 mm on the hook position and 0.5° on the rod angles over the whole second. The
remaining differences are (i) integration, MuJoCo's implicit-fast Euler at 1 ms against RK4,
an O(h) error of about 1 mm after 1 s here, (ii) the friction, applied by MuJoCo on the two
hinge rates and by the model as an internal torque on the rod's relative angular velocity,
which differ at second order in the angles, and (iii) the 1e-7 kg m² inertia that MuJoCo
needs on the rod body.
"""

import mujoco
import numpy as np
import pytest
from rotor_fixtures import thrusts_for

from groundstation.geometry import rod_angles
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.model.params import AerialManipulator
from groundstation.model.rotors import allocation_matrix
from groundstation.twin.parts_quadrotor import quadrotor_part

DURATION = 1.0
"""Length of the comparison [s]."""
STEP = 0.001
"""Physics and model step [s]."""


def _excitation(params: AerialManipulator, seed: int) -> np.ndarray:
    """Commanded u [N, N m] for every step: hover plus a new random offset every 50 ms."""
    rng = np.random.default_rng(seed)
    hover = params.hover_thrust(params.hook.hook_mass)
    n_hold = round(0.05 / STEP)
    n = round(DURATION / STEP)
    offsets = rng.normal(0.0, [0.4, 0.004, 0.004, 0.002], size=(n // n_hold + 1, 4))
    u = np.repeat(offsets, n_hold, axis=0)[:n]
    u[:, 0] += hover
    return u


@pytest.mark.parametrize("integrator", ["implicitfast", "rk4"])
def test_mujoco_quadrotor_matches_casadi_model(integrator):
    params = AerialManipulator()
    quad, hook = params.quadrotor, params.hook
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.timestep = STEP
    spec.option.gravity = [0.0, 0.0, -params.gravity]
    spec.option.integrator = {
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    }[integrator]
    frame = spec.worldbody.add_frame(pos=[0.0, 0.0, 1.0])
    spec.attach(quadrotor_part(quad, hook), prefix="drone/", frame=frame)
    model = spec.compile()
    data = mujoco.MjData(model)

    alpha0, beta0 = 0.15, -0.1
    data.joint("drone/hook_x").qpos[0] = alpha0
    data.joint("drone/hook_y").qpos[0] = beta0
    commands = _excitation(params, seed=7)
    acts = [
        model.actuator_actadr[model.actuator(f"drone/thrust_{n}").id]
        for n in ("fl", "fr", "rr", "rl")
    ]
    ctrls = [model.actuator(f"drone/thrust_{n}").id for n in ("fl", "fr", "rr", "rl")]
    data.act[acts] = thrusts_for(commands[0], quad)
    A = allocation_matrix(quad)

    applied, hook_mj, angles_mj = [], [], []
    mujoco.mj_forward(model, data)
    for u_cmd in commands:
        data.ctrl[ctrls] = thrusts_for(u_cmd, quad)
        applied.append(A @ data.act[acts])
        mujoco.mj_step(model, data)
        rod = data.site("drone/rod_end").xpos - data.body("drone/body").xpos
        hook_mj.append(data.site("drone/rod_end").xpos.copy())
        angles_mj.append(rod_angles(rod))
    applied = np.array(applied)

    xi0 = np.zeros(16)
    xi0[2] = 1.0
    xi0[12], xi0[13] = alpha0, beta0
    model_ca = HookedQuadrotor(params)
    traj = model_ca.simulate("drone", xi0, applied, hook.hook_mass, STEP)[1:]
    hook_ca = np.array([model_ca.hook_state(x)[:3] for x in traj])

    hook_err = np.linalg.norm(np.array(hook_mj) - hook_ca, axis=1)
    angle_err = np.abs(np.array(angles_mj) - traj[:, 12:14])
    travel = np.linalg.norm(hook_ca[-1] - hook_ca[0])
    swing = np.degrees(np.ptp(traj[:, 12:14], axis=0))
    print(
        f"\n{integrator}: hook moved {100 * travel:.1f} cm, rod swung {swing.round(1)} deg; "
        f"max hook error {1000 * hook_err.max():.2f} mm, max angle error "
        f"{np.degrees(angle_err.max()):.3f} deg"
    )
    assert travel > 0.05 and swing.min() > 5  # the excitation really moves things
    assert hook_err.max() < 3e-3
    assert np.degrees(angle_err.max()) < 0.5
