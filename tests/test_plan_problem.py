"""The grasping problem (paper Sec. III-B/C): grasp conditions, window, references."""

from dataclasses import replace

import numpy as np
import pytest
from plan_fixtures import hook_start, short_task, straight_forecast

from groundstation.config.mission_file import parse_mission, shipped_missions
from groundstation.errors import ConfigError
from groundstation.geometry import wrap_angle
from groundstation.model.params import ActuatorLimits, AerialManipulator
from groundstation.plan.forecast import approach_turn, grasp_targets
from groundstation.plan.problem import GraspTask, build_problem
from groundstation.plan.torque_bounds import torque_limits
from groundstation.plan.transcription import KAPPA, NX, NZ, transcribe


@pytest.mark.parametrize(
    ("approach", "payload_yaw", "expected_yaw"),
    [
        # body x within 90° of the velocity: along body x, whichever the approach
        ("loop_axis", 0.3, 0.3),
        ("loop_axis", -1.2, -1.2),
        ("paper", 0.3, 0.3),
        ("paper", -1.2, -1.2),
        # body x backwards (|ψ̄_p| > π/2): the paper comes from the side, ϑ = sgn(ψ̄_p)·π/2 ...
        ("paper", 2.5, 2.5 - np.pi / 2),
        ("paper", -2.5, -2.5 + np.pi / 2),
        # ... the loop-axis variant along the payload's x axis from its front, ϑ = sgn(ψ̄_p)·π
        ("loop_axis", 2.5, 2.5 - np.pi),
        ("loop_axis", -2.5, -2.5 + np.pi),
    ],
)
def test_grasp_conditions_of_both_branches(approach, payload_yaw, expected_yaw):
    forecast = straight_forecast(1.0, speed=0.6, yaw=payload_yaw)  # moving along +x
    turn = approach_turn(forecast, slice(None), approach)
    yaw, velocity = grasp_targets(forecast, zeta=0.5, turn=turn)
    np.testing.assert_allclose(wrap_angle(yaw - expected_yaw), 0.0, atol=1e-12)
    relative = velocity - forecast.velocity
    np.testing.assert_allclose(np.linalg.norm(relative, axis=1), 0.5 * 0.6)
    # the relative velocity points along the hook's heading ψ_r
    direction = np.arctan2(relative[:, 1], relative[:, 0])
    np.testing.assert_allclose(wrap_angle(direction - expected_yaw), 0.0, atol=1e-12)
    if approach == "loop_axis":  # along the payload's body x axis, +x or −x
        body_x = np.array([np.cos(payload_yaw), np.sin(payload_yaw)])
        along = relative[:, :2] @ body_x / np.linalg.norm(relative[:, :2], axis=1)
        np.testing.assert_allclose(np.abs(along), 1.0, atol=1e-12)


@pytest.mark.parametrize(("speed", "zeta"), [(0.5, 1.0), (0.75, 1.0), (0.8, 1.2), (0.95, 1.4)])
def test_a_speed_schedule_of_zeta_sets_the_relative_speed(speed, zeta):
    forecast = straight_forecast(1.0, speed=speed, yaw=0.3)
    turn = approach_turn(forecast, slice(None), "loop_axis")
    _, velocity = grasp_targets(forecast, zeta=((0.75, 1.0), (0.85, 1.4)), turn=turn)
    relative = np.linalg.norm(velocity - forecast.velocity, axis=1)
    np.testing.assert_allclose(relative, zeta * speed, rtol=1e-9)


def test_one_branch_per_plan_when_the_payload_sways_across_ninety_degrees():
    """A payload at about 90° on a swaying trailer: ψ̄_p crosses ±π/2 back and forth.

    Eq. (9)'s branch is taken once, from the window's mean angle, so ψ_r follows the
    payload's yaw without jumps, and the problem's references with it; a replan's ϑ given
    in keeps the previous plan's branch even when the window's mean now picks the other.
    """
    task = short_task()
    base = straight_forecast(task.duration_s, speed=0.6)
    sway = 0.2 * np.sin(2 * np.pi * base.times / 0.7)
    forecast = replace(base, yaw=-np.pi / 2 + 0.05 + sway)
    angles = forecast.velocity_angle
    assert np.any(np.abs(angles) > np.pi / 2) and np.any(np.abs(angles) < np.pi / 2)
    problem = build_problem(task, forecast, hook_start())
    assert problem.approach_turn == 0.0  # the mean, about −π/2 + 0.05, is within 90°
    until_window_end = slice(0, problem.window[1])  # then the target's yaw
    yaw = problem.state_reference[until_window_end, 8]
    assert np.max(np.abs(np.diff(yaw))) < 0.5  # no jump of ϑ (π) between nodes
    np.testing.assert_allclose(problem.grasp_yaw[: len(forecast.yaw)], forecast.yaw, atol=1e-12)
    flipped = replace(base, yaw=forecast.yaw - 0.1)  # the mean is now beyond 90°
    assert abs(approach_turn(flipped, slice(None))) == pytest.approx(np.pi)
    kept = build_problem(task, flipped, hook_start(), turn=problem.approach_turn)
    assert kept.approach_turn == 0.0
    assert np.max(np.abs(np.diff(kept.state_reference[until_window_end, 8]))) < 0.5


