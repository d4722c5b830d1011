"""The mission state machine (issue 7 item 2): events in, actions out, nothing else.

connect → preflight → take off to the start pose → plan (predict, plan, gains, encode) →
upload and verify → start at an agreed time → track (replanning on terrain news or on the
payload drifting from its forecast: each replan is uploaded into the spare slot and started
at a stated switch time; a failed or late replan keeps the current plan) → the grasp seen
in the mocap → carry → land → done. The safety monitor's verdicts hold the mission, or end
it by landing or stopping the motors, from any phase.

:class:`MissionMachine` does no I/O and reads no clock: the shell (:mod:`groundstation.station`)
gives it events with the station time, executes the actions it returns and feeds their
outcomes back as events. Every phase change is a :class:`Transition` with a reason; so is
every switch to a replanned plan and every replan that is kept out.

Times are the station clock [s]. Plan times start at each plan's ``start_time``.
"""

import math
from dataclasses import dataclass, field, replace

import numpy as np

from groundstation.mission.events import (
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
    PayloadDropped,
    Phase,
    PlanReady,
    PreflightChecked,
    Release,
    Released,
    RequestPlan,
    RunPreflight,
    Safety,
    Start,
    StartAcknowledged,
    TakeOff,
    Tick,
    Transition,
    Upload,
    Uploaded,
    WorldChanged,
)
from groundstation.mission.safety import SafetyAction, SafetyVerdict
from groundstation.mission.timing import MissionTiming

FLYING = frozenset(
    {
        Phase.TAKEOFF,
        Phase.PLAN,
        Phase.UPLOAD,
        Phase.WAIT_START,
        Phase.TRACK,
        Phase.CARRY,
        Phase.RELEASE,
    }
)
"""Phases in which the drone is in the air and under the mission's control."""


FIRST_PLAN_ATTEMPTS = 3
TAIL_LEAD_S = 2.5
"""A plan's tail goes up this long before its head ends [s] (its upload takes about 0.5 s,
up to 1.5 s with 10 % radio loss; the rest is room to send it again)."""
TAIL_GRACE_S = 0.5
"""A tail still on its way when the head ends may start this much later [s]; the drone
holds the head's last point meanwhile. Later than that the mission lands."""
FIRST_PLAN_RETRY_S = 4.0
"""A failed first plan is asked again this much later than its start [s]."""
"""Cold plans tried before the mission lands for want of one in time."""


@dataclass
class _Request:
    plan_id: int
    start_time: float
    previous_plan_id: int | None
    requested_at: float
    ready: PlanReady | None = None
    slot: int | None = None


@dataclass
class _Tail:
    """The tail of the flying plan (:mod:`groundstation.bundling`): ``due`` to upload when
    no replan uses the spare slot, ``uploading``, ``starting``, ``pending`` (on board, starts
    at ``at``), or ``flying``."""

    plan_id: int
    slot: int
    at: float
    stage: str = "due"


@dataclass
class MissionCounters:
    """What happened to the replans."""

    replans_requested: int = 0
    replans_flown: int = 0
    replans_failed: int = 0
    replans_late: int = 0
    replans_skipped: int = 0
    reactions_s: list[float] = field(default_factory=list)
    """Per replan flown that was asked for while a plan flew: from its request (the
    deviation measured) to its reference flying onboard (the switch) [s]."""


