"""What a mission run reports: :class:`MissionSummary`, from the station at its end."""

import json
import math
import statistics
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from groundstation.mission.state_machine import Transition, describe

__all__ = ["MissionSummary", "StageTiming", "summarize"]

DELIVERY_TOLERANCE_M = 0.1
"""The payload counts as delivered within this distance of the target [m]."""


@dataclass(frozen=True)
class StageTiming:
    """Wall-clock times of one pipeline stage over the run [s]."""

    count: int
    min_s: float
    median_s: float
    max_s: float

    @classmethod
    def of(cls, samples: list[float]) -> "StageTiming":
        if not samples:
            return cls(0, math.nan, math.nan, math.nan)
        return cls(len(samples), min(samples), statistics.median(samples), max(samples))


SIM_LAG_WARNING_S = 0.05
"""A simulated world further behind real time than this is reported as a warning [s]: one
NatNet frame at 120 Hz is 8 ms, the station holds after 0.25 s without a pose."""


@dataclass(frozen=True)
class MissionSummary:
    """How a run went.

    Attributes
    ----------
    outcome
        The state machine's last word.
    grasped, grasp_time_s
        Whether the mocap showed the payload on the hook, and when [s since the first plan's
        start].
    hook_error_at_grasp_m, miss_at_grasp_m
        Measured distance of the hook's cup (the point the plan brings to the ring) from the
        ring centre at the flown plan's planned grasp time [m], and that offset in the loop's
        frame: along (through the loop), across, up [m]
        (:class:`groundstation.mission.miss.LoopMiss`, interpolated between exposures).
    planned_grasp_s
        That planned grasp time [s since the station started, as the transitions].
    grasp_attempts
        Attempts at the grasp flown: 1, or more where a missed grasp was tried again
        (:attr:`groundstation.mission.timing.MissionTiming.grasp_attempts`); the miss
        distance above is the last attempt's, and so is ``attempt_started_s``: when its plan
        switched in [s since the station started], None with one attempt.
    delivered, delivery_error_m
        Grasped and the payload's ring within 10 cm of the target's x, y when the plan
        ended (the plan holds the hook at the target; the payload hangs below it); that
        horizontal distance [m].
    timings
        Per stage: predict, plan, lqr, encode, upload.
    replans, replans_flown, max_replan_s
        Replans requested, those switched in, and the longest replan (predict → encode) [s].
    reaction_p50_s, reaction_p95_s
        Over the replans flown: from the deviation measured (the replan's request) to the
        corrected reference flying onboard (its switch) [s]; None without one.
    shift_reaction_p50_s, shift_reaction_p95_s
        Over terminal guidance's shifts: from the measurement of the UGV its fresh forecast
        of the loop started from to the shift at the drone (sent, plus half the link's
        round trip) [s]; None without one. The onboard filter then moves the reference
        with a time constant of ``1 / SHIFT_BANDWIDTH_RAD_S``.
    released
        The payload set down at the target and the hook backed out of its loop (the
        release after the carry succeeded).
    landed
        The landing was confirmed (drone down and still), not given up on after a timeout.
    transitions
        Every transition, with reason (and plan switch), its times [s since the station
        started].
    log_path, log_dropped
        The MCAP file and the messages its writer dropped.
    world_log_path
        The simulated world's own log beside the log (``<log>.world.mcap``,
        :func:`logs.world_log_path`), None if none was written (on hardware).
    figure_path
        The flight's one-page figure beside the log
        (:func:`groundstation.flight_figure.render_flight_figure`), None if none was drawn.
    faults
        The fault knobs of the run.
    sim_world_lag_s
        With ``--sim``: how far the simulated world fell behind real time at worst [s]
        (None on hardware; 0 in lockstep). Past :data:`SIM_LAG_WARNING_S` the run did not see
        the hardware the simulation stands for, and the report says so.
    clock
        How time was kept: real time, or lockstep and how computation was charged.
    log_digest
        Lockstep: SHA-256 of the log's messages
        (:func:`groundstation.campaign.lockstep.log_digest`).
    simulated_s
        Lockstep: the simulated time the run took [s].
    speedup_over_real_time, wall_s
        Lockstep: simulated time over wall-clock time, and the wall-clock time [s] (the only
        fields that differ between two lockstep runs of the same seed).
    payload_left_trailer_s
        When the payload was seen off the UGV's trailer before any grasp [s since the
        station started] (the mission then lands: nothing to grasp); None if it was not.
    contacts
        Lockstep: what the drone's geoms touched in the world
        (:class:`groundstation.twin.contacts.ContactEpisode`, times in s since the station
        started); None where the world is not in this process.
    """

    outcome: str
    grasped: bool
    grasp_time_s: float | None
    hook_error_at_grasp_m: float | None
    delivered: bool
    delivery_error_m: float | None
    timings: dict[str, StageTiming]
    replans: int
    replans_flown: int
    max_replan_s: float | None
    transitions: tuple[Transition, ...]
    log_path: Path
    log_dropped: int
    faults: dict[str, float]
    landed: bool = False
    released: bool = False
    reaction_p50_s: float | None = None
    reaction_p95_s: float | None = None
    shift_reaction_p50_s: float | None = None
    shift_reaction_p95_s: float | None = None
    sim_world_lag_s: float | None = None
    clock: str = "real time"
    log_digest: str | None = None
    simulated_s: float | None = None
    speedup_over_real_time: float | None = None
    wall_s: float | None = None
    miss_at_grasp_m: dict[str, float] | None = None
    planned_grasp_s: float | None = None
    grasp_attempts: int = 1
    attempt_started_s: float | None = None
    payload_left_trailer_s: float | None = None
    contacts: tuple[dict, ...] | None = None
    world_log_path: Path | None = None
    figure_path: Path | None = None

    def payload_touched_before_grasp_s(self) -> float | None:
        """How long before the planned grasp the drone first touched the payload in the
        last attempt [s] (negative: after it); None without both."""
        since = -math.inf if self.attempt_started_s is None else self.attempt_started_s
        touches = [
            c["first_s"] for c in self.contacts or () if c["on_payload"] and c["first_s"] >= since
        ]
        if not touches or self.planned_grasp_s is None:
            return None
        return self.planned_grasp_s - min(touches)

    def as_dict(self) -> dict:
        """The summary as plain JSON types (the CLI's ``--json``)."""
        return {
            "outcome": self.outcome,
            "grasped": self.grasped,
            "grasp_time_s": self.grasp_time_s,
            "delivered": self.delivered,
            "hook_error_at_grasp_m": self.hook_error_at_grasp_m,
            "grasp_attempts": self.grasp_attempts,
            "miss_at_grasp_m": self.miss_at_grasp_m,
            "planned_grasp_s": self.planned_grasp_s,
            "payload_left_trailer_s": self.payload_left_trailer_s,
            "delivery_error_m": self.delivery_error_m,
            "released": self.released,
            "landed": self.landed,
            "replans": self.replans,
            "replans_flown": self.replans_flown,
            "max_replan_s": self.max_replan_s,
            "reaction_p50_s": self.reaction_p50_s,
            "reaction_p95_s": self.reaction_p95_s,
            "shift_reaction_p50_s": self.shift_reaction_p50_s,
            "shift_reaction_p95_s": self.shift_reaction_p95_s,
            "timings": {
                name: {"count": t.count, "min_s": t.min_s, "median_s": t.median_s,
                       "max_s": t.max_s}
                for name, t in self.timings.items()
            },
            "transitions": [
                {"time_s": t.time, "from": str(t.from_phase), "to": str(t.to_phase),
                 "reason": t.reason, "level": t.level}
                for t in self.transitions
            ],
            "log": str(self.log_path),
            "log_dropped": self.log_dropped,
            "world_log": None if self.world_log_path is None else str(self.world_log_path),
            "figure": None if self.figure_path is None else str(self.figure_path),
            "faults": dict(self.faults),
            "sim_world_lag_s": self.sim_world_lag_s,
            "clock": self.clock,
            "log_digest": self.log_digest,
            "simulated_s": self.simulated_s,
            "speedup_over_real_time": self.speedup_over_real_time,
            "wall_s": self.wall_s,
            "contacts": None if self.contacts is None else list(self.contacts),
        }  # fmt: skip

    def to_json(self) -> str:
        """:meth:`as_dict` as one line of JSON (NaN written as null)."""

        def clean(value):
            if isinstance(value, float) and not math.isfinite(value):
                return None
            if isinstance(value, dict):
                return {k: clean(v) for k, v in value.items()}
            if isinstance(value, list):
                return [clean(v) for v in value]
            return value

        return json.dumps(clean(self.as_dict()))

    def report(self) -> str:
        """A few lines for people."""

        def metres(value: float | None) -> str:
            return "—" if value is None else f"{100 * value:.1f} cm"

        miss, loop = self.miss_at_grasp_m, ""
        if miss is not None:
            loop = " (" + ", ".join(f"{k} {100 * v:+.1f}" for k, v in miss.items()) + " cm)"
        grasp = "no"
        if self.grasped:
            grasp = "yes" if self.grasp_time_s is None else f"yes, at {self.grasp_time_s:.2f} s"
        if self.grasp_attempts > 1:
            grasp += f" (attempts: {self.grasp_attempts})"
        lines = [
            f"outcome      {self.outcome}",
            f"grasped      {grasp}",
            f"hook error   {metres(self.hook_error_at_grasp_m)} at the planned grasp{loop}",
            f"delivered    {'yes' if self.delivered else 'no'} "
            f"({metres(self.delivery_error_m)} from the target, across the ground)",
            f"released     {'yes' if self.released else 'no'}",
            f"landed       {'yes' if self.landed else 'not confirmed'}",
            f"replans      {self.replans} requested, {self.replans_flown} flown"
            + ("" if self.max_replan_s is None else f", longest {self.max_replan_s:.2f} s")
            + (
                ""
                if self.reaction_p95_s is None
                else f"; reaction p50 {self.reaction_p50_s:.2f} s, p95 {self.reaction_p95_s:.2f} s"
            ),
        ]
        if self.shift_reaction_p95_s is not None:
            lines.append(
                f"guidance     shifts at the drone {self.shift_reaction_p50_s:.2f} s (p50), "
                f"{self.shift_reaction_p95_s:.2f} s (p95) after the UGV's measurement"
            )
        lines += [
            "timings      stage     count     min  median     max [s]",
        ]
        for name, t in self.timings.items():
            figures = " ".join(
                "      —" if math.isnan(v) else f"{v:7.4f}" for v in (t.min_s, t.median_s, t.max_s)
            )
            lines.append(f"             {name:8s} {t.count:6d} {figures}")
        lines.append("transitions")
        lines += [f"  {line}" for line in describe(list(self.transitions))]
        faults = ", ".join(f"{k} {v:g}" for k, v in self.faults.items() if v)
        lines.append(f"faults       {faults or 'none'}")
        if self.sim_world_lag_s is not None:
            lag = self.sim_world_lag_s
            lines.append(
                f"simulation   the world kept real time (worst lag {1e3 * lag:.0f} ms)"
                if lag <= SIM_LAG_WARNING_S
                else f"simulation   WARNING: the world fell up to {lag:.2f} s behind real time "
                "(machine too busy): poses and the drone were slower than hardware, so this "
                "run's timing says little about a real flight"
            )
        if self.speedup_over_real_time is not None:
            lines.append(
                f"clock        {self.clock}; {self.speedup_over_real_time:.1f}× real time "
                f"({self.wall_s:.1f} s)"
            )
        dropped = f" ({self.log_dropped} messages dropped)" if self.log_dropped else ""
        lines.append(f"log          {self.log_path}{dropped}")
        if self.world_log_path is not None:
            lines.append(f"world log    {self.world_log_path}")
        if self.figure_path is not None:
            lines.append(f"figure       {self.figure_path}")
        return "\n".join(lines)


