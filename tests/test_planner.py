"""The planner: one grasp in the window, SQP against IPOPT, infeasible tasks, replanning."""

from dataclasses import replace

import numpy as np
import pytest
from plan_fixtures import circle_forecast, hook_start, short_task, straight_forecast

from groundstation.errors import ConfigError
from groundstation.geometry import wrap_angle
from groundstation.plan.planner import GraspPlanner
from groundstation.plan.solve import PlanStatus, judge
from groundstation.plan.transcription import EPSILON, KAPPA


@pytest.fixture(scope="module")
def planner() -> GraspPlanner:
    return GraspPlanner(short_task())


@pytest.fixture(scope="module")
def plan(planner):
    return planner.plan(straight_forecast(8.0), hook_start())


def assert_one_grasp_within_tolerances(plan):
    assert plan.status is PlanStatus.SOLVED, plan.message
    assert plan.max_gap < 1e-6 and plan.max_complementarity < 1e-6
    lo, hi = plan.problem.window
    k = plan.grasp_index
    assert lo <= k <= hi
    epsilon = plan.inputs[:, EPSILON]
    assert epsilon[k] == pytest.approx(1.0, abs=1e-9)
    assert np.count_nonzero(epsilon > 1e-9) == 1
    kappa = plan.states[:, KAPPA]
    assert np.all(kappa[: k + 1] > 1 - 1e-9) and np.all(kappa[k + 1 :] < 1e-9)
    position, velocity, yaw = plan.grasp_errors()
    assert position < 0.01 and velocity < 0.05 and yaw < np.deg2rad(2)


def test_plan_grasps_once_inside_the_window(planner, plan):
    assert_one_grasp_within_tolerances(plan)
    lbw, ubw = planner.transcription.bounds(plan.problem, plan.grasp_index)
    w = planner.transcription.join(plan.states, plan.inputs)
    assert np.all(w >= lbw - 1e-9) and np.all(w <= ubw + 1e-9)
    print(
        f"\nsqp: grasp at {plan.grasp_time_s:.2f} s, J = {plan.objective:.4f}, "
        f"{plan.iterations} iterations, {plan.solve_time_s:.2f} s ({plan.message})"
    )


def test_sqp_and_ipopt_agree(planner, plan):
    reference = planner.reference_plan(straight_forecast(8.0), hook_start(), plan.grasp_index)
    assert reference.status is PlanStatus.SOLVED, reference.message
    assert reference.grasp_index == plan.grasp_index
    assert reference.objective == pytest.approx(plan.objective, rel=0.005)
    print(
        f"\nipopt: J = {reference.objective:.4f} against sqp {plan.objective:.4f}, "
        f"{reference.solve_time_s:.2f} s against {plan.solve_time_s:.2f} s"
    )


@pytest.mark.parametrize(
    ("approach", "turn"),
    [("loop_axis", np.pi), ("paper", np.pi / 2)],
)
def test_payload_facing_backwards_is_grasped_on_the_chosen_axis(planner, approach, turn):
    """The second branch of eq. (9): |ψ̄_p| > π/2, so ψ_r = ψ_p − ϑ with ϑ = sgn(ψ̄_p)·turn:
    along the payload's x axis from its front (loop_axis), or from the side (paper)."""
    if approach != planner.task.approach:
        planner = GraspPlanner(short_task(approach=approach))
    forecast = circle_forecast(8.0, yaw_offset=2.5)
    start = hook_start((0.5, -1.2, 0.7))
    plan = planner.plan(forecast, start)
    assert_one_grasp_within_tolerances(plan)
    k = plan.grasp_index
    expected_yaw = forecast.yaw[k] - turn
    assert abs(wrap_angle(plan.states[k, 8] - expected_yaw)) < np.deg2rad(2)