def test_the_lift_raises_the_grasp_velocity_and_nothing_else():
    """v_r gains the lift upward; its level part and ψ_r are eq. (9)'s."""
    forecast = straight_forecast(1.0, speed=0.8, yaw=2.0)
    turn = approach_turn(forecast, slice(None), "loop_axis")
    level_yaw, level = grasp_targets(forecast, zeta=1.0, turn=turn)
    yaw, lifted = grasp_targets(forecast, zeta=1.0, turn=turn, lift=0.15)
    np.testing.assert_array_equal(yaw, level_yaw)
    np.testing.assert_array_equal(lifted[:, :2], level[:, :2])
    np.testing.assert_allclose(lifted[:, 2] - level[:, 2], 0.15)
    task = short_task(lift_m_s=0.15)
    problem = build_problem(task, straight_forecast(task.duration_s, speed=0.8), hook_start())
    np.testing.assert_allclose(problem.grasp_velocity[:, 2], 0.15)


def test_mission_file_sets_the_lift_within_its_range():
    text = shipped_missions()["rough_terrain"].read_text()
    assert "lift_m_s" not in text
    assert GraspTask.from_mission(parse_mission(text)).lift_m_s == 0.15  # the default
    level = text.replace("zeta = 1.0\n", "zeta = 1.0\nlift_m_s = 0\n")
    assert GraspTask.from_mission(parse_mission(level)).lift_m_s == 0.0
    steep = text.replace("zeta = 1.0\n", "zeta = 1.0\nlift_m_s = 0.8\n")
    with pytest.raises(ConfigError, match=r"grasp\.lift_m_s: out of range"):
        parse_mission(steep)


def test_unknown_approach_is_refused():
    with pytest.raises(ValueError, match="approach must be one of"):
        approach_turn(straight_forecast(1.0), slice(None), approach="sideways")
    with pytest.raises(ConfigError, match="approach must be one of"):
        short_task(approach="sideways")


def test_mission_file_chooses_the_approach():
    text = shipped_missions()["flight_1"].read_text()
    assert GraspTask.from_mission(parse_mission(text)).approach == "loop_axis"
    default = text.replace('approach = "loop_axis"\n', "")
    assert not any(line.startswith("approach") for line in default.splitlines())  # optional ...
    assert GraspTask.from_mission(parse_mission(default)).approach == "loop_axis"  # ... default
    paper = text.replace('approach = "loop_axis"', 'approach = "paper"')
    assert GraspTask.from_mission(parse_mission(paper)).approach == "paper"
    wrong = text.replace('approach = "loop_axis"', 'approach = "sideways"')
    with pytest.raises(ConfigError, match=r"grasp\.approach: unknown value 'sideways'"):
        parse_mission(wrong)


