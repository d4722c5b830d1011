"""The planner on the paper's four shipped tasks, with the twin's forecast (slow: ~1 min each)."""

import numpy as np
import pytest
from test_planner import assert_one_grasp_within_tolerances

from groundstation.config.mission_file import load_mission, shipped_missions
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan.planner import GraspPlanner
from groundstation.plan.problem import GraspTask
from groundstation.plan.solve import PlanStatus
from groundstation.scenario import Scenario


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(shipped_missions()))
def test_shipped_task_is_planned_and_matches_ipopt(name):
    mission = load_mission(shipped_missions()[name])
    scenario = Scenario.from_mission(mission)
    scenario.drive(2.0)
    forecast = scenario.forecast(mission.grasp.duration_s)
    start = scenario.drone_start_hook_state(HookedQuadrotor())
    planner = GraspPlanner(GraspTask.from_mission(mission))
    plan = planner.plan(forecast, start)
    assert_one_grasp_within_tolerances(plan)
    reference = planner.reference_plan(forecast, start, plan.grasp_index)
    assert reference.status is PlanStatus.SOLVED, reference.message
    assert reference.grasp_index == plan.grasp_index
    assert reference.objective == pytest.approx(plan.objective, rel=0.005)
    lo, hi = plan.problem.window
    print(
        f"\n{name}: grasp at {plan.grasp_time_s:.2f} s in [{lo * plan.step:.2f}, "
        f"{hi * plan.step:.2f}] s, J = {plan.objective:.3f} (ipopt {reference.objective:.3f}), "
        f"sqp {plan.solve_time_s:.1f} s, ipopt {reference.solve_time_s:.1f} s, "
        f"max rod angle {np.rad2deg(np.abs(plan.states[:, 12:14]).max()):.1f}°"
    )
