"""Terminal guidance: the reference shift that brings the hook to where the payload will be.

No replan arrives in the last second or two before the grasp (predict, plan, gains, bundle
and upload take about a second), yet the payload may leave its forecast by centimetres there
(a bump, a terrain part revealed late), and a grasp is won or lost by about one. So in the
last ``window_s`` before the planned grasp the station measures the payload's loop against
the flying plan's own forecast and sends the drone a shift of its reference
(:meth:`drivers.link.DroneLink.send_shift`): the loop's deviation now, plus its velocity
deviation carried ``velocity_gain`` of the way over at most ``velocity_horizon_s``, low-passed
with time constant ``smoothing_s`` (the payload rocks on the trailer over rough ground at a
few hertz: that the hook cannot chase, only the slow part of the deviation). At the planned
grasp the last shift holds (the payload is on the hook, or it is not and :func:`grasp_missed`
says so, and the drone is told to stop carrying a payload it does not hold). The firmware
slews the shift smoothly (``shift_bandwidth`` of :class:`sim_bridge.firmware.FirmwareConfig`).
"""

import math
from dataclasses import dataclass

import numpy as np

from groundstation.errors import ConfigError
from groundstation.plan.forecast import PayloadForecast


@dataclass(frozen=True)
class GuidanceSettings:
    """When and how the station shifts the flying plan.

    Attributes
    ----------
    window_s
        Guidance runs this long before the planned grasp [s]; 0 (the default) turns it off:
        in a paired lockstep comparison on 10 rough terrains it grasped 2 of 10 with a 2 s
        window against 8 of 10 without (the shift excites the rod's pendulum).
    period_s
        Least time between two shifts sent [s].
    velocity_gain, velocity_horizon_s
        Share of the loop's velocity deviation × time to the grasp (at most the horizon [s])
        added to the shift.
    smoothing_s
        Time constant of the first-order low-pass on the shift [s].
    limit_m
        Largest shift per axis [m] (the firmware clips to its own limit too).
    miss_after_s
        A grasp not seen this long after the planned one, with the loop out of the hook's
        reach, is a miss [s]: the drone is told the payload is not on the hook …
    give_up_s
        … and so is one not seen this long after the planned one, wherever the loop is [s]
        (the mocap shows a grasp once the payload is lifted, about a second after the hook
        entered the loop).
    """

    window_s: float = 0.0
    period_s: float = 0.02
    velocity_gain: float = 0.5
    velocity_horizon_s: float = 0.3
    smoothing_s: float = 0.25
    limit_m: float = 0.12
    miss_after_s: float = 0.3
    give_up_s: float = 2.5

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not 0 <= value < math.inf:
                raise ConfigError(f"GuidanceSettings.{name}: expected ≥ 0, got {value!r}")
        if self.period_s == 0 or self.miss_after_s == 0:
            raise ConfigError("GuidanceSettings: period_s and miss_after_s must be > 0")


def reference_shift(
    forecast: PayloadForecast,
    plan_time: float,
    grasp_time: float,
    ring: np.ndarray,
    ring_velocity: np.ndarray,
    settings: GuidanceSettings,
) -> np.ndarray:
    """The shift (3,) [m, world] of the flying plan at ``plan_time`` [s since its start].

    ``forecast`` is the plan's payload forecast (its times from the plan's start), ``ring``
    and ``ring_velocity`` the measured loop centre [m] and velocity [m/s] now, ``grasp_time``
    the planned grasp [s since the plan's start].
    """

    def expected(values: np.ndarray) -> np.ndarray:
        return np.array([np.interp(plan_time, forecast.times, c) for c in values.T])

    deviation = np.asarray(ring, float) - expected(forecast.position)
    drift = np.asarray(ring_velocity, float) - expected(forecast.velocity)
    ahead = min(max(0.0, grasp_time - plan_time), settings.velocity_horizon_s)
    shift = deviation + settings.velocity_gain * drift * ahead
    return np.clip(shift, -settings.limit_m, settings.limit_m)


def smoothed(previous: np.ndarray, new: np.ndarray, dt: float, settings: GuidanceSettings):
    """One step of the first-order low-pass (time constant ``smoothing_s``) over ``dt`` [s]."""
    if settings.smoothing_s == 0:
        return np.asarray(new, float)
    weight = 1.0 - math.exp(-max(dt, 0.0) / settings.smoothing_s)
    return np.asarray(previous, float) + weight * (np.asarray(new, float) - previous)


def in_window(plan_time: float, grasp_time: float, settings: GuidanceSettings) -> bool:
    """Whether ``plan_time`` [s] lies in the guidance window before ``grasp_time`` [s]."""
    return settings.window_s > 0 and grasp_time - settings.window_s <= plan_time <= grasp_time


def grasp_missed(
    plan_time: float,
    grasp_time: float,
    grasped: bool,
    out_of_reach: bool,
    settings: GuidanceSettings,
) -> bool:
    """Whether the grasp planned at ``grasp_time`` [s] is missed by ``plan_time`` [s];
    ``out_of_reach``: the loop is farther from the hook's cup than a grasp allows now."""
    if grasped:
        return False
    late = plan_time - grasp_time
    return (late >= settings.miss_after_s and out_of_reach) or late >= settings.give_up_s
