"""The mission state machine: events in, actions out, nothing else.

connect → preflight → take off to the start pose → plan (predict, plan, gains, encode) →
upload and verify → start at an agreed time → track (replanning on terrain news or on the
payload drifting from its forecast: each replan is uploaded into the spare slot and started
at a stated switch time; a failed or late replan keeps the current plan) → the grasp seen
in the mocap → carry → land → done. The safety monitor's verdicts hold the mission, or end
it by landing or stopping the motors, from any phase.

:class:`MissionMachine` does no I/O and reads no clock: the shell (:mod:`groundstation.station`)
gives it events with the station time, executes the actions it returns and feeds their
outcomes back as events. Every phase change is a :class:`Transition` with a reason; so is
every switch to a replanned plan and every replan that is kept out. The transitions that
report the drone starting to fly a plan (the first plan's start, a replan's switch, a
tail's) also carry it as a :class:`PlanSwitch`.

Times are the station clock [s]. Plan times start at each plan's ``start_time``.
"""

import math

import numpy as np

from groundstation.mission.events import (
    BEFORE_GRASP,
    FLYING,
    Action,
    Connected,
    EmergencyStop,
    Event,
    Failure,
    Finish,
    FlownPlan,
    GraspDetected,
    GraspMissed,
    Interrupted,
    Land,
    Landed,
    PayloadAfterMiss,
    PayloadDropped,
    PayloadLeftTrailer,
    Phase,
    PlanReady,
    PlanSwitch,
    PreflightChecked,
    Release,
    Released,
    RequestPlan,
    RunPreflight,
    Safety,
    Start,
    StartAcknowledged,
    TailReady,
    TakeOff,
    Tick,
    Transition,
    Upload,
    Uploaded,
    WorldChanged,
)
from groundstation.mission.plan_flow import MissionCounters, PlanFlow
from groundstation.mission.safety import SafetyAction, SafetyVerdict
from groundstation.mission.timing import MissionTiming


