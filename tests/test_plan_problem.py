"""The grasping problem (paper Sec. III-B/C): grasp conditions, window, references."""

import numpy as np
import pytest
from plan_fixtures import hook_start, short_task, straight_forecast

from groundstation.errors import ConfigError
from groundstation.plan.forecast import grasp_targets, wrap_angle
from groundstation.plan.problem import build_problem


@pytest.mark.parametrize(
    ("payload_yaw", "expected_yaw", "relative_direction"),
    [
        (0.3, 0.3, 0.3),  # body x within 90° of the velocity: approach along body x
        (-1.2, -1.2, -1.2),
        (2.5, 2.5 - np.pi / 2, 2.5 - np.pi / 2),  # body x backwards: from the side (eq. 9)
        (-2.5, -2.5 + np.pi / 2, -2.5 + np.pi / 2),
    ],
)
def test_grasp_conditions_of_both_branches(payload_yaw, expected_yaw, relative_direction):
    forecast = straight_forecast(1.0, speed=0.6, yaw=payload_yaw)
    yaw, velocity = grasp_targets(forecast, zeta=0.5)
    np.testing.assert_allclose(wrap_angle(yaw - expected_yaw), 0.0, atol=1e-12)
    relative = velocity - forecast.velocity
    np.testing.assert_allclose(np.linalg.norm(relative, axis=1), 0.5 * 0.6)
    direction = np.arctan2(relative[:, 1], relative[:, 0])
    np.testing.assert_allclose(wrap_angle(direction - relative_direction), 0.0, atol=1e-12)


def test_window_and_duration_are_rounded_to_the_grid():
    assert short_task(window_s=(3.22, 4.79), duration_s=8.01).grid() == (64, 96, 160)


def test_references_follow_the_three_phases():
    task = short_task()
    forecast = straight_forecast(task.duration_s)
    problem = build_problem(task, forecast, hook_start())
    lo, hi = problem.window
    # the rod end is referenced where, hanging, it puts the cup on the loop: the payload moves
    # along +x with yaw 0, so the rod end is above it and behind by the cup's forward offset
    forward, _, up = task.hook_cup_m
    cup_offset = np.array([forward, 0.0, up])
    k = lo - 1  # phase 1: the payload, delayed by T_d steps
    np.testing.assert_allclose(
        problem.state_reference[k, 0:3], forecast.position[k - task.delay_steps] - cup_offset
    )
    k = lo + 3  # phase 2: the payload itself, at the grasp velocity
    np.testing.assert_allclose(problem.state_reference[k, 0:3], forecast.position[k] - cup_offset)
    np.testing.assert_allclose(problem.state_reference[k, 3:6], problem.grasp_velocity[k])
    np.testing.assert_allclose(problem.state_reference[hi, 0:3], task.target_position_m)
    hook, payload = problem.params.hook.hook_mass, task.payload_mass_kg
    g = problem.params.gravity
    assert problem.input_reference[0, 0] == pytest.approx((0.605 + hook) * g)
    assert problem.input_reference[-1, 0] == pytest.approx((0.605 + hook + payload) * g)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"window_s": (8.5, 9.0)}, "T_g_hi < T_f"),  # refused by the task itself
        ({"window_s": (0.01, 2.0)}, "on the grid"),  # opens before the first step
    ],
)
def test_malformed_tasks_are_refused(changes, message):
    with pytest.raises(ConfigError, match=message):
        task = short_task(**changes)
        build_problem(task, straight_forecast(task.duration_s), hook_start())


def test_short_forecast_is_refused():
    with pytest.raises(ConfigError, match="forecast: need 161 points"):
        build_problem(short_task(), straight_forecast(4.0), hook_start())


def test_replan_problem_shrinks_the_window_and_holds_the_tail():
    task = short_task()
    elapsed = 20
    forecast = straight_forecast(task.duration_s).shifted(elapsed)
    problem = build_problem(task, forecast, hook_start(), elapsed_steps=elapsed)
    assert problem.window == (64 - elapsed, 96 - elapsed)
    assert problem.horizon == 160 and problem.active_horizon == 140
    np.testing.assert_allclose(problem.grasp_position[-1], forecast.position[-1])
