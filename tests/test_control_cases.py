"""Dynamically feasible plans for the control tests, made by simulating the model itself.

A plan here is what the planner hands over (plain arrays): nodes t_k, hook-form states ξ̃_k
(N + 1, 16), stage inputs u_k (N, 4) and the load mass per stage (N,), switching at k_g. The
states come from ``HookedQuadrotor.simulate`` under the inputs, so the plan is exactly a
trajectory of the model (RK4 at h / 10), the mass switch included.
"""

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import solve_continuous_are

from drivers.protocol.bundle import Bundle
from groundstation.bundling import bundle_stage
from groundstation.model.dynamics import HookedQuadrotor, rk4

STEP = 0.05
PAYLOAD_MASS = 0.1
SUBSTEPS = 10


@dataclass(frozen=True)
class PlanArrays:
    times: np.ndarray
    hook_states: np.ndarray
    inputs: np.ndarray
    load_masses: np.ndarray
    grasp_index: int


def _hover_gain(model: HookedQuadrotor, load_mass: float, yaw: float) -> np.ndarray:
    """Infinite-horizon LQR gain of the hook form at hover with ``yaw`` (scipy's ARE)."""
    xi = ca.SX.sym("xi", 16)
    u = ca.SX.sym("u", 4)
    f = model.hook_dynamics(xi, u, load_mass)
    jac = ca.Function("hover_jacobians", [xi, u], [ca.jacobian(f, xi), ca.jacobian(f, u)])
    hover = np.zeros(16)
    hover[8] = yaw
    a, b = (np.asarray(m) for m in jac(hover, [model.params.hover_thrust(load_mass), 0, 0, 0]))
    q = np.diag([4, 4, 4, 1, 1, 1, 1, 1, 1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    r = np.diag([5.0, 4000.0, 4000.0, 4000.0])
    p = solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ p)


def hook_target(t: float) -> tuple[np.ndarray, float]:
    """A smooth hook path [m] and yaw [rad]: 1.2 m forward, a sideways S, a yaw turn."""
    s = np.clip((t - 0.5) / 4.0, 0.0, 1.0)
    ramp = s**3 * (10 - 15 * s + 6 * s**2)
    position = np.array([1.2 * ramp, 0.4 * np.sin(np.pi * ramp) ** 2, 0.7 - 0.1 * ramp])
    return position, 0.6 * ramp


def feasible_plan(
    model: HookedQuadrotor | None = None,
    duration: float = 7.0,
    grasp_time: float = 3.5,
    payload_mass: float = PAYLOAD_MASS,
    start_yaw: float = 0.0,
) -> PlanArrays:
    """A plan from hover with the hook at 0.7 m and a mass switch at ``grasp_time`` [s].

    Inputs come from a hover LQR that steers the hook along :func:`hook_target`, evaluated
    once per stage and held (zero-order hold), so the states are exactly the RK4 trajectory
    of the model under the plan's inputs.
    """
    model = model or HookedQuadrotor()
    stages = round(duration / STEP)
    k_g = round(grasp_time / STEP)
    times = STEP * np.arange(stages + 1)
    hook_mass = model.params.hook.hook_mass
    load_masses = np.where(np.arange(stages) < k_g, hook_mass, hook_mass + payload_mass)
    gains = {m: _hover_gain(model, m, start_yaw + 0.3) for m in np.unique(load_masses)}
    stepper = rk4(model.hook_dynamics, STEP, SUBSTEPS)
    state = np.zeros(16)
    state[2] = 0.7
    state[8] = start_yaw
    states, inputs = [state], []
    for k in range(stages):
        m_l = load_masses[k]
        position, yaw = hook_target(times[k])
        target = np.zeros(16)
        target[0:3] = position
        target[8] = start_yaw + yaw
        u = np.array([model.params.hover_thrust(m_l), 0, 0, 0]) - gains[m_l] @ (state - target)
        state = np.asarray(stepper(state, u, m_l)).ravel()
        states.append(state)
        inputs.append(u)
    return PlanArrays(times, np.array(states), np.array(inputs), load_masses, k_g)


def hover_plan(model: HookedQuadrotor, duration: float) -> PlanArrays:
    """Hover with the hook alone: constant state and input, no mass switch."""
    stages = round(duration / STEP)
    load = model.params.hook.hook_mass
    xi = np.zeros(16)
    xi[2] = 1.1 + model.params.hook.length
    hook_states = np.tile(model.hook_state(xi), (stages + 1, 1))
    inputs = np.tile([model.params.hover_thrust(load), 0.0, 0.0, 0.0], (stages, 1))
    return PlanArrays(STEP * np.arange(stages + 1), hook_states, inputs, np.full(stages, load), 0)


def make_bundle(reference, schedule, plan_id: int = 7) -> Bundle:
    """The bundle the station would upload (its own builder), with the drivers' default,
    tight fitting tolerances. Plan times must start at 0 (the bundle's clock)."""
    bundle, _ = bundle_stage(
        reference, schedule, plan_id, 0.0, reference_tolerance=1e-3, gain_tolerance=2e-3
    )
    return bundle


def test_feasible_plan_swings_the_rod_and_switches_mass_once():
    model = HookedQuadrotor()
    plan = feasible_plan(model)
    xi = np.array([model.drone_state(x) for x in plan.hook_states])
    swing = np.rad2deg(np.max(np.abs(xi[:, 12:14])))
    tilt = np.rad2deg(np.max(np.abs(xi[:, 6:8])))
    drift = np.max(np.linalg.norm(xi[:, 0:3] - xi[0, 0:3], axis=1))
    print(f"\nfeasible plan: rod swing {swing:.1f}°, tilt {tilt:.1f}°, drift {drift:.2f} m")
    assert swing > 3.0 and tilt > 2.0
    assert drift < 3.0
    assert np.count_nonzero(np.diff(plan.load_masses)) == 1
    assert plan.load_masses[plan.grasp_index] > plan.load_masses[plan.grasp_index - 1]