@pytest.mark.parametrize(
    ("task_changes", "start", "reason"),
    [
        ({"window_s": (0.5, 0.8)}, (2.4, 2.4, 2.0), "out of reach"),
        ({"target_position_m": (4.0, 0.0, 0.5)}, (0.5, -1.0, 0.7), "target"),
    ],
)
def test_impossible_tasks_fail_with_a_reason(task_changes, start, reason):
    planner = GraspPlanner(short_task(**task_changes))
    plan = planner.plan(straight_forecast(8.0), hook_start(start))
    assert plan.status is PlanStatus.INFEASIBLE
    assert reason in plan.message
    assert plan.iterations == 0  # refused before any solve


def test_window_reaching_the_end_is_refused_before_planning():
    with pytest.raises(ConfigError, match="T_g_hi < T_f"):
        short_task(window_s=(3.0, 8.0))


def test_replan_from_a_perturbed_state_keeps_the_grasp_in_the_window(planner, plan):
    elapsed = 20
    state = plan.states[elapsed, :16].copy()
    state[0:3] += [0.03, -0.02, 0.01]
    state[3:6] += [0.05, 0.0, -0.03]
    replanned = planner.replan(plan, elapsed, straight_forecast(8.0).shifted(elapsed), state)
    assert_one_grasp_within_tolerances(replanned)
    assert replanned.grasp_index == plan.grasp_index - elapsed
    np.testing.assert_allclose(replanned.states[0, :16], state)
    print(f"\nreplan: {replanned.iterations} iterations, {replanned.solve_time_s * 1e3:.0f} ms")


def test_a_grasp_half_a_turn_off_the_loops_axis_is_not_a_plan(planner, plan):
    """sin(ψ − ψ_r) vanishes at a half turn too: the plan, judged against a loop whose axis is
    turned by π at every node, would pass with that row. The yaw row and the judge refuse it."""
    turned = replace(plan.problem, grasp_yaw=plan.problem.grasp_yaw + np.pi)
    tr = planner.transcription
    w = tr.join(plan.states, plan.inputs)
    assert judge(plan.problem, tr, w, 0, 0.0, "as solved").status is PlanStatus.SOLVED
    judged = judge(turned, tr, w, 0, 0.0, "turned")
    assert judged.status is PlanStatus.NOT_CONVERGED
    k = plan.grasp_index
    row = np.asarray(tr.stages.grasp_rows(np.append(plan.states[k], plan.inputs[k]),
                                          tr.parameters(turned)[k])).ravel()[-1]  # fmt: skip
    assert abs(row) == pytest.approx(
        2 * plan.inputs[k, EPSILON] / plan.problem.task.tolerance.yaw_rad
    )


def test_a_replan_whose_real_time_iterations_fall_short_is_solved_with_the_line_search(
    planner, plan
):
    elapsed = 20
    state = plan.states[elapsed, :16].copy()
    state[0:3] += [0.03, -0.02, 0.01]
    forecast = straight_forecast(8.0).shifted(elapsed)
    alone = planner.replan(plan, elapsed, forecast, state, iterations=1, globalized_iterations=0)
    assert alone.status is PlanStatus.NOT_CONVERGED  # one full step leaves residuals
    replanned = planner.replan(plan, elapsed, forecast, state, iterations=1)
    assert_one_grasp_within_tolerances(replanned)
    assert "with the line search" in replanned.message
    assert replanned.iterations > 1


def test_a_cold_plan_counts_the_yaw_from_its_wrapped_start(planner, plan):
    """Two turns counted on (a drone that followed the payload round the path) leave the
    yaw bound 4π no room; the cold plan starts from the same yaw wrapped, the same plan."""
    wound = hook_start()
    wound[8] += 4 * np.pi
    again = planner.plan(straight_forecast(8.0), wound)
    assert_one_grasp_within_tolerances(again)
    assert again.states[0, 8] == pytest.approx(wrap_angle(wound[8]))
    assert again.grasp_index == plan.grasp_index
    np.testing.assert_allclose(again.states[:, :8], plan.states[:, :8], atol=1e-6)
