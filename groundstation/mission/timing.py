"""The mission's clocks and tolerances (:class:`MissionTiming`), read by the state machine."""

import math
from dataclasses import dataclass

from groundstation.errors import ConfigError


@dataclass(frozen=True)
class MissionTiming:
    """The machine's clocks and tolerances.

    Attributes
    ----------
    takeoff_duration_s
        The take-off command's duration [s]; the climb goes to the start pose's height.
    takeoff_timeout_s
        Longest wait to settle at the start pose before landing [s].
    start_tolerance_m, settle_s
        The drone is at the start pose once within this distance for this long [m, s].
    first_plan_lead_s
        The first plan starts this long after it is requested [s]: time to predict, plan,
        compute gains, encode and upload (the paper's budget is 1.4 s on its hardware; a
        real-time run here took 2.3 s on a quiet machine, a late plan is asked again with a
        longer lead). The drone hovers meanwhile, so it is no longer than that.
    replan_lead_s
        A replan switches in at least this long after it is requested [s]; longer if the
        last such replan took more than 80 % of it. Its head flies borrowed gains
        (:mod:`groundstation.bundling`), so this covers predict, plan, the reference, the
        head's encoding and its upload (1.1–2.8 KB) ...
    replan_lead_far_s
        ... except a replan switching in :data:`~groundstation.plan.options.RECHOOSE_LEAD_S`
        or more before the grasp [s]: it
        may move the grasp node, and then goes up whole with its own gains (about 6 KB).
    refresh_lead_s
        The first plan is replanned from a fresh measurement this long before its start
        (its forecast was made a cold plan's time earlier) [s]; 0: no refresh.
    start_window_s
        The first plan may start up to this much later than asked [s], when the payload
        comes nearest the drone (:meth:`groundstation.pipeline.PipelineWorker.best_start`);
        0: start when asked. The drone hovers meanwhile. With 16 s (a lap of the paperclip
        at 0.5 m/s) the class campaign hovered 9.0 s (median), 16.2 s (p90), 19.7 s (max)
        in ``wait_start`` for 89/100 successes; with 8 s 7.5, 11.5 and 11.7 s for 88/100
        (the same outcome in 99 runs).
    track_refresh_s
        While tracking towards the grasp, the plan is replanned from a fresh measurement at
        least this often [s] (0: only on news and drift): the twin's forecast error grows
        with its horizon (about 1 cm at 5 s, several at 15 s from mocap tracks), so the last
        forecast before the grasp should be a short one.
    start_margin_s
        An upload must be verified at least this long before its start time [s], else the
        plan is late ...
    late_join_s
        ... except a replan, which may still be started up to this long after its switch time
        [s]: the drone then flies it from its own clock, where it has moved since the switch,
        near the plan it replaces (both leave the same state at the switch). On the class
        campaign a third of the replans were verified 0.05-0.2 s too late and dropped.
    replan_cutoff_s
        No replan switches in later than this before the planned grasp [s]: on the default
        mission a replan switched in 0.85 s before it missed by 3.4 cm in 10 of 10 lockstep
        seeds (the drone off its new plan by 2.5 cm at the grasp), one 1.2 s before grasped.
    release_timeout_s
        Longest release at the target (set down, back out) before landing anyway [s]: three
        attempts (:data:`groundstation.mission.release.RETRY_HEIGHTS_M`) of up to 15 s.
    land_timeout_s
        Longest wait for the landing to be confirmed [s].
    max_hold_s
        Longest hold before the mission lands [s].
    grasp_attempts
        Attempts at the grasp: after a missed one, with the payload still on its seat, the
        mission plans another from the flying plan's state (1: land after a miss) ...
    attempt_lead_s
        ... which switches in this long after the miss is seen [s] (a cold plan takes
        0.5–0.9 s here, its upload 0.5–1.5 s) ...
    attempt_window_lead_s
        ... and whose grasp window opens this long after its switch [s]: time to come back
        round behind the loop. The window keeps the mission's width, so a second grasp lies
        at most ``attempt_lead_s + attempt_window_lead_s`` plus the window's width after
        the miss, well within the mission's duration plus a lap.
    """

    takeoff_duration_s: float = 2.5
    takeoff_timeout_s: float = 15.0
    start_tolerance_m: float = 0.1
    settle_s: float = 0.5
    first_plan_lead_s: float = 5.0
    replan_lead_s: float = 0.5
    replan_lead_far_s: float = 1.2
    refresh_lead_s: float = 10.0
    start_window_s: float = 8.0
    track_refresh_s: float = 2.0
    start_margin_s: float = 0.2
    late_join_s: float = 0.4
    replan_cutoff_s: float = 1.0
    release_timeout_s: float = 45.0
    land_timeout_s: float = 12.0
    max_hold_s: float = 3.0
    grasp_attempts: int = 2
    attempt_lead_s: float = 1.6
    attempt_window_lead_s: float = 3.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if name in ("refresh_lead_s", "track_refresh_s", "start_window_s") and value == 0:
                continue
            if not 0 < value < math.inf:
                raise ConfigError(f"MissionTiming.{name}: expected > 0, got {value!r}")
        if int(self.grasp_attempts) != self.grasp_attempts:
            raise ConfigError(f"MissionTiming.grasp_attempts: expected a whole number, got "
                              f"{self.grasp_attempts!r}")  # fmt: skip
        if self.start_margin_s >= min(self.first_plan_lead_s, self.replan_lead_s):
            raise ConfigError("MissionTiming: start_margin_s must be below both plan leads")
        if 0 < self.refresh_lead_s < self.replan_lead_s:
            raise ConfigError("MissionTiming: refresh_lead_s must be 0 or >= replan_lead_s")
