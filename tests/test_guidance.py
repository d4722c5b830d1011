"""Terminal guidance: the shift the station sends, the drone's SHIFT command and its filter."""

import numpy as np
import pytest

from drivers.crazyflie.commands import ShiftCommand, decode_command, encode_command
from drivers.errors import ProtocolError
from groundstation.control.shift_response import ShiftResponse
from groundstation.errors import ConfigError
from groundstation.mission.guidance import (
    GuidanceSettings,
    GuidanceState,
    grasp_missed,
    in_window,
    next_shift,
    predicted_displacement,
)
from groundstation.plan.forecast import PayloadForecast

SETTINGS = GuidanceSettings(window_s=2.0)


def straight_forecast(speed=0.5, duration=10.0, step=0.05):
    times = np.arange(0.0, duration + step / 2, step)
    position = np.column_stack([speed * times, np.zeros_like(times), np.full_like(times, 0.2)])
    velocity = np.tile([speed, 0.0, 0.0], (len(times), 1))
    return PayloadForecast(times, position, velocity, np.zeros_like(times))


def test_the_displacement_is_the_fresh_forecast_against_the_plans_at_the_grasp():
    plan = straight_forecast()  # the plan started at 100 s, its grasp at 9 s
    fresh = straight_forecast(speed=0.52)  # measured at 107 s: 2 s before the grasp
    fresh = PayloadForecast(
        fresh.times, fresh.position + np.array([3.5, 0.01, 0.0]), fresh.velocity, fresh.yaw
    )
    moved = predicted_displacement(fresh, 107.0, plan, 100.0, 9.0, SETTINGS)
    assert moved == pytest.approx([0.52 * 2.0 - 0.5 * 2.0, 0.01, 0.0])

    def ahead_by(metres):
        moved = plan.position + np.array([metres, 0.0, 0.0])
        return PayloadForecast(plan.times, moved, plan.velocity, plan.yaw)

    far = predicted_displacement(ahead_by(0.2), 100.0, plan, 100.0, 9.0, SETTINGS)
    assert far == pytest.approx([SETTINGS.limit_m, 0.0, 0.0])  # clipped
    diverged = predicted_displacement(ahead_by(0.3), 100.0, plan, 100.0, 9.0, SETTINGS)
    assert diverged is None  # beyond believable_m: the twin has diverged


def pendulum_response():
    """A response like the hook's: ~0 in the last 0.4 s, 1.7 at 1.3 s, 1 long before."""
    ahead = np.array([0.0, 0.4, 0.8, 1.3, 2.0, 3.0])
    gain = np.array([0.0, 0.02, 0.7, 1.7, 0.9, 1.0])
    return ShiftResponse(ahead, gain[:, None, None] * np.eye(3))


def test_the_asked_shift_allows_for_the_pendulum_and_stops_where_the_hook_cannot_follow():
    response = pendulum_response()
    goal = np.array([0.03, -0.02, 0.01])
    settings = GuidanceSettings(window_s=2.5, smoothing_s=0.0)
    state = next_shift(GuidanceState(3), response, 1.3, goal, 0.02, settings)
    assert state.asked == pytest.approx(goal / 1.7, rel=1e-3)  # not the whole displacement
    assert state.committed == pytest.approx(goal, rel=1e-3)
    again = next_shift(state, response, 1.28, goal, 0.02, settings)
    assert again.asked == pytest.approx(state.asked, abs=1e-5)  # nothing left to ask
    late = next_shift(state, response, 0.3, 2 * goal, 0.02, settings)
    assert late.asked == pytest.approx(state.asked)  # too late to move the cup: nothing asked
    clipped = next_shift(GuidanceState(3), response, 1.0, 10 * goal, 0.02, settings)
    assert np.max(np.abs(clipped.asked)) == pytest.approx(settings.limit_m)
    assert clipped.committed == pytest.approx(response.at(1.0) @ clipped.asked)


def test_the_goal_is_low_passed():
    settings = GuidanceSettings(window_s=2.5, smoothing_s=0.25)
    first = next_shift(GuidanceState(1), pendulum_response(), 2.0, [0.02, 0, 0], 1.0, settings)
    assert first.goal == pytest.approx([0.02, 0, 0])  # the first displacement as it is
    second = next_shift(first, pendulum_response(), 1.98, [0.0, 0, 0], 0.02, settings)
    assert second.goal[0] == pytest.approx(0.02 * np.exp(-0.02 / 0.25))


def test_the_window_and_the_miss():
    assert not in_window(6.9, 9.0, SETTINGS) and in_window(7.0, 9.0, SETTINGS)
    assert not in_window(9.01, 9.0, SETTINGS)
    assert not in_window(8.0, 9.0, GuidanceSettings(window_s=0.0))
    assert not grasp_missed(9.2, 9.0, False, True, SETTINGS)  # too soon
    assert grasp_missed(9.3, 9.0, False, True, SETTINGS)  # the loop out of reach
    assert not grasp_missed(9.3, 9.0, False, False, SETTINGS)  # in the hook, not lifted yet
    assert grasp_missed(11.5, 9.0, False, False, SETTINGS)  # never lifted
    assert not grasp_missed(20.0, 9.0, True, True, SETTINGS)
    with pytest.raises(ConfigError, match="period_s"):
        GuidanceSettings(period_s=0.0)


def test_the_shift_command_round_trips_and_refuses_bad_bytes():
    command = ShiftCommand(7, 12, (0.01, -0.02, 0.0), True)
    raw = encode_command(command)
    assert len(raw) == 19
    decoded = decode_command(raw, from_drone=False)
    assert decoded.plan_id == 12 and decoded.unloaded
    assert decoded.shift == pytest.approx(command.shift)
    with pytest.raises(ProtocolError):
        decode_command(raw[:-1] + b"\x07", from_drone=False)  # unknown flags
    with pytest.raises(ProtocolError):
        encode_command(ShiftCommand(1, 1, (float("nan"), 0.0, 0.0)))
