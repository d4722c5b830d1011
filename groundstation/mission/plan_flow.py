"""The plan side of the mission machine: requests, uploads, starts, switches and tails.

:class:`PlanFlow` is the part of :class:`~groundstation.mission.state_machine.MissionMachine`
that follows a plan from its request to the drone: a :class:`RequestPlan` for the worker,
the :class:`Upload` of its bundle into a slot when it is ready, the :class:`Start` at its
agreed time once verified, and a switch to it at that time (the machine's tick). While a
plan flies it asks for replans (terrain news, the payload off its forecast, a periodic
refresh, one last forecast as late as a replan can still switch in), keeps a replan out
when it would switch in too close to the grasp, and sends the flying plan's tail
(:mod:`groundstation.bundling`) into the spare slot before the head ends. A failed or late
replan keeps the flying plan; a failed first plan is tried again, then the mission lands.
After a missed grasp it asks for a new attempt (:meth:`PlanFlow._next_attempt`): a cold plan
from the flying plan's state that switches in like a replan.

No I/O and no clock here either: the machine's ``handle`` routes the planning events to
these methods with the station time.
"""

import math
from dataclasses import dataclass, field

from groundstation.mission.events import (
    Action,
    Finish,
    FlownPlan,
    Land,
    Phase,
    PlanReady,
    PlanSwitch,
    RequestPlan,
    Start,
    StartAcknowledged,
    Transition,
    Upload,
    Uploaded,
)
from groundstation.mission.tail_flow import (
    TAIL_YIELD_S,
    TailFlow,
)
from groundstation.mission.timing import MissionTiming
from groundstation.plan.options import RECHOOSE_LEAD_S

FIRST_PLAN_ATTEMPTS = 3
"""Cold plans tried before the mission lands for want of one in time."""
FIRST_PLAN_RETRY_S = 4.0
"""A failed first plan is asked again this much later than its start [s]."""
ATTEMPT_BEFORE_TAIL_S = 1.0
"""A new attempt may take the spare slot from a tail not yet sent if it switches in this long
before the tail starts [s]: time to send the tail after all if the attempt fails to plan."""
MIN_ATTEMPT_WINDOW_S = 1.0
"""The shortest grasp window of a new attempt [s]."""
ATTEMPT_LATER_S = 2.0
"""A new attempt at the grasp whose plan failed is asked once more, its window opening this
much later [s] (from a drone still flying fast after the miss, a window 3 s on is sometimes
out of reach); one whose plan came too late to switch in is asked once more with the switch
1.5 times as far ahead as that plan took (a real-time run beside a CPU-bound process)."""


@dataclass
class _Request:
    plan_id: int
    start_time: float
    previous_plan_id: int | None
    requested_at: float
    asked_at: float
    """When the replan was first wanted [s]: its request may wait for a slot."""
    ready: PlanReady | None = None
    slot: int | None = None


@dataclass
class MissionCounters:
    """What happened to the replans."""

    replans_requested: int = 0
    replans_flown: int = 0
    replans_failed: int = 0
    replans_late: int = 0
    replans_skipped: int = 0
    attempts_flown: int = 0
    """New attempts at the grasp switched in after a miss (not counted as replans)."""
    reactions_s: list[float] = field(default_factory=list)
    """Per replan flown that was asked for while a plan flew: from its request (the
    deviation measured) to its reference flying onboard (the switch) [s]."""