class MissionMachine:
    """The mission's phases; feed it with :meth:`handle` (module docstring)."""

    def __init__(
        self, timing: MissionTiming | None = None, start_position: np.ndarray | None = None
    ) -> None:
        self.timing = timing or MissionTiming()
        self.start_position = None if start_position is None else np.asarray(start_position, float)
        """The start pose's position (3,) [m, world]; None accepts wherever take-off ends."""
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
        self.missed_at: float | None = None
        """When a missed grasp was seen [s], or None."""
        self.dropped_at: float | None = None
        """When the payload was seen to come off the hook while carried [s], or None."""
        self._request: _Request | None = None
        self._tail: _Tail | None = None
        self._replan_reason: str | None = None
        self._plans = 0
        self._entered = 0.0
        self._settled_since: float | None = None
        self._held_from: Phase | None = None
        self._first_attempts = 1
        self._refresh_due = False
        self._last_request = -math.inf
        """When the last plan was requested [s]."""
        self._replan_took = 0.0
        """Request to verified start of the last replan flown [s]; stretches the next lead."""

    # -- bookkeeping ------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    @property
    def replanning(self) -> bool:
        """A replan is being made, uploaded, or waits for its switch; or the flying plan's
        tail is on its way up (it holds the spare slot)."""
        tail_busy = self._tail is not None and self._tail.stage in ("uploading", "starting")
        return self._request is not None or self.next is not None or tail_busy

    def _go(self, now: float, phase: Phase, reason: str, level: str = "info") -> None:
        self.transitions.append(Transition(now, self.phase, phase, reason, level))
        self.phase, self._entered = phase, now

    def _note(self, now: float, reason: str, level: str = "info") -> None:
        self.transitions.append(Transition(now, self.phase, self.phase, reason, level))

    def _finish(self, now: float, outcome: str, level: str = "info") -> list[Action]:
        self.outcome = outcome
        self._go(now, Phase.DONE, outcome, level)
        return [Finish(outcome)]

    def _land(self, now: float, reason: str, level: str = "info") -> list[Action]:
        if self.phase in (Phase.LAND, Phase.DONE):
            return []
        if self.phase in (Phase.CONNECT, Phase.PREFLIGHT):
            return self._finish(now, f"ended before take-off: {reason}", level)
        self.outcome = reason
        self._go(now, Phase.LAND, reason, level)
        return [Land(reason)]

    def _new_request(
        self, now: float, start_time: float, previous: int | None, from_flight: bool, reason: str
    ) -> list[Action]:
        self._plans += 1
        self._last_request = now
        self._request = _Request(self._plans, start_time, previous, now)
        return [RequestPlan(self._plans, start_time, previous, from_flight, reason)]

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
            seen = f"grasp seen in the mocap at {event.time:.2f} s"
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
        if isinstance(event, PayloadDropped) and self.phase is Phase.CARRY:
            self.dropped_at = event.time
            return self._land(
                now, f"the payload fell off the hook at {event.time:.2f} s", "warning"
            )
        if isinstance(event, Released) and self.phase is Phase.RELEASE:
            if event.success:
                return self._land(now, f"{self.outcome}; {event.reason}")
            return self._land(now, f"{self.outcome}; release failed: {event.reason}", "warning")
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
            self.counters.replans_flown += 1
            if self.active.requested_at >= old.start_time:  # asked while the old plan flew
                self.counters.reactions_s.append(now - self.active.requested_at)
            self._note(
                now,
                f"switched from plan {old.plan_id} to plan {self.active.plan_id} "
                f"(slot {self.active.slot})",
            )
        active = self.active
        if self.phase is Phase.WAIT_START and active is not None and now >= active.start_time:
            self._refresh_due = False  # started: the periodic refresh takes over
            self._go(now, Phase.TRACK, f"plan {active.plan_id} started at the agreed time")
        if self.phase in (Phase.TRACK, Phase.CARRY) and now >= active.end_time:
            if self.grasped_at is not None:
                self.outcome = f"plan {active.plan_id} flown with the payload: delivered"
                self._go(now, Phase.RELEASE, "at the target: setting the payload down")
                return [Release()]
            return self._land(now, f"plan {active.plan_id} ended without a grasp", "warning")
        tail_actions = self._tend_tail(now)
        if tail_actions:
            return tail_actions
        idle = not self.replanning
        if self._refresh_due and idle and active.start_time - now <= self.timing.refresh_lead_s:
            self._refresh_due = False
            return self._replan("refresh the forecast before the start", now)
        if self._replan_reason is not None and idle:
            return self._replan(self._replan_reason, now)
        if idle and self.phase is Phase.TRACK and active.grasp_at is not None:
            return self._refresh_forecast(now)
        return []

    def _refresh_forecast(self, now: float) -> list[Action]:
        """While tracking towards the grasp, replan every ``track_refresh_s`` and once more
        as late as a replan can still switch in (the last forecast is then as short as it
        can be: on the class campaign the periodic one alone left it 4-5 s old at the grasp
        in a third of the runs)."""
        refresh, active = self.timing.track_refresh_s, self.active
        latest = active.grasp_at - self.timing.replan_cutoff_s
        if refresh == 0 or now + self._replan_lead() >= latest:
            return []
        last = max(self._last_request, active.start_time)
        final = latest - self._replan_lead() - 2 * self.timing.step_s  # the switch: on the grid
        if now - last >= refresh:
            return self._replan(f"no fresh forecast for {refresh:g} s before the grasp", now)
        # the flying forecast's age counts from its measurement (the request), not its switch
        if now >= final and final - self._last_request >= refresh / 2:
            return self._replan("the last forecast before the grasp", now)
        return []

    def _tend_tail(self, now: float) -> list[Action]:
        """The flying plan's tail: uploaded into the spare slot ``TAIL_LEAD_S`` before the
        head ends unless a replan takes over first (replans switch in before that, or wait
        until the tail flies), started at the head's end, where it takes the head's place."""
        active = self.active
        if active is None or active.tail_offset_s is None or now < active.start_time:
            return []
        tail = self._tail
        if tail is None or tail.plan_id != active.plan_id:
            at = active.start_time + active.tail_offset_s
            tail = self._tail = _Tail(active.plan_id, 1 - active.slot, at)
        if now >= tail.at:
            if tail.stage == "pending":
                tail.stage = "flying"
                self.active = replace(active, slot=tail.slot)
                self._note(now, f"plan {tail.plan_id} flies its tail (slot {tail.slot})")
            elif tail.stage != "flying" and (
                tail.stage == "due" or now >= tail.at + TAIL_GRACE_S
            ):  # meanwhile the drone holds the head's last point
                reason = f"the tail of plan {tail.plan_id} was not on board at {tail.at:.2f} s"
                return self._land(now, reason, "error")
            return []
        idle = self._request is None and self.next is None
        if tail.stage == "due" and idle and now >= tail.at - TAIL_LEAD_S:
            tail.stage = "uploading"
            return [Upload(tail.plan_id, tail.slot, tail=True)]
        return []

    def _tail_pipeline(self, event: Uploaded | StartAcknowledged, now: float) -> list[Action]:
        tail, active = self._tail, self.active
        if tail is None or event.plan_id != tail.plan_id or active is None:
            return []
        if active.plan_id != tail.plan_id or self.phase not in FLYING:
            return []
        if isinstance(event, Uploaded):
            if event.success and now < tail.at + TAIL_GRACE_S:  # a late one starts at once
                tail.stage = "starting"
                return [Start(tail.plan_id, tail.slot, tail.at, tail=True)]
            why = f"upload failed: {event.reason}" if not event.success else "verified too late"
        elif event.success:
            tail.stage = "pending"
            self._note(now, f"tail of plan {tail.plan_id} verified in slot {tail.slot}, "
                            f"starts at {tail.at:.2f} s")  # fmt: skip
            return []
        else:
            why = f"the drone refused to start it: {event.reason}"
        tail.stage = "due"  # again while there is time; a tail missing at its start lands
        self._note(now, f"tail of plan {tail.plan_id}: {why}; sending it again", "warning")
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

    # -- planning, uploads, starts ----------------------------------------------------------

    def _too_late(self, request: _Request, first: bool, now: float) -> bool:
        """Whether ``request`` can no longer be started: a first plan must be on board
        ``start_margin_s`` before its start, a replan before ``late_join_s`` after it."""
        join = 0.0 if first else self.timing.late_join_s
        return now + self.timing.start_margin_s >= request.start_time + join

    def _pipeline(self, event: PlanReady | Uploaded | StartAcknowledged, now: float):
        request = self._request
        if request is None or event.plan_id != request.plan_id:
            return []
        first = request.previous_plan_id is None or self.active is None
        usable = self.phase in (Phase.PLAN, Phase.UPLOAD, Phase.WAIT_START, Phase.TRACK)
        if isinstance(event, PlanReady):
            request.ready = event
            if not event.success:
                return self._rejected(request, f"plan {event.plan_id} failed: {event.reason}", now)
            if first and event.start_time is not None and event.start_time > request.start_time:
                later = event.start_time - request.start_time
                self._note(now, f"plan {event.plan_id} starts {later:.2f} s later than asked, "
                                "when the payload comes near the drone")  # fmt: skip
                request.start_time = event.start_time
            if not usable:
                return self._rejected(
                    request, f"plan {event.plan_id} ready while {self.phase}", now
                )
            if self._too_late(request, first, now):
                return self._rejected(
                    request, f"plan {event.plan_id} ready after its start time", now, late=True
                )
            request.slot = 0 if self.active is None else 1 - self.active.slot
            if self.phase is Phase.PLAN:
                self._go(now, Phase.UPLOAD, f"plan {event.plan_id} ready: {event.reason}")
            return [Upload(event.plan_id, request.slot)]
        if isinstance(event, Uploaded):
            if not event.success:
                return self._rejected(request, f"upload failed: {event.reason}", now)
            if not usable:
                return self._rejected(request, f"upload done while {self.phase}", now)
            if self._too_late(request, first, now):
                return self._rejected(
                    request, f"plan {event.plan_id} verified too late to start", now, late=True
                )
            return [Start(event.plan_id, event.slot, request.start_time)]
        if not event.success:
            return self._rejected(request, f"drone refused to start: {event.reason}", now)
        ready = request.ready
        flown = FlownPlan(
            event.plan_id,
            event.slot,
            request.start_time,
            ready.duration_s,
            ready.grasp_time_s,
            request.requested_at,
            ready.tail_offset_s,
        )
        self._request = None
        if not first:
            self._replan_took = now - request.requested_at
        if first:
            self.active = flown
            self._go(
                now,
                Phase.WAIT_START,
                f"plan {flown.plan_id} verified in slot {flown.slot}, starts at "
                f"{flown.start_time:.2f} s",
            )
            self._refresh_due = self.timing.refresh_lead_s > 0
        else:
            self.next = flown
            self._note(
                now,
                f"plan {flown.plan_id} verified in slot {flown.slot}, switches in at "
                f"{flown.start_time:.2f} s",
            )
        return []

    def _rejected(self, request: _Request, reason: str, now: float, late: bool = False):
        """A plan that will not fly. A first plan is made again, at most
        ``FIRST_PLAN_ATTEMPTS`` times in all: a late one with a lead 1.5 times what it took,
        a failed one starting ``FIRST_PLAN_RETRY_S`` later (the payload elsewhere on its
        path, the solver another problem); then the mission lands. A failed replan is
        dropped and the current plan kept."""
        self._request = None
        if self.active is None:
            if self.phase not in (Phase.PLAN, Phase.UPLOAD):
                return []
            if self._first_attempts < FIRST_PLAN_ATTEMPTS:
                self._first_attempts += 1
                lead = max(self.timing.first_plan_lead_s, 1.5 * (now - request.requested_at))
                if not late:
                    lead = max(lead, request.start_time + FIRST_PLAN_RETRY_S - now)
                self._note(now, f"{reason}; planning again with a {lead:.1f} s lead", "warning")
                if self.phase is Phase.UPLOAD:
                    self._go(now, Phase.PLAN, f"plan {request.plan_id} will not fly")
                why = "the last plan was late" if late else "the last plan failed"
                return self._new_request(now, now + lead, None, False, why)
            return self._land(now, f"no plan to fly: {reason}", "error")
        if late:
            self.counters.replans_late += 1
        else:
            self.counters.replans_failed += 1
        self._note(now, f"{reason}; keeping plan {self.active.plan_id}", "warning")
        return []

    def _world_changed(self, reason: str, now: float) -> list[Action]:
        if self.phase in (Phase.PLAN, Phase.UPLOAD):
            self._replan_reason = reason  # the plan being made may not know it yet
            return []
        if self.phase not in (Phase.WAIT_START, Phase.TRACK):
            return []
        if self.replanning:
            self._replan_reason = reason  # replan again once the current one is settled
            return []
        return self._replan(reason, now)

    def _replan_lead(self) -> float:
        """How long after its request a replan may switch in [s]: stretched by the last one."""
        return max(self.timing.replan_lead_s, 1.25 * self._replan_took)

    def _replan(self, reason: str, now: float) -> list[Action]:
        """Request a replan from the plan flown at the switch time, if there is still time."""
        self._replan_reason = None
        active = self.active
        step = self.timing.step_s
        earliest = max(now + self._replan_lead(), active.start_time)
        switch = active.start_time + step * math.ceil((earliest - active.start_time) / step - 1e-9)
        grasp = active.grasp_at
        tail = self._tail
        if (
            tail is not None
            and tail.plan_id == active.plan_id
            and tail.stage != "flying"
            and switch > tail.at - TAIL_LEAD_S
        ):  # the tail goes up into the spare slot first; the replan follows once it flies
            self._replan_reason = reason
            return []
        if grasp is None or switch > grasp - self.timing.replan_cutoff_s:
            self.counters.replans_skipped += 1
            self._note(now, f"{reason}: too close to the grasp to replan; keeping the plan")
            return []
        self.counters.replans_requested += 1
        self._note(now, f"replanning: {reason}")
        return self._new_request(now, switch, active.plan_id, True, reason)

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
    "Phase",
    "PlanReady",
    "PreflightChecked",
    "Release",
    "Released",
    "RequestPlan",
    "RunPreflight",
    "Safety",
    "Start",
    "StartAcknowledged",
    "TakeOff",
    "Tick",
    "Transition",
    "Upload",
    "Uploaded",
    "WorldChanged",
    "describe",
]
