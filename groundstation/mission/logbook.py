"""The station's side of the flight log: its data turned into :mod:`logs` records.

Every call returns at once (the :class:`logs.FlightLog` writer never blocks and counts what
it drops). Station times are :func:`drivers.clock.station_time` [s]; the log's are wall-clock
nanoseconds, mapped by the offset taken when the log was opened (or given: the lockstep log).
"""

import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from drivers.link import LinkStatistics, UploadReport
from groundstation.estimate.tracks import RodTrack
from groundstation.loop_forecast import LoopForecast
from groundstation.mission.state_machine import Transition
from groundstation.plan_jobs import PlanOutcome, TailOutcome
from logs import (
    EventLevel,
    FlightLog,
    GainScheduleLog,
    LinkStats,
    PayloadForecastLog,
    PlanLog,
    PlanSwitchKind,
    PlanSwitchLog,
    SolverStats,
    Topic,
)

POSE_TOPICS = {
    "drone": Topic.POSE_DRONE,
    "hook": Topic.POSE_HOOK,
    "ugv": Topic.POSE_UGV,
    "trailer": Topic.POSE_TRAILER,
    "payload": Topic.POSE_PAYLOAD,
}
"""Body role → pose topic; other bodies (the rod, a dolly) go to ``/tf``."""


