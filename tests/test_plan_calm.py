"""The calm grasp: the planner grasps where the forecast has the loop moving smoothly.

A straight forecast whose loop bobs up and down over part of the window (the trailer on a
rough patch): without the calm penalty the planner grasps inside the patch, with it beside
the patch; a replan that learns of the patch late moves its grasp out of it when asked to
search the node again, and keeps it otherwise.
"""

from dataclasses import replace

import numpy as np
import pytest
from plan_fixtures import STEP, hook_start, short_task, straight_forecast

from groundstation.plan.planner import GraspPlanner
from groundstation.plan.problem import CALM_AFTER_S, CALM_BEFORE_S, loop_roughness

PATCH_S = (2.9, 3.8)
"""Where the loop bobs [s of the forecast]: over the first grasp the planner chooses alone."""
BOB_M, BOB_HZ = 0.015, 2.0
"""Amplitude [m] and frequency [Hz] of the bobbing: 2.4 m/s² peak acceleration."""
CALM_WEIGHT = 20.0
"""The tests' calm weight [s⁴/m²]: forty times the default, so that this mild patch outweighs
J's rise away from its least node on the short task (the mechanism is tested here, the
default's calibration on the campaigns)."""


def bobbing(forecast):
    """``forecast`` with its loop bobbing vertically over :data:`PATCH_S`."""
    t = forecast.times
    inside = (t >= PATCH_S[0]) & (t <= PATCH_S[1])
    w = 2 * np.pi * BOB_HZ
    window = np.where(inside, np.sin(np.pi * (t - PATCH_S[0]) / (PATCH_S[1] - PATCH_S[0])), 0.0)
    position, velocity = forecast.position.copy(), forecast.velocity.copy()
    position[:, 2] += BOB_M * window * np.sin(w * t)
    velocity[:, 2] += BOB_M * window * w * np.cos(w * t)  # the envelope's slope left out
    return replace(forecast, position=position, velocity=velocity)


def test_roughness_is_zero_on_a_straight_path_and_peaks_over_the_patch():
    flat = straight_forecast(8.0)
    assert np.allclose(loop_roughness(flat.position, STEP), 0.0, atol=1e-9)
    rough = loop_roughness(bobbing(flat).position, STEP)
    t = flat.times
    assert rough[(t > PATCH_S[0] + 0.3) & (t < PATCH_S[1])].min() > 0.5
    # a node sees CALM_AFTER_S ahead and CALM_BEFORE_S back
    assert rough[t < PATCH_S[0] - CALM_AFTER_S - STEP].max() < 1e-9
    assert rough[(t > PATCH_S[1]) & (t < PATCH_S[1] + CALM_BEFORE_S - STEP)].min() > 0
    assert rough[t > PATCH_S[1] + CALM_BEFORE_S + STEP].max() < 1e-9


@pytest.fixture(scope="module")
def planners():
    return GraspPlanner(short_task(calm_weight=0.0)), GraspPlanner(
        short_task(calm_weight=CALM_WEIGHT)
    )


def test_the_calm_penalty_moves_the_grasp_off_the_rough_patch(planners):
    alone, calm = planners
    forecast = bobbing(straight_forecast(8.0))
    first = alone.plan(forecast, hook_start())
    chosen = calm.plan(forecast, hook_start())
    assert first.success and chosen.success
    rough = first.problem.roughness
    print(f"\ngrasp node {first.grasp_index} (roughness {rough[first.grasp_index]:.2f}) → "
          f"{chosen.grasp_index} ({rough[chosen.grasp_index]:.2f})")  # fmt: skip
    assert rough[first.grasp_index] > 0.5  # the test means something: J alone picks the patch
    assert rough[chosen.grasp_index] < 0.5 * rough[first.grasp_index]
    penalty = chosen.problem.node_penalty  # the calm task's; the first's is zero
    assert chosen.objective + penalty(chosen.grasp_index) < (
        first.objective + penalty(first.grasp_index)
    )


@pytest.mark.parametrize("rechoose", [False, True])
def test_a_replan_far_from_the_grasp_moves_it_off_a_patch_learnt_late(planners, rechoose):
    _, calm = planners
    smooth = straight_forecast(8.0)
    plan = calm.plan(smooth, hook_start())
    elapsed = 8
    forecast = bobbing(smooth).shifted(elapsed)
    state = plan.states[elapsed, :16]
    replanned = calm.replan(plan, elapsed, forecast, state, iterations=12, rechoose=rechoose)
    assert replanned.success, replanned.message
    rough = replanned.problem.roughness
    kept = plan.grasp_index - elapsed
    if not rechoose:
        assert replanned.grasp_index == kept
        return
    print(f"\nreplan: {replanned.message}; roughness {rough[kept]:.2f} → "
          f"{rough[replanned.grasp_index]:.2f}")  # fmt: skip
    assert rough[kept] > 0.5
    assert rough[replanned.grasp_index] < 0.5 * rough[kept]
    assert replanned.grasp_index * STEP >= calm.options.rechoose_least_ahead_s - 1e-9
    assert "grasp moved" in replanned.message