class PlanFlow(TailFlow):
    """Requests, uploads, starts and tails of the mission's plans (module docstring), and
    the bookkeeping of phases and notes both this and the machine use; the base of
    :class:`~groundstation.mission.state_machine.MissionMachine`, which sets up the state
    declared here."""

    timing: MissionTiming
    counters: MissionCounters
    outcome: str | None
    _entered: float
    phase: Phase
    transitions: list[Transition]
    active: FlownPlan | None
    next: FlownPlan | None
    _request: _Request | None
    _replan_reason: str | None
    _replan_asked_at: float | None
    """When the deferred ``_replan_reason`` first arose [s]."""
    _plans: int
    _first_attempts: int
    _attempt_due: bool
    _attempt_plan: int | None
    _attempt_window: float
    takeoff_at: float | None
    lap_s: float
    duration_s: float
    _refresh_due: bool
    _last_request: float
    _replan_took: dict[bool, float]
    """Request to verified start of the last replan flown, near (False) and far (True) from
    the grasp (:meth:`_far`) [s]; stretches the next lead of its kind."""

    def _go(
        self,
        now: float,
        phase: Phase,
        reason: str,
        level: str = "info",
        switch: PlanSwitch | None = None,
    ) -> None:
        self.transitions.append(Transition(now, self.phase, phase, reason, level, switch))
        self.phase, self._entered = phase, now

    def clock_text(self, time: float) -> str:
        """A station time [s] as the transitions' texts give it: since ``clock_origin``."""
        return f"{time - self.clock_origin:.2f} s"

    def _note(
        self, now: float, reason: str, level: str = "info", switch: PlanSwitch | None = None
    ) -> None:
        self.transitions.append(Transition(now, self.phase, self.phase, reason, level, switch))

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

    @property
    def replanning(self) -> bool:
        """A replan is being made, uploaded, or waits for its switch; or the flying plan's
        tail is on its way up (it holds the spare slot)."""
        tail_busy = self._tail is not None and self._tail.stage in ("uploading", "starting")
        return self._request is not None or self.next is not None or tail_busy

    def _new_request(
        self,
        now: float,
        start_time: float,
        previous: int | None,
        from_flight: bool,
        reason: str,
        window_lead_s: float | None = None,
        grasp_by: float = math.inf,
        asked_at: float | None = None,
    ) -> list[Action]:
        """Ask for a plan; with ``window_lead_s`` a new attempt at the grasp whose window
        opens that long after ``start_time`` [s] and closes by ``grasp_by`` [s];
        ``asked_at`` [s] when it was first wanted (default now)."""
        self._plans += 1
        self._last_request = now
        asked = now if asked_at is None else asked_at
        self._request = _Request(self._plans, start_time, previous, now, asked)
        attempt = window_lead_s is not None
        lead = window_lead_s or 0.0
        return [
            RequestPlan(
                self._plans, start_time, previous, from_flight, reason, attempt, lead, grasp_by
            )
        ]

    @property
    def attempt(self) -> int:
        """The attempt at the grasp the flying plan makes (1, 2, ...)."""
        return 1 + self.counters.attempts_flown

    def grasp_by(self, attempt: int) -> float:
        """When attempt ``attempt`` (1, 2, ...) at the grasp must have grasped [s]: the
        mission's duration plus ``attempt`` laps of the UGV after the take-off (the first
        attempt within the duration and a lap, each new one on a later lap)."""
        takeoff = self.takeoff_at if self.takeoff_at is not None else 0.0
        return takeoff + self.duration_s + attempt * self.lap_s

    def _next_attempt(
        self, now: float, window_lead_s: float | None = None, switch_lead_s: float | None = None
    ) -> list[Action]:
        """After a missed grasp, ask for a new attempt (:class:`RequestPlan`'s
        ``new_attempt``) switching in ``switch_lead_s`` (``attempt_lead_s`` unless given)
        from now, on the flying plan's
        grid, while the flying plan still lasts; else none. A plan in two parts: the attempt
        takes the spare slot if it switches in ``ATTEMPT_BEFORE_TAIL_S`` before the tail
        starts, with the tail not yet on its way; else it waits until the tail flies. The
        grasp window opens ``window_lead_s`` after the switch (``attempt_window_lead_s``
        unless given) and ends by the attempt's deadline (:meth:`grasp_by`), at least
        ``MIN_ATTEMPT_WINDOW_S`` after it opens, or no attempt is made."""
        active, timing = self.active, self.timing
        lead = timing.attempt_window_lead_s if window_lead_s is None else window_lead_s
        tail = self._tail
        step = self.step_s
        earliest = now + (timing.attempt_lead_s if switch_lead_s is None else switch_lead_s)
        switch = active.start_time + step * math.ceil((earliest - active.start_time) / step - 1e-9)
        tail_due = active.tail_offset_s is not None and (
            tail is None or tail.plan_id != active.plan_id or tail.stage != "flying"
        )
        if tail_due:
            tail_at = active.start_time + active.tail_offset_s
            tail_unsent = tail is None or tail.plan_id != active.plan_id or tail.stage == "due"
            if not (tail_unsent and switch <= tail_at - ATTEMPT_BEFORE_TAIL_S):
                self._attempt_due, self._attempt_window = True, lead  # once the tail flies
                return []
        elif switch > active.end_time - timing.start_margin_s:
            self._attempt_due = False
            self._note(now, f"no time for another attempt at the grasp before plan "
                            f"{active.plan_id} ends", "warning")  # fmt: skip
            return []
        self._attempt_due = False
        attempt = self.attempt + 1
        grasp_by = self.grasp_by(attempt)
        if switch + lead + MIN_ATTEMPT_WINDOW_S > grasp_by:
            self._note(now, f"no time for attempt {attempt} at the grasp: it would come more "
                            f"than the mission's duration and {attempt} laps of the UGV "
                            f"({grasp_by - (self.takeoff_at or 0.0):.1f} s) after the take-off",
                            "warning")  # fmt: skip
            return []
        self._attempt_plan = self._plans + 1
        reason = f"attempt {attempt} at the grasp"
        self._note(now, f"{reason}: planning it from plan {active.plan_id}, switching in at "
                        f"{self.clock_text(switch)}")  # fmt: skip
        self._attempt_window = lead
        return self._new_request(
            now, switch, active.plan_id, True, reason, window_lead_s=lead, grasp_by=grasp_by
        )

    def _refresh_forecast(self, now: float) -> list[Action]:
        """While tracking towards the grasp, replan every ``track_refresh_s`` and once more
        as late as a replan can still switch in (the last forecast is then as short as it
        can be: on the class campaign the periodic one alone left it 4-5 s old at the grasp
        in a third of the runs)."""
        refresh, active = self.timing.track_refresh_s, self.active
        latest = active.grasp_at - self.timing.replan_cutoff_s
        if refresh == 0 or now + self._replan_lead(now) >= latest:
            return []
        last = max(self._last_request, active.start_time)
        final = latest - self._replan_lead(now) - 2 * self.step_s  # the switch: on the grid
        if now - last >= refresh:
            return self._replan(f"no fresh forecast for {refresh:g} s before the grasp", now)
        # the flying forecast's age counts from its measurement (the request), not its switch
        if now >= final and final - self._last_request >= refresh / 2:
            return self._replan("the last forecast before the grasp", now)
        return []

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
            if event.tail_pending:
                self._tails_made[event.plan_id] = None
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
            tail = self._tail
            if (
                not first
                and tail is not None
                and tail.plan_id == self.active.plan_id
                and tail.stage in ("due", "pending")
            ):  # the replan takes the tail's slot (:data:`TAIL_YIELD_S`)
                tail.stage = "yielded"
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
            request.asked_at,
            ready.tail_offset_s,
        )
        self._request = None
        if not first:
            self._replan_took[self._far(request.start_time)] = now - request.requested_at
        if first:
            self.active = flown
            self._go(
                now,
                Phase.WAIT_START,
                f"plan {flown.plan_id} verified in slot {flown.slot}, starts at "
                f"{self.clock_text(flown.start_time)}",
            )
            self._refresh_due = self.timing.refresh_lead_s > 0
        else:
            self.next = flown
            self._note(
                now,
                f"plan {flown.plan_id} verified in slot {flown.slot}, switches in at "
                f"{self.clock_text(flown.start_time)}",
            )
        return []

    def _rejected(self, request: _Request, reason: str, now: float, late: bool = False):
        """A plan that will not fly. A first plan is made again, at most
        ``FIRST_PLAN_ATTEMPTS`` times in all: a late one with a lead 1.5 times what it took,
        a failed one starting ``FIRST_PLAN_RETRY_S`` later (the payload elsewhere on its
        path, the solver another problem); then the mission lands. A failed replan is
        dropped and the current plan kept."""
        self._request = None
        tail = self._tail
        if tail is not None and tail.stage == "yielded":
            tail.stage = "due"  # the plan that took its slot will not fly: it goes up after all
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
        if request.plan_id == self._attempt_plan:
            self._attempt_plan = None
            self._note(now, f"{reason}; keeping plan {self.active.plan_id}", "warning")
            if self._attempt_retried:
                return []
            self._attempt_retried = True
            if late:  # the machine is slow now: the switch as far ahead as 1.5 times this took
                lead = max(self.timing.attempt_lead_s, 1.5 * (now - request.requested_at))
                return self._next_attempt(now, self._attempt_window, switch_lead_s=lead)
            return self._next_attempt(now, self._attempt_window + ATTEMPT_LATER_S)
        if late:
            self.counters.replans_late += 1
            took = now - request.requested_at  # the next one of its kind asks more time
            self._replan_took[self._far(request.start_time)] = took
        else:
            self.counters.replans_failed += 1
        self._note(now, f"{reason}; keeping plan {self.active.plan_id}", "warning")
        return []

    def _world_changed(self, reason: str, now: float) -> list[Action]:
        if self.phase in (Phase.PLAN, Phase.UPLOAD):
            self._defer_replan(reason, now)  # the plan being made may not know it yet
            return []
        if self.phase not in (Phase.WAIT_START, Phase.TRACK):
            return []
        if self.replanning:
            self._defer_replan(reason, now)  # replan again once the current one is settled
            return []
        return self._replan(reason, now)

    def _defer_replan(self, reason: str, now: float) -> None:
        """Replan for ``reason`` once a slot is free, counting its reaction from now (or
        from when an earlier deferred reason arose)."""
        self._replan_reason = reason
        if self._replan_asked_at is None:
            self._replan_asked_at = now

    def _far(self, switch: float) -> bool:
        """Whether a replan switching in at ``switch`` [s] comes ``RECHOOSE_LEAD_S`` or more
        before the planned grasp: it may choose the grasp node again, and a plan whose grasp
        moved goes up whole with its own gains (:mod:`groundstation.bundling`)."""
        grasp = None if self.active is None else self.active.grasp_at
        return grasp is not None and grasp - switch >= RECHOOSE_LEAD_S

    def _replan_lead(self, now: float) -> float:
        """How long after its request a replan may switch in [s]: ``replan_lead_s``, or
        ``replan_lead_far_s`` far from the grasp, stretched by the last one of its kind."""
        near = max(self.timing.replan_lead_s, 1.25 * self._replan_took[False])
        if not self._far(now + near):
            return near
        return max(near, self.timing.replan_lead_far_s, 1.25 * self._replan_took[True])

    def _replan(self, reason: str, now: float) -> list[Action]:
        """Request a replan from the plan flown at the switch time, if there is still time."""
        asked_at = now if self._replan_asked_at is None else self._replan_asked_at
        self._replan_reason, self._replan_asked_at = None, None
        active = self.active
        step = self.step_s
        earliest = max(now + self._replan_lead(now), active.start_time)
        switch = active.start_time + step * math.ceil((earliest - active.start_time) / step - 1e-9)
        grasp = active.grasp_at
        tail = self._tail
        if (
            tail is not None
            and tail.plan_id == active.plan_id
            and tail.stage != "flying"
            and (tail.stage in ("uploading", "starting") or switch > tail.at - TAIL_YIELD_S)
        ):  # the tail keeps the spare slot; the replan follows once it flies
            self._replan_reason, self._replan_asked_at = reason, asked_at
            return []
        if grasp is None or switch > grasp - self.timing.replan_cutoff_s:
            self.counters.replans_skipped += 1
            self._note(now, f"{reason}: too close to the grasp to replan; keeping the plan")
            return []
        self.counters.replans_requested += 1
        self._note(now, f"replanning: {reason}")
        return self._new_request(now, switch, active.plan_id, True, reason, asked_at=asked_at)
