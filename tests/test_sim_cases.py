"""Station-side steps the simulation tests need: plan a mission from the world, make its bundle.

What the station does in flight (mocap → forecast → plan → reference → LQR → bundle), done
here directly on the world so the firmware tests can fly a real plan without a radio.
"""

from dataclasses import dataclass

import numpy as np
from test_control_cases import make_bundle

from drivers.protocol.bundle import Bundle
from groundstation.control.lqr import GainSchedule, Linearization, solve_lqr
from groundstation.control.reference import Reference, reference_from_plan
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan.planner import GraspPlanner
from groundstation.plan.problem import GraspTask
from groundstation.plan.solve import Plan


@dataclass(frozen=True)
class PlannedFlight:
    plan: Plan
    reference: Reference
    schedule: GainSchedule
    bundle: Bundle


def plan_from_state(scenario, model: HookedQuadrotor, drone_state, plan_id: int = 1):
    """Plan the scenario's mission from the drone-form state ``drone_state`` (16,) now."""
    mission = scenario.mission
    task = GraspTask.from_mission(mission)
    planner = GraspPlanner(task, model.params)
    forecast = scenario.forecast(task.duration_s + 1.0)
    plan = planner.plan(forecast, model.hook_state(drone_state))
    if not plan.success:
        raise RuntimeError(f"planner failed: {plan.status}: {plan.message}")
    stages = plan.inputs.shape[0]
    times = plan.step * np.arange(stages + 1)
    hook = model.params.hook.hook_mass
    masses = np.where(np.arange(stages) < plan.grasp_index, hook, hook + task.payload_mass_kg)
    reference = reference_from_plan(model, times, plan.states[:, :16], plan.inputs[:, :4], masses)
    schedule = solve_lqr(reference, Linearization(model)).schedule
    return PlannedFlight(plan, reference, schedule, make_bundle(reference, schedule, plan_id))


def test_the_bundle_reproduces_its_reference_and_gains():
    from test_control_cases import feasible_plan

    from drivers.protocol.bundle import decode_bundle, encode_bundle, gains_at, reference_at

    model = HookedQuadrotor()
    plan = feasible_plan(model)
    reference = reference_from_plan(
        model, plan.times, plan.hook_states, plan.inputs, plan.load_masses
    )
    schedule = solve_lqr(reference, Linearization(model)).schedule
    bundle = decode_bundle(encode_bundle(make_bundle(reference, schedule)))
    times = np.linspace(0.0, reference.duration, 97)
    position = max(
        np.abs(reference_at(bundle, t)[0][0:3] - reference.state(t)[0:3]).max() for t in times
    )
    gain = max(np.abs(gains_at(bundle, t) - schedule.gain(t)).max() for t in times)
    scale = np.abs(schedule.gains).max()
    print(f"\nbundle vs reference: position {position * 1e3:.3f} mm, gains {gain / scale:.2e} rel")
    assert position < 1e-3
    assert gain < 5e-3 * scale