class MissionMachine(PlanFlow):
    """The mission's phases; feed it with :meth:`handle` (module docstring)."""

    def __init__(
        self,
        timing: MissionTiming | None = None,
        start_position: np.ndarray | None = None,
        lap_s: float = math.inf,
        duration_s: float = 0.0,
        clock_origin: float = 0.0,
        step_s: float = 0.05,
    ) -> None:
        self.timing = timing or MissionTiming()
        self.step_s = float(step_s)
        """The planner's grid [s] (the mission's ``planner.step_s``): switch times lie on the
        active plan's grid."""
        self.start_position = None if start_position is None else np.asarray(start_position, float)
        """The start pose's position (3,) [m, world]; None accepts wherever take-off ends."""
        self.lap_s, self.duration_s = lap_s, duration_s
        """One lap of the UGV and the mission's duration [s]: attempt n at the grasp grasps
        by the duration plus n laps after the take-off (:meth:`grasp_by`)."""
        self.clock_origin = clock_origin
        """The station time the transitions' texts count from [s] (the station's start)."""
        self.takeoff_at: float | None = None
        self.phase = Phase.CONNECT
        self.transitions: list[Transition] = []
        self.counters = MissionCounters()
        self.active: FlownPlan | None = None
        """The plan the drone flies (or will fly from its start time)."""
        self.next: FlownPlan | None = None
        """An accepted replan waiting for its switch time."""
        self.grasped_at: float | None = None
        self.outcome: str | None = None
        self.landed = False
        """True once the landing was confirmed (the drone down and still)."""
        self.released = False
        """True once the payload was set down at the target and the hook backed out of its
        loop (the release succeeded)."""
        self.missed_at: float | None = None
        """When a missed grasp was seen [s], or None."""
        self.dropped_at: float | None = None
        """When the payload was seen to come off the hook while carried [s], or None."""
        self.left_trailer_at: float | None = None
        """When the payload was seen off the UGV's trailer before any grasp [s], or None."""
        self._request = None
        self._tail = None
        self._tails_made: dict[int, str | None] = {}
        self._replan_reason: str | None = None
        self._replan_asked_at: float | None = None
        self._plans = 0
        self._entered = 0.0
        self._settled_since: float | None = None
        self._held_from: Phase | None = None
        self._first_attempts = 1
        self._attempt_due = False
        self.attempt_started_at: float | None = None
        """When the latest new attempt's plan switched in [s], or None."""
        self._attempt_plan: int | None = None
        """The plan id of the latest new attempt, until it switches in."""
        self._attempt_window = 0.0
        """How long after its switch the latest new attempt's window opens [s]."""
        self._attempt_retried = False
        """The latest new attempt's plan was asked once more (it failed or came late)."""
        self._refresh_due = False
        self._last_request = -math.inf
        """When the last plan was requested [s]."""
        self._replan_took = {False: 0.0, True: 0.0}
        """Request to verified start of the last replan flown [s]; stretches the next lead."""

    # -- bookkeeping ------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    # -- the machine ------------------------------------------------------------------------

    def handle(self, event: Event, now: float) -> list[Action]:
        """Take ``event`` at station time ``now`` [s]; return the actions to execute."""
        if self.phase is Phase.DONE:
            return []
        if isinstance(event, Safety):
            return self._safety(event.verdict, now)
        if isinstance(event, Interrupted):
            return self._land(now, f"operator: {event.reason}", "warning")
        if isinstance(event, Failure):
            return self._land(now, f"failure: {event.reason}", "error")
        if isinstance(event, Landed):
            if self.phase is Phase.LAND:
                self.landed = True
                return self._finish(now, self.outcome or "landed")
            return []
        if isinstance(event, GraspDetected) and self.grasped_at is None:
            self.grasped_at = event.time
            seen = f"grasp seen in the mocap at {self.clock_text(event.time)}"
            if self.missed_at is not None:
                seen += " after the miss test gave up: the drone is told it carries the payload"
            if self.phase is Phase.TRACK:
                self._go(now, Phase.CARRY, seen)
            else:
                self._note(now, seen)
            return []
        if isinstance(event, GraspMissed) and self.grasped_at is None:
            self.missed_at = event.time
            self._note(now, "grasp missed: the payload is not on the hook; the drone is told "
                            "to carry none", "warning")  # fmt: skip
            return []
        if isinstance(event, PayloadAfterMiss) and self.missed_at is not None:
            if self.phase is not Phase.TRACK or self.attempt >= self.timing.grasp_attempts:
                return []
            if event.knocked is not None:
                self._note(now, f"no other attempt at the grasp: {event.knocked}")
                return []
            self._attempt_due, self._attempt_window = True, self.timing.attempt_window_lead_s
            self._attempt_retried = False
            return [] if self.replanning else self._next_attempt(now, self._attempt_window)
        if (
            isinstance(event, PayloadLeftTrailer)
            and self.grasped_at is None
            and self.missed_at is None
            and self.phase in BEFORE_GRASP
        ):
            self.left_trailer_at = event.time
            reason = (f"the payload fell off the trailer at {self.clock_text(event.time)}, "
                      f"before the grasp: nothing to grasp ({event.how})")  # fmt: skip
            return self._land(now, reason, "warning")
        if isinstance(event, PayloadDropped) and self.phase is Phase.CARRY:
            self.dropped_at = event.time
            return self._land(
                now, f"the payload fell off the hook at {self.clock_text(event.time)}", "warning"
            )
        if isinstance(event, Released) and self.phase is Phase.RELEASE:
            self.released = event.success
            if event.success:
                return self._land(now, f"{self.outcome}; {event.reason}")
            return self._land(now, f"{self.outcome}; release failed: {event.reason}", "warning")
        if isinstance(event, TailReady):
            return self._tail_made(event, now)
        if isinstance(event, Uploaded | StartAcknowledged) and event.tail:
            return self._tail_pipeline(event, now)
        if isinstance(event, PlanReady | Uploaded | StartAcknowledged):
            return self._pipeline(event, now)
        if isinstance(event, WorldChanged):
            return self._world_changed(event.reason, now)
        handler = {
            Phase.CONNECT: self._connect,
            Phase.PREFLIGHT: self._preflight,
            Phase.TAKEOFF: self._takeoff,
            Phase.HOLD: self._hold,
            Phase.RELEASE: self._releasing,
            Phase.LAND: self._landing,
        }.get(self.phase, self._flying)
        return handler(event, now)

    def _connect(self, event: Event, now: float) -> list[Action]:
        if isinstance(event, Connected):
            self._go(now, Phase.PREFLIGHT, "link and motion capture connected")
            return [RunPreflight()]
        return []

    def _preflight(self, event: Event, now: float) -> list[Action]:
        if not isinstance(event, PreflightChecked):
            return []
        if event.problems:
            return self._finish(
                now, "refused before take-off: " + "; ".join(event.problems), "error"
            )
        self._go(now, Phase.TAKEOFF, "preflight checks passed")
        self.takeoff_at = now
        return [TakeOff(self.timing.takeoff_duration_s)]

    def _takeoff(self, event: Event, now: float) -> list[Action]:
        if not isinstance(event, Tick):
            return []
        timing = self.timing
        if now - self._entered > timing.takeoff_timeout_s:
            return self._land(
                now, f"not at the start pose {timing.takeoff_timeout_s} s after take-off", "error"
            )
        if event.drone_position is None or not self._near_start(event.drone_position):
            self._settled_since = None
            return []
        self._settled_since = self._settled_since if self._settled_since is not None else now
        if now - self._settled_since < timing.settle_s:
            return []
        self._go(now, Phase.PLAN, "at the start pose")
        return self._new_request(
            now, now + timing.first_plan_lead_s, None, False, "first plan from the start pose"
        )

    def _near_start(self, position: np.ndarray) -> bool:
        if self.start_position is None:
            return True
        error = np.linalg.norm(np.asarray(position, float) - self.start_position)
        return bool(error <= self.timing.start_tolerance_m)

    def _flying(self, event: Event, now: float) -> list[Action]:
        if not isinstance(event, Tick):
            return []
        if self.next is not None and now >= self.next.start_time:
            old, self.active, self.next = self.active, self.next, None
            attempt = self.active.plan_id == self._attempt_plan
            if attempt:
                self.counters.attempts_flown += 1
            else:
                self.counters.replans_flown += 1
            if self.active.requested_at >= old.start_time and not attempt:  # asked in flight
                self.counters.reactions_s.append(now - self.active.requested_at)
            new = self.active
            self._note(
                now,
                f"switched from plan {old.plan_id} to plan {new.plan_id} (slot {new.slot})",
                switch=PlanSwitch("replan", new.plan_id, old.plan_id, new.slot, new.start_time),
            )
            if attempt:  # a new attempt: the last miss is behind
                self.missed_at, self._attempt_plan = None, None
                self.attempt_started_at = now
        active = self.active
        if self.phase is Phase.WAIT_START and active is not None and now >= active.start_time:
            self._refresh_due = False  # started: the periodic refresh takes over
            started = PlanSwitch("start", active.plan_id, None, active.slot, active.start_time)
            reason = f"plan {active.plan_id} started at the agreed time"
            self._go(now, Phase.TRACK, reason, switch=started)
        if self.phase in (Phase.TRACK, Phase.CARRY) and now >= active.end_time:
            if self.grasped_at is not None:
                self.outcome = f"plan {active.plan_id} flown with the payload: delivered"
                if self.attempt > 1:
                    self.outcome += f" (grasped at attempt {self.attempt})"
                self._go(now, Phase.RELEASE, "at the target: setting the payload down")
                return [Release()]
            tries = f" after {self.attempt} attempts" if self.attempt > 1 else ""
            return self._land(now, f"plan {active.plan_id} ended without a grasp{tries}", "warning")
        tail_actions = self._tend_tail(now)
        if tail_actions:
            return tail_actions
        idle = not self.replanning
        if self._refresh_due and idle and active.start_time - now <= self.timing.refresh_lead_s:
            self._refresh_due = False
            return self._replan("refresh the forecast before the start", now)
        if self._attempt_due and idle and self.phase is Phase.TRACK:
            return self._next_attempt(now, self._attempt_window)
        if self._replan_reason is not None and idle:
            return self._replan(self._replan_reason, now)
        if idle and self.phase is Phase.TRACK and active.grasp_at is not None:
            return self._refresh_forecast(now)
        return []

    def _hold(self, event: Event, now: float) -> list[Action]:
        if isinstance(event, Tick) and now - self._entered > self.timing.max_hold_s:
            return self._land(now, f"held for longer than {self.timing.max_hold_s} s", "error")
        return []

    def _releasing(self, event: Event, now: float) -> list[Action]:
        if isinstance(event, Tick) and now - self._entered > self.timing.release_timeout_s:
            reason = f"{self.outcome}; release not done in {self.timing.release_timeout_s} s"
            return self._land(now, reason, "warning")
        return []

    def _landing(self, event: Event, now: float) -> list[Action]:
        if isinstance(event, Tick) and now - self._entered > self.timing.land_timeout_s:
            return self._finish(
                now, f"{self.outcome} (landing not confirmed in {self.timing.land_timeout_s} s)"
            )
        return []

    # -- safety -----------------------------------------------------------------------------

    def _safety(self, verdict: SafetyVerdict, now: float) -> list[Action]:
        if verdict.action is SafetyAction.EMERGENCY_STOP:
            if self.phase in (Phase.CONNECT, Phase.PREFLIGHT):
                return self._finish(now, f"safety: {verdict.reason}", "error")
            actions: list[Action] = [EmergencyStop(verdict.reason)]
            return actions + self._finish(now, f"emergency stop: {verdict.reason}", "error")
        if verdict.action is SafetyAction.LAND:
            return self._land(now, f"safety: {verdict.reason}", "error")
        if verdict.action is SafetyAction.HOLD:
            if self.phase in FLYING:
                self._held_from = self.phase
                self._go(now, Phase.HOLD, f"safety: {verdict.reason}", "warning")
            return []
        if self.phase is Phase.HOLD:
            resume = self._held_from or Phase.TAKEOFF
            if self.active is not None and now >= self.active.start_time:
                resume = Phase.CARRY if self.grasped_at is not None else Phase.TRACK
            if self._held_from is Phase.RELEASE:
                resume = Phase.RELEASE
            self._go(now, resume, f"safety: {verdict.reason} again")
            if resume in (Phase.PLAN, Phase.UPLOAD) and self._request is None:
                self.phase = Phase.PLAN
                lead = self.timing.first_plan_lead_s
                return self._new_request(now, now + lead, None, False, "plan again after a hold")
        return []


def describe(transitions: list[Transition]) -> list[str]:
    """One line per transition, for reports."""
    return [
        f"{t.time:9.3f} s  {t.from_phase:>10} → {t.to_phase:<10} {t.reason}" for t in transitions
    ]


__all__ = [
    "BEFORE_GRASP",
    "Action",
    "Connected",
    "EmergencyStop",
    "Event",
    "Failure",
    "Finish",
    "FlownPlan",
    "GraspDetected",
    "GraspMissed",
    "Interrupted",
    "Land",
    "Landed",
    "MissionCounters",
    "MissionMachine",
    "MissionTiming",
    "PayloadAfterMiss",
    "PayloadDropped",
    "PayloadLeftTrailer",
    "Phase",
    "PlanReady",
    "PlanSwitch",
    "PreflightChecked",
    "Release",
    "Released",
    "RequestPlan",
    "RunPreflight",
    "Safety",
    "Start",
    "StartAcknowledged",
    "TailReady",
    "TakeOff",
    "Tick",
    "Transition",
    "Upload",
    "Uploaded",
    "WorldChanged",
    "describe",
]