def test_torque_bounds_come_from_the_rotors():
    params = AerialManipulator()
    roll, pitch, yaw = torque_limits(params)
    assert roll == pitch == pytest.approx(0.3)  # the rotors give more; torque_max caps it
    k, hover = params.quadrotor.yaw_torque_per_thrust, params.hover_thrust(0.01)
    assert 0.8 * k * hover < yaw < k * hover  # ≈ 0.032 N m: no rotor thrust below zero
    unclamped = AerialManipulator(limits=ActuatorLimits(torque_max=(9.0, 9.0, 9.0)))
    roll, pitch, _ = torque_limits(unclamped)
    quad = params.quadrotor
    assert 0.4 < roll < quad.rotor_y * hover  # both pairs cannot carry it all (pitch stays 0)
    assert pitch == pytest.approx(quad.rotor_x_front * hover)  # all thrust on the front pair
    task = short_task()
    problem = build_problem(task, straight_forecast(task.duration_s), hook_start())
    transcription = transcribe(task)
    lbw, ubw = transcription.bounds(problem, 70)
    _, inputs_lo = transcription.split(lbw)
    _, inputs_hi = transcription.split(ubw)
    np.testing.assert_allclose(inputs_hi[0, 1:4], torque_limits(params))
    np.testing.assert_allclose(inputs_lo[0, 1:4], -np.array(torque_limits(params)))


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
    # until the grasp (κ = 1) the cup waits behind the loop along the approach (+x here)
    assert task.phase2_standoff_m > 0.03  # clear of the loop: the J reaches 30 mm ahead
    np.testing.assert_allclose(problem.approach_offset[k], [-task.phase2_standoff_m, 0, 0])
    outside = np.r_[0:lo, hi : problem.horizon]  # in phase 2 alone
    np.testing.assert_array_equal(problem.approach_offset[outside], 0.0)
    paper = build_problem(replace(task, phase2_standoff_m=0.0), forecast, hook_start())
    np.testing.assert_array_equal(paper.approach_offset, 0.0)
    np.testing.assert_array_equal(paper.state_reference, problem.state_reference)
    np.testing.assert_allclose(problem.state_reference[hi, 0:3], task.target_position_m)
    hook, payload = problem.params.hook.hook_mass, task.payload_mass_kg
    g = problem.params.gravity
    # u_r without the payload on every node: the stage adds its weight through κ
    np.testing.assert_allclose(problem.input_reference[:, 0], (0.605 + hook) * g)
    transcription = transcribe(task, problem.params)
    stage, p = transcription.stages.cost, transcription.parameters(problem)[hi]
    z = np.zeros(NZ)
    z[:16] = problem.state_reference[hi]
    for kappa, thrust in ((1.0, (0.605 + hook) * g), (0.0, (0.605 + hook + payload) * g)):
        z[KAPPA], z[NX] = kappa, thrust  # hovering with what is carried costs nothing
        assert float(stage(z, p)) == pytest.approx(0.0, abs=1e-9)
        z[NX] = thrust + 0.1
        assert float(stage(z, p)) == pytest.approx(task.input_weights[0] * 0.01)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"window_s": (8.5, 9.0)}, "T_g_hi < T_f"),  # refused by the task itself
        ({"window_s": (0.01, 2.0)}, "on the grid"),  # opens before the first step
        ({"phase2_standoff_m": -0.01}, "phase2_standoff_m must be finite and ≥ 0"),
        ({"calm_weight": -1.0}, "calm_weight must be finite and ≥ 0"),
        ({"lift_m_s": float("nan")}, "lift_m_s must be finite and ≥ 0"),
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


def test_phase_1_waits_behind_the_loop_on_its_approach_axis_or_on_the_path():
    """A payload yawed 80° on the trailer is threaded along its body x axis, 80° from its
    path: Phase 1 waits |v_p|·T_d behind the loop on that axis (the default), or, as the
    paper has it, where the payload was T_d steps earlier, behind it on its path."""
    task = short_task()
    yaw = np.deg2rad(80.0)
    forecast = straight_forecast(task.duration_s, speed=0.5, yaw=yaw)
    problem = build_problem(task, forecast, hook_start())
    assert problem.approach_turn == 0.0  # body x within 90° of the velocity
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    forward, _, up = task.hook_cup_m
    rod_end = forecast.position - forward * heading - [0.0, 0.0, up]
    k = problem.window[0] - 1
    behind = 0.5 * task.delay_steps * task.step_s  # 0.25 m
    np.testing.assert_allclose(problem.state_reference[k, 0:3], rod_end[k] - behind * heading)
    np.testing.assert_allclose(problem.state_reference[k, 8], yaw)
    paper = build_problem(replace(task, phase1_behind="path"), forecast, hook_start())
    np.testing.assert_allclose(paper.state_reference[k, 0:3], rod_end[k - task.delay_steps])
    # the two waiting points are 0.25 m behind the loop, 80° apart
    gap = problem.state_reference[k, 0:3] - paper.state_reference[k, 0:3]
    assert np.linalg.norm(gap) == pytest.approx(2 * behind * np.sin(np.deg2rad(40.0)))
    with pytest.raises(ConfigError, match="phase1_behind"):
        replace(task, phase1_behind="ahead")
