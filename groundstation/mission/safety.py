"""The safety monitor: separate from the planner, it judges only what is measured now.

It looks at four things (a drone flying an uploaded plan keeps flying it when the link dies,
so the station must watch for it):

- **mocap loss**: no valid drone pose for ``mocap_hold_s`` → hold (no new plan is started,
  the drone keeps flying on its own estimate); for ``mocap_land_s`` → land;
- **link loss**: the driver declares the link lost or closed → land (the drone's own
  watchdog hovers and lands if nothing reaches it);
- **tracking error**: the measured hook (rod end) further than ``max_tracking_error_m`` from
  where the drone is told to bring it: the plan's hook at the same plan time, moved by the
  reference shift the station asked of that plan → land (the plan is abandoned);
- **geofence**: the drone outside the flying space → land; outside by more than
  ``geofence_margin_m`` → emergency stop.

:func:`assess` is a pure function of :class:`SafetyInputs`; :class:`SafetyMonitor` adds the
one piece of memory a monitor needs: landing and stopping latch, a hold clears itself.
"""

import enum
import math
from dataclasses import dataclass

import numpy as np

from groundstation.errors import ConfigError


class SafetyAction(enum.IntEnum):
    """What the monitor asks for, ordered by severity."""

    NOMINAL = 0
    HOLD = 1
    """Freeze the mission: start nothing new; the drone keeps its current plan or hover."""
    LAND = 2
    """Abandon the mission and land where the drone is."""
    EMERGENCY_STOP = 3
    """Motors off now."""


@dataclass(frozen=True)
class SafetyLimits:
    """Thresholds of the monitor.

    Attributes
    ----------
    mocap_hold_s, mocap_land_s
        Time without a valid drone pose before holding, and before landing [s]. The hold
        waits 0.25 s (30 frames at 120 Hz): shorter gaps come from a busy machine, not from
        lost tracking, and the drone's own watchdog only acts after 0.5 s.
    max_tracking_error_m
        Largest distance of the measured hook from the flown plan's hook [m].
    geofence_min_m, geofence_max_m
        Corners of the box the drone must stay in [m, world].
    geofence_margin_m
        Distance outside the box beyond which the motors are stopped [m].
    """

    mocap_hold_s: float = 0.25
    mocap_land_s: float = 0.5
    max_tracking_error_m: float = 0.5
    geofence_min_m: tuple[float, float, float] = (-2.5, -2.5, -0.1)
    geofence_max_m: tuple[float, float, float] = (2.5, 2.5, 2.5)
    geofence_margin_m: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.mocap_hold_s <= self.mocap_land_s < math.inf:
            raise ConfigError(
                "SafetyLimits: need 0 < mocap_hold_s <= mocap_land_s, got "
                f"{self.mocap_hold_s!r} and {self.mocap_land_s!r}"
            )
        for name in ("max_tracking_error_m", "geofence_margin_m"):
            if not 0 < getattr(self, name) < math.inf:
                raise ConfigError(f"SafetyLimits.{name}: expected > 0, got {getattr(self, name)!r}")
        low, high = np.asarray(self.geofence_min_m, float), np.asarray(self.geofence_max_m, float)
        if low.shape != (3,) or high.shape != (3,) or not np.all(low < high):
            raise ConfigError(
                f"SafetyLimits: geofence {self.geofence_min_m} … {self.geofence_max_m} is not a box"
            )

    @classmethod
    def for_arena(cls, arena_min_m, arena_max_m, **changes) -> "SafetyLimits":
        """Limits whose geofence is a mission's arena, its floor lowered to let the drone land."""
        low = (*arena_min_m[:2], min(arena_min_m[2], 0.0) - 0.1)
        return cls(geofence_min_m=low, geofence_max_m=tuple(arena_max_m), **changes)


@dataclass(frozen=True)
class SafetyInputs:
    """What the monitor sees at one instant (station clock).

    Attributes
    ----------
    now
        The station clock [s].
    flying
        Whether the drone is in the air (checks apply only then, the link check always).
    last_mocap
        When the last valid drone pose arrived [s]; None if none yet.
    drone_position
        The latest drone position (3,) [m, world]; None if none yet.
    link_connected, link_lost
        From the link's statistics.
    tracking_error_m
        Distance of the measured hook from the flown plan's hook [m]; None when no plan
        flies.
    """

    now: float
    flying: bool
    last_mocap: float | None
    drone_position: np.ndarray | None
    link_connected: bool = True
    link_lost: bool = False
    tracking_error_m: float | None = None


@dataclass(frozen=True)
class SafetyVerdict:
    """The monitor's judgement: an action and why."""

    action: SafetyAction
    reason: str


NOMINAL = SafetyVerdict(SafetyAction.NOMINAL, "all checks pass")


def _mocap(limits: SafetyLimits, inputs: SafetyInputs) -> SafetyVerdict:
    if inputs.last_mocap is None:
        return SafetyVerdict(SafetyAction.LAND, "no drone pose from the motion capture yet")
    silence = inputs.now - inputs.last_mocap
    if silence >= limits.mocap_land_s:
        return SafetyVerdict(SafetyAction.LAND, f"mocap lost: no drone pose for {silence:.2f} s")
    if silence >= limits.mocap_hold_s:
        return SafetyVerdict(SafetyAction.HOLD, f"mocap dropout: no drone pose for {silence:.2f} s")
    return NOMINAL


def _geofence(limits: SafetyLimits, position: np.ndarray) -> SafetyVerdict:
    low, high = np.asarray(limits.geofence_min_m), np.asarray(limits.geofence_max_m)
    outside = float(np.max(np.maximum(low - position, position - high)))
    where = np.round(position, 2).tolist()
    if outside > limits.geofence_margin_m:
        return SafetyVerdict(
            SafetyAction.EMERGENCY_STOP, f"geofence: drone at {where} m, {outside:.2f} m outside"
        )
    if outside > 0:
        return SafetyVerdict(
            SafetyAction.LAND, f"geofence: drone at {where} m, {outside:.2f} m outside"
        )
    return NOMINAL


def assess(limits: SafetyLimits, inputs: SafetyInputs) -> SafetyVerdict:
    """The most severe verdict of all checks (module docstring)."""
    verdicts = []
    if not inputs.link_connected:
        verdicts.append(SafetyVerdict(SafetyAction.LAND, "link closed"))
    elif inputs.link_lost:
        verdicts.append(SafetyVerdict(SafetyAction.LAND, "link lost: nothing heard from the drone"))
    if inputs.flying:
        verdicts.append(_mocap(limits, inputs))
        if inputs.drone_position is not None:
            verdicts.append(_geofence(limits, np.asarray(inputs.drone_position, float)))
        error = inputs.tracking_error_m
        if error is not None and error > limits.max_tracking_error_m:
            verdicts.append(
                SafetyVerdict(
                    SafetyAction.LAND,
                    f"tracking error {error:.2f} m above {limits.max_tracking_error_m} m",
                )
            )
    return max(verdicts, key=lambda v: v.action, default=NOMINAL)


class SafetyMonitor:
    """:func:`assess` with memory: LAND and EMERGENCY_STOP latch, HOLD clears itself."""

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits
        self.verdict = NOMINAL

    def update(self, inputs: SafetyInputs) -> SafetyVerdict | None:
        """Judge ``inputs``; return the verdict if it differs from the last one, else None."""
        verdict = assess(self.limits, inputs)
        if self.verdict.action >= SafetyAction.LAND and verdict.action <= self.verdict.action:
            return None
        if verdict.action == self.verdict.action:
            return None
        self.verdict = verdict
        return verdict