class StationLog:
    """A :class:`logs.FlightLog` with the station's vocabulary."""

    def __init__(
        self,
        log: FlightLog,
        epoch_ns: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.flight_log = log
        self._clock = clock
        self._offset_ns = time.time_ns() - time.monotonic_ns() if epoch_ns is None else epoch_ns
        """Wall-clock time of station time 0 [ns]."""

    @classmethod
    def open(
        cls,
        path: Path,
        metadata: Mapping[str, Mapping[str, str]],
        epoch_ns: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> "StationLog":
        """Open the log at ``path``; ``epoch_ns`` is the wall-clock time of station time 0
        [ns] (None: the system's, for a station on :func:`time.monotonic`), ``clock`` the
        station clock that stamps each message's receipt (``log_time``)."""
        return cls(FlightLog.open(path, metadata), epoch_ns, clock)

    @property
    def dropped(self) -> dict[str, int]:
        return self.flight_log.dropped

    def ns(self, station_time: float) -> int:
        """Station time [s] → the log's wall-clock time [ns]."""
        return max(0, round(station_time * 1e9) + self._offset_ns)

    def received(self) -> int:
        """The log time of a message handed over now [ns]."""
        return self.ns(self._clock())

    def close(self) -> None:
        self.flight_log.close()

    def transition(self, t: Transition) -> None:
        """A phase change or note on ``/events``; one that reports a plan switch also on
        ``/plan/switch``."""
        self.flight_log.log_event(
            Topic.EVENTS, self.ns(t.time), str(t.from_phase), str(t.to_phase), t.reason,
            EventLevel(t.level), log_time_ns=self.received(),
        )  # fmt: skip
        if t.switch is not None:
            s = t.switch
            switch = PlanSwitchLog(
                PlanSwitchKind(s.kind), s.plan_id, s.previous_plan_id or 0, s.slot, self.ns(s.at)
            )
            self.flight_log.log_plan_switch(
                Topic.PLAN_SWITCH, self.ns(t.time), switch, log_time_ns=self.received()
            )

    def note(self, now: float, text: str, level: str = "info") -> None:
        self.flight_log.log_event(
            Topic.EVENTS,
            self.ns(now),
            "station",
            "station",
            text,
            EventLevel(level),
            log_time_ns=self.received(),
        )

    def pose(self, name: str, bodies, position, quaternion, t: float) -> None:
        role = {
            bodies.drone: "drone", bodies.ugv: "ugv", bodies.trailer: "trailer",
            bodies.payload: "payload", "hook": "hook",
        }.get(name)  # fmt: skip
        position = [float(v) for v in position]
        quaternion = [float(v) for v in quaternion]
        if role is None:
            self.flight_log.log_transform(
                Topic.TF,
                self.ns(t),
                "world",
                name,
                position,
                quaternion,
                log_time_ns=self.received(),
            )
        else:
            self.flight_log.log_pose(
                POSE_TOPICS[role], self.ns(t), position, quaternion, log_time_ns=self.received()
            )

    def rod(self, rod: RodTrack, t: float) -> None:
        alpha, beta = rod.angles
        alpha_rate, beta_rate = rod.rates
        values = {"alpha": alpha, "beta": beta, "alpha_rate": alpha_rate, "beta_rate": beta_rate}
        self.flight_log.log_scalars(
            Topic.ROD_ANGLES, self.ns(t), values, log_time_ns=self.received()
        )

    def tracking(self, error: float, vector: np.ndarray, exposed: float) -> None:
        """The hook's tracking error [m] and its vector [m, world] at the drone pose's
        exposure ``exposed`` [s, station clock]."""
        x, y, z = vector
        values = {"hook_m": error, "hook_x_m": x, "hook_y_m": y, "hook_z_m": z}
        self.flight_log.log_scalars(
            Topic.TRACKING_ERROR, self.ns(exposed), values, log_time_ns=self.received()
        )

    def shift(
        self,
        plan_id: int,
        shift: np.ndarray,
        unloaded: bool,
        now: float,
        goal: np.ndarray | None = None,
        expected: np.ndarray | None = None,
    ) -> None:
        """A reference shift sent to the drone (terminal guidance, or a missed grasp); with
        guidance's aim, where it wants the cup at the grasp against the plan (``goal``)
        and where it expects it with this shift (``expected``) [m]."""
        x, y, z = (float(v) for v in shift)
        values = {"shift_x_m": x, "shift_y_m": y, "shift_z_m": z, "plan_id": float(plan_id),
                  "unloaded": float(unloaded)}  # fmt: skip
        for name, vector in (("goal", goal), ("expected", expected)):
            if vector is not None:
                axes = zip("xyz", vector, strict=True)
                values.update({f"{name}_{axis}_m": float(v) for axis, v in axes})
        self.flight_log.log_scalars(
            Topic.GUIDANCE, self.ns(now), values, log_time_ns=self.received()
        )

    def link(self, s: LinkStatistics, now: float) -> None:
        stats = LinkStats(
            link=s.uri,
            packets_sent=s.packets_sent,
            packets_received=s.packets_received,
            packets_lost=s.losses,  # the driver counts link losses, not lost packets
            latency_s=s.latency / 1000.0,
            link_quality=s.link_quality / 100.0,
        )
        self.flight_log.log_link(Topic.LINK, self.ns(now), stats, log_time_ns=self.received())

    def timing(self, name: str, seconds: float, now: float) -> None:
        self.flight_log.log_timing(
            Topic.TIMING, self.ns(now), name, float(seconds), log_time_ns=self.received()
        )

    def loop_forecast(self, result: LoopForecast) -> None:
        """A fresh forecast of the loop for terminal guidance, at its measurement's time."""
        if result.forecast is not None:
            self._forecast(Topic.LOOP_FORECAST, result.measured_at, result.plan_id, result.forecast)

    def _forecast(self, topic: str, at: float, forecast_id: int, forecast) -> None:
        """A twin forecast (:class:`~groundstation.plan.forecast.PayloadForecast`) published
        at station time ``at`` [s]."""
        self.flight_log.log_forecast(
            topic,
            self.ns(at),
            PayloadForecastLog(
                forecast_id, "world", forecast.times, forecast.position, forecast.velocity,
                forecast.yaw, forecast.velocity_angle,
            ), log_time_ns=self.received(),
        )  # fmt: skip

    def _timings(self, now_ns: int, timings: dict[str, float]) -> None:
        """Each stage's wall-clock time [s] of a worker job, at station time ``now_ns``."""
        for stage, seconds in timings.items():
            self.flight_log.log_timing(
                Topic.TIMING, now_ns, stage, seconds, log_time_ns=self.received()
            )

    def outcome(self, outcome: PlanOutcome, wall_s: float, now_s: float) -> None:
        """The timings of a pipeline run, its forecast, and its plan and gains if it has one,
        at station time ``now_s`` [s]."""
        now = self.ns(now_s)
        self._timings(now, {**outcome.timings, "pipeline": wall_s})
        verdict = "ready" if outcome.success else "failed"
        self.flight_log.log_event(
            Topic.EVENTS, now, "worker", "worker",
            f"plan {outcome.plan_id} {verdict} in {wall_s:.2f} s: {outcome.reason}",
            EventLevel.INFO if outcome.success else EventLevel.WARNING, log_time_ns=self.received(),
        )  # fmt: skip
        if outcome.forecast is not None:
            self._forecast(Topic.FORECAST, now_s, outcome.plan_id, outcome.forecast)
        if not outcome.success:
            return
        solver = outcome.solver
        states, inputs = outcome.states, outcome.inputs
        plan = PlanLog(
            plan_id=outcome.plan_id,
            frame_id="world",
            start_time_ns=self.ns(outcome.start_time),
            time_s=outcome.times,
            state=states,
            input=inputs,
            hook_position_m=outcome.hook_path,
            kappa=states[:, -1],
            epsilon=inputs[:, -1],
            nu=np.full(len(inputs), math.nan),  # the plan keeps no slack values
            grasp_index=int(solver["grasp_index"]),
            solver=SolverStats(
                solver="sqp/hpipm",
                status="solved",
                success=True,
                iterations=int(solver["iterations"]),
                solve_time_s=float(solver["solve_time_s"]),
                cost=float(solver["objective"]),
                constraint_violation=float(solver["max_gap"]),
            ),
        )
        self.flight_log.log_plan(Topic.PLAN, now, plan, log_time_ns=self.received())
        if outcome.gains is not None:  # else they come with the tail (:meth:`tail`)
            gains = GainScheduleLog(outcome.plan_id, outcome.gain_times, outcome.gains)
            self.flight_log.log_gains(Topic.GAINS, now, gains, log_time_ns=self.received())

    def tail(self, tail: TailOutcome, now_s: float) -> None:
        """The gains and tail of a replan whose head flew borrowed gains, at ``now_s`` [s]."""
        now = self.ns(now_s)
        self._timings(now, tail.timings)
        if not tail.success:
            self.flight_log.log_event(
                Topic.EVENTS, now, "worker", "worker",
                f"plan {tail.plan_id}: no tail: {tail.reason}", EventLevel.WARNING,
                log_time_ns=self.received(),
            )  # fmt: skip
            return
        gains = GainScheduleLog(tail.plan_id, tail.gain_times, tail.gains)
        self.flight_log.log_gains(Topic.GAINS, now, gains, log_time_ns=self.received())

    def upload(
        self, outcome: PlanOutcome, slot: int, report: UploadReport, now_s: float, tail: bool
    ) -> None:
        """A verified upload: the plan's whole or head bundle, or (``tail``) its tail."""
        now = self.ns(now_s)
        name = "upload_tail" if tail else "upload"
        self.flight_log.log_timing(
            Topic.TIMING, now, name, report.duration, log_time_ns=self.received()
        )
        offset = outcome.tail_offset_s if tail else 0.0
        head = outcome.duration_s if outcome.tail_offset_s is None else outcome.tail_offset_s
        duration = outcome.duration_s - offset if tail else head
        self.flight_log.log_bundle(
            Topic.BUNDLE, now, outcome.plan_id, slot, outcome.start_time + offset, duration,
            outcome.tail if tail else outcome.bundle, log_time_ns=self.received(),
        )  # fmt: skip
