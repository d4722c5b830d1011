"""Forecasts and tasks shared by the planner's tests: simple motions with known answers."""

import numpy as np

from groundstation.plan.forecast import PayloadForecast
from groundstation.plan.problem import GraspTask

STEP = 0.05


def straight_forecast(duration: float, speed: float = 0.5, yaw: float = 0.0) -> PayloadForecast:
    """The payload's hook point moving along +x at constant speed, 0.3 m above ground."""
    n = round(duration / STEP)
    t = np.arange(n + 1) * STEP
    position = np.column_stack([-1.0 + speed * t, np.full_like(t, -0.5), np.full_like(t, 0.3)])
    velocity = np.tile([speed, 0.0, 0.0], (n + 1, 1))
    return PayloadForecast(t, position, velocity, np.full(n + 1, yaw))


def short_task(**changes) -> GraspTask:
    values = dict(
        window_s=(3.2, 4.8),
        duration_s=8.0,
        target_position_m=(1.0, 1.0, 0.5),
        target_yaw_rad=0.0,
        zeta=1.0,
        payload_mass_kg=0.1,
    )
    values.update(changes)
    return GraspTask(**values)


def hook_start(position=(0.5, -1.0, 0.7)) -> np.ndarray:
    state = np.zeros(16)
    state[0:3] = position
    return state


def circle_forecast(
    duration: float, speed: float = 0.6, radius: float = 0.8, yaw_offset: float = 0.0
) -> PayloadForecast:
    """The hook point going anticlockwise round a circle about the origin, 0.3 m up.

    ``yaw_offset`` is the payload's yaw relative to its direction of travel.
    """
    n = round(duration / STEP)
    t = np.arange(n + 1) * STEP
    angle = -np.pi / 2 + speed * t / radius
    position = np.column_stack(
        [radius * np.cos(angle), radius * np.sin(angle), np.full_like(t, 0.3)]
    )
    velocity = speed * np.column_stack([-np.sin(angle), np.cos(angle), np.zeros_like(t)])
    return PayloadForecast(t, position, velocity, angle + np.pi / 2 + yaw_offset)


def planned_bundle_bytes(plan_id: int = 42, start_time: float = 1234.5) -> bytes:
    """The bundle the station uploads for a real plan: the planner's grasp of a payload
    passing at 0.5 m/s (``short_task``), its reference and LTV-LQR gains at 500 Hz, bundled
    with the station's tolerances (``control_stage``, ``bundle_stage``)."""
    from groundstation.bundling import bundle_stage
    from groundstation.control.lqr import Linearization, LqrWeights
    from groundstation.model.dynamics import HookedQuadrotor
    from groundstation.plan.planner import GraspPlanner
    from groundstation.stages import control_stage

    task, model = short_task(), HookedQuadrotor()
    plan = GraspPlanner(task).plan(straight_forecast(8.0), hook_start())
    assert plan.success, plan.message
    reference, schedule = control_stage(
        model, Linearization(model), LqrWeights(), plan, task.payload_mass_kg, 500.0
    )
    return bundle_stage(reference, schedule, plan_id=plan_id, start_time=start_time)[1]