def summarize(station, faults: dict[str, float]) -> MissionSummary:
    """The :class:`MissionSummary` of a finished :class:`groundstation.station.Station`."""
    machine = station.machine
    outcomes = list(station.outcomes.values())
    timings = {
        stage: StageTiming.of([o.timings[stage] for o in outcomes if stage in o.timings])
        for stage in ("predict", "plan", "lqr", "encode")
    }
    timings["upload"] = StageTiming.of(station.uploads)
    timings["pose_out"] = StageTiming.of(list(station.pose_latency))
    replans = [sum(o.timings.values()) for o in outcomes if o.plan_id > 1]
    t0 = station.t0
    grasp_time = None
    if machine.grasped_at is not None and station.first_start is not None:
        grasp_time = machine.grasped_at - station.first_start
    delivered = (
        machine.grasped_at is not None
        and station.delivery_error is not None
        and station.delivery_error <= DELIVERY_TOLERANCE_M
    )
    p50, p95 = _median_and_p95(machine.counters.reactions_s)
    shift_p50, shift_p95 = _median_and_p95(station.shift_reactions)
    return MissionSummary(
        outcome=machine.outcome or str(machine.phase),
        grasped=machine.grasped_at is not None,
        grasp_time_s=grasp_time,
        hook_error_at_grasp_m=station.hook_error_at_grasp,
        miss_at_grasp_m=None if station.miss_at_grasp is None else station.miss_at_grasp.as_dict(),
        planned_grasp_s=None if station.planned_grasp_at is None else station.planned_grasp_at - t0,
        grasp_attempts=1 + machine.counters.attempts_flown,
        attempt_started_s=None
        if machine.attempt_started_at is None
        else machine.attempt_started_at - t0,
        payload_left_trailer_s=None
        if machine.left_trailer_at is None
        else machine.left_trailer_at - t0,
        delivered=delivered,
        delivery_error_m=station.delivery_error,
        timings=timings,
        replans=machine.counters.replans_requested,
        replans_flown=machine.counters.replans_flown,
        max_replan_s=max(replans, default=None),
        transitions=tuple(_from(t0, t) for t in machine.transitions),
        log_path=station.options.log_path,
        log_dropped=sum(station.log.dropped.values()),
        faults=faults,
        landed=machine.landed,
        released=machine.released,
        reaction_p50_s=p50,
        reaction_p95_s=p95,
        shift_reaction_p50_s=shift_p50,
        shift_reaction_p95_s=shift_p95,
    )


def _from(t0: float, t: Transition) -> Transition:
    """``t`` with its times [s] counted from station time ``t0`` [s]."""
    switch = None if t.switch is None else replace(t.switch, at=t.switch.at - t0)
    return replace(t, time=t.time - t0, switch=switch)


def _median_and_p95(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    p50, p95 = np.percentile(values, [50, 95])
    return float(p50), float(p95)
