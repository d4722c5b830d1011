"""The station's side of the flight log: its data turned into :mod:`logs` records.

Every call returns at once (the :class:`logs.FlightLog` writer never blocks and counts what
it drops). Station times are :func:`time.monotonic` [s]; the log's are wall-clock
nanoseconds, mapped by the offset taken when the log was opened.
"""

import math
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from drivers.link import LinkStatistics, UploadReport
from groundstation.mission.state_machine import Transition
from groundstation.pipeline import PlanOutcome, RodTrack
from logs import (
    EventLevel,
    FlightLog,
    GainScheduleLog,
    LinkStats,
    PayloadForecastLog,
    PlanLog,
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

    def __init__(self, log: FlightLog) -> None:
        self.flight_log = log
        self._offset_ns = time.time_ns() - time.monotonic_ns()

    @classmethod
    def open(cls, path: Path, metadata: Mapping[str, Mapping[str, str]]) -> "StationLog":
        return cls(FlightLog.open(path, metadata))

    @property
    def dropped(self) -> dict[str, int]:
        return self.flight_log.dropped

    def ns(self, station_time: float) -> int:
        """Station time [s] → the log's wall-clock time [ns]."""
        return max(0, round(station_time * 1e9) + self._offset_ns)

    def close(self) -> None:
        self.flight_log.close()

    def transition(self, t: Transition) -> None:
        self.flight_log.log_event(
            Topic.EVENTS, self.ns(t.time), str(t.from_phase), str(t.to_phase), t.reason,
            EventLevel(t.level),
        )  # fmt: skip

    def note(self, now: float, text: str, level: str = "info") -> None:
        self.flight_log.log_event(
            Topic.EVENTS, self.ns(now), "station", "station", text, EventLevel(level)
        )

    def pose(self, name: str, bodies, position, quaternion, t: float) -> None:
        role = {
            bodies.drone: "drone", bodies.ugv: "ugv", bodies.trailer: "trailer",
            bodies.payload: "payload", "hook": "hook",
        }.get(name)  # fmt: skip
        position = [float(v) for v in position]
        quaternion = [float(v) for v in quaternion]
        if role is None:
            self.flight_log.log_transform(Topic.TF, self.ns(t), "world", name, position, quaternion)
        else:
            self.flight_log.log_pose(POSE_TOPICS[role], self.ns(t), position, quaternion)

    def rod(self, rod: RodTrack, t: float) -> None:
        alpha, beta = rod.angles
        alpha_rate, beta_rate = rod.rates
        values = {"alpha": alpha, "beta": beta, "alpha_rate": alpha_rate, "beta_rate": beta_rate}
        self.flight_log.log_scalars(Topic.ROD_ANGLES, self.ns(t), values)

    def tracking(self, error: float, vector: np.ndarray, now: float) -> None:
        x, y, z = vector
        values = {"hook_m": error, "hook_x_m": x, "hook_y_m": y, "hook_z_m": z}
        self.flight_log.log_scalars(Topic.TRACKING_ERROR, self.ns(now), values)

    def link(self, s: LinkStatistics, now: float) -> None:
        stats = LinkStats(
            link=s.uri,
            packets_sent=s.packets_sent,
            packets_received=s.packets_received,
            packets_lost=s.losses,  # the driver counts link losses, not lost packets
            latency_s=s.latency / 1000.0,
            link_quality=s.link_quality / 100.0,
        )
        self.flight_log.log_link(Topic.LINK, self.ns(now), stats)

    def timing(self, name: str, seconds: float, now: float) -> None:
        self.flight_log.log_timing(Topic.TIMING, self.ns(now), name, float(seconds))

    def outcome(self, outcome: PlanOutcome, wall_s: float) -> None:
        """The timings of a pipeline run, its forecast, and its plan and gains if it has one."""
        now = self.ns(time.monotonic())
        for stage, seconds in outcome.timings.items():
            self.flight_log.log_timing(Topic.TIMING, now, stage, seconds)
        self.flight_log.log_timing(Topic.TIMING, now, "pipeline", wall_s)
        verdict = "ready" if outcome.success else "failed"
        self.flight_log.log_event(
            Topic.EVENTS, now, "worker", "worker",
            f"plan {outcome.plan_id} {verdict} in {wall_s:.2f} s: {outcome.reason}",
            EventLevel.INFO if outcome.success else EventLevel.WARNING,
        )  # fmt: skip
        forecast = outcome.forecast
        if forecast is not None:
            self.flight_log.log_forecast(
                Topic.FORECAST,
                now,
                PayloadForecastLog(
                    outcome.plan_id, "world", forecast.times, forecast.position,
                    forecast.velocity, forecast.yaw, forecast.velocity_angle,
                ),
            )  # fmt: skip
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
        self.flight_log.log_plan(Topic.PLAN, now, plan)
        gains = GainScheduleLog(outcome.plan_id, outcome.gain_times, outcome.gains)
        self.flight_log.log_gains(Topic.GAINS, now, gains)

    def upload(self, outcome: PlanOutcome, slot: int, report: UploadReport) -> None:
        now = self.ns(time.monotonic())
        self.flight_log.log_timing(Topic.TIMING, now, "upload", report.duration)
        self.flight_log.log_bundle(
            Topic.BUNDLE, now, outcome.plan_id, slot, outcome.start_time, outcome.duration_s,
            outcome.bundle,
        )  # fmt: skip
