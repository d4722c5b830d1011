"""Terminal guidance: the reference shift that brings the hook to where the payload will be.

No replan arrives in the last second or two before the grasp (predict, plan, gains, bundle
and upload take about a second), yet the payload may leave its forecast by centimetres there
(a bump, a terrain part revealed late), and a grasp is won or lost by about one. So in the
last ``window_s`` before the planned grasp the station has the twin forecast the loop again
from the UGV's latest measured state, every ``forecast_period_s``
(:mod:`groundstation.loop_forecast`), and takes where that puts the loop at the grasp against
where the flying plan's own forecast put it (:func:`predicted_displacement`, low-passed with
time constant ``smoothing_s``). It then asks the drone for
the shift of its reference (:meth:`drivers.link.DroneLink.send_shift`) that moves the hook at
the grasp by that much, through the plan's shift response M(τ)
(:mod:`groundstation.control.shift_response`): each asked change Δa at τ moves the hook at the
grasp by M(τ) Δa, the station keeps the sum of what it asked (``committed``) and asks the
change that makes up what is still missing, along the directions in which the cup can still
be moved (:func:`next_shift`). The hook hangs on a lightly damped pendulum, so M is far from
the identity: up to ~1.8 a second before the grasp, near zero horizontally in its last
0.4 s, where no shift can move the cup any more and asking one would only swing the rod.
At the planned grasp the last shift holds (the payload is on the hook, or it is not and
:func:`grasp_missed` says so, and the drone is told to stop carrying a payload it does not
hold).
"""

import math
from dataclasses import dataclass, field

import numpy as np

from groundstation.control.shift_response import ShiftResponse
from groundstation.errors import ConfigError
from groundstation.plan.forecast import PayloadForecast


@dataclass(frozen=True)
class GuidanceSettings:
    """When and how the station shifts the flying plan.

    Attributes
    ----------
    window_s
        Guidance runs this long before the planned grasp [s]; 0 turns it off. The default
        is the replan cutoff (:class:`groundstation.mission.timing.MissionTiming`): the
        last replan switches in at least that long before the grasp, and a shift asked of
        a plan that a replan then replaces decays at the switch, swinging the hook by a few
        centimetres a second before the grasp (a 2.5 s window left the default mission's
        cup 1.2 cm from the loop's centre in all ten seeds, against 0.3–0.4 cm). On the
        class campaign (lockstep, seed 1000, the same 54 runs each) a 2 s window grasped
        and delivered in 35, this one in 50: the earlier shifts ride the rod's swing (the
        cup answers a shift asked 1–1.3 s before the grasp by ~1.8 times it) and meet the
        replans that switch in up to a second before the grasp.
    period_s
        Least time between two shifts sent [s].
    forecast_period_s
        Least time between two fresh forecasts of the loop asked of the worker [s] …
    forecast_age_s
        … and the oldest measurement one may start from to be used [s].
    smoothing_s
        Time constant of the first-order low-pass on the predicted displacement [s].
    limit_m
        Largest displacement and shift per axis [m] (the firmware clips to its own limit too).
    believable_m
        A fresh forecast that puts the loop farther than this from the plan's forecast at
        the grasp, on any axis, is not used [m]: its twin has diverged (on the class
        campaign, a twin started from a payload rocking on rough ground at 0.95 m/s
        tumbled it off the trailer and put the loop 54 cm away; the next forecast, 0.12 s
        later, 2 cm).
    least_response
        :func:`next_shift` asks no change along a direction where the cup answers a shift
        by less than this [m/m] (a singular value of M): too late to move it there.
    miss_after_s
        A grasp not seen this long after the planned one, with the loop out of the hook's
        reach, is a miss [s]: the drone is told the payload is not on the hook …
    give_up_s
        … and so is one not seen this long after the planned one, wherever the loop is [s]
        (the mocap shows a grasp once the payload is lifted, about a second after the hook
        entered the loop).
    """

    window_s: float = 1.0
    period_s: float = 0.02
    forecast_period_s: float = 0.1
    forecast_age_s: float = 0.5
    smoothing_s: float = 0.25
    limit_m: float = 0.12
    believable_m: float = 0.25
    least_response: float = 0.5
    miss_after_s: float = 0.3
    give_up_s: float = 2.5

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not 0 <= value < math.inf:
                raise ConfigError(f"GuidanceSettings.{name}: expected ≥ 0, got {value!r}")
        if self.period_s == 0 or self.miss_after_s == 0:
            raise ConfigError("GuidanceSettings: period_s and miss_after_s must be > 0")


def predicted_displacement(
    loop: PayloadForecast,
    measured_at: float,
    plan_forecast: PayloadForecast,
    plan_start: float,
    grasp_time: float,
    settings: GuidanceSettings,
) -> np.ndarray | None:
    """Where the fresh forecast ``loop`` (times from ``measured_at`` [s, station clock]) puts
    the loop at the grasp against the plan's forecast (times from ``plan_start`` [s]), at the
    planned grasp ``grasp_time`` [s since the plan's start]: (3,) [m, world], clipped to
    ``limit_m`` per axis; None if it is farther than ``believable_m`` on an axis."""
    at = plan_start + grasp_time - measured_at
    predicted = np.array([np.interp(at, loop.times, c) for c in loop.position.T])
    planned = np.array(
        [np.interp(grasp_time, plan_forecast.times, c) for c in plan_forecast.position.T]
    )
    displacement = predicted - planned
    if np.max(np.abs(displacement)) > settings.believable_m:
        return None
    return np.clip(displacement, -settings.limit_m, settings.limit_m)


@dataclass(frozen=True)
class GuidanceState:
    """What the station has asked of one flying plan."""

    plan_id: int
    asked: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """The shift asked last (3,) [m, world]."""
    committed: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Σ M(τ_j) Δa_j: how far the shifts asked so far move the cup at the grasp (3,) [m],
    against the plan: where guidance expects the cup there."""
    goal: np.ndarray | None = None
    """The low-passed predicted displacement (3,) [m], None before the first."""


def next_shift(
    state: GuidanceState,
    response: ShiftResponse,
    ahead: float,
    displacement: np.ndarray,
    dt: float,
    settings: GuidanceSettings,
) -> GuidanceState:
    """The state after asking for the shift that moves the cup at the grasp, ``ahead`` [s]
    from now, by the low-passed ``displacement`` (3,) [m] (module docstring); ``dt`` [s]
    since the last ask. The change is Δa = M⁺ (goal − committed), M⁺ the pseudo-inverse
    of M without its singular values below ``least_response``; the shift is clipped to
    ``limit_m`` per axis."""
    raw = np.asarray(displacement, float)
    goal = raw if state.goal is None else smoothed(state.goal, raw, dt, settings)
    m = response.at(ahead)
    left, singular, right = np.linalg.svd(m)
    strong = singular >= max(settings.least_response, 1e-9)
    change = right[strong].T @ ((left[:, strong].T @ (goal - state.committed)) / singular[strong])
    asked = np.clip(state.asked + change, -settings.limit_m, settings.limit_m)
    committed = state.committed + m @ (asked - state.asked)
    return GuidanceState(state.plan_id, asked, committed, goal)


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
