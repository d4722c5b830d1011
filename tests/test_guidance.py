"""Terminal guidance: the shift the station sends, the drone's SHIFT command and its filter."""

import numpy as np
import pytest

from drivers.crazyflie.commands import ShiftCommand, decode_command, encode_command
from drivers.errors import ProtocolError
from groundstation.errors import ConfigError
from groundstation.mission.guidance import (
    GuidanceSettings,
    grasp_missed,
    in_window,
    reference_shift,
)
from groundstation.plan.forecast import PayloadForecast

SETTINGS = GuidanceSettings(window_s=2.0)  # on (off by default)


def straight_forecast(speed=0.5, duration=10.0, step=0.05):
    times = np.arange(0.0, duration + step / 2, step)
    position = np.column_stack([speed * times, np.zeros_like(times), np.full_like(times, 0.2)])
    velocity = np.tile([speed, 0.0, 0.0], (len(times), 1))
    return PayloadForecast(times, position, velocity, np.zeros_like(times))


def test_the_shift_is_the_loop_deviation_now_plus_its_drift_to_the_grasp():
    forecast = straight_forecast()
    ring = np.array([0.5 * 8.0 + 0.02, -0.01, 0.2])  # 2 cm ahead, 1 cm aside at t = 8 s
    velocity = np.array([0.5, 0.02, 0.0])  # drifting aside at 2 cm/s
    shift = reference_shift(forecast, 8.0, 9.0, ring, velocity, SETTINGS)
    assert shift == pytest.approx([0.02, -0.01 + 0.5 * 0.02 * 0.3, 0.0])  # horizon 0.3 s
    on_plan = reference_shift(forecast, 8.0, 9.0, [4.0, 0.0, 0.2], [0.5, 0, 0], SETTINGS)
    assert on_plan == pytest.approx(np.zeros(3))


def test_the_shift_is_clipped():
    shift = reference_shift(straight_forecast(), 8.0, 9.0, [5.0, 1.0, 0.2], [0.5, 0, 0], SETTINGS)
    assert np.max(np.abs(shift)) == pytest.approx(SETTINGS.limit_m)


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
