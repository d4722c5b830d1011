"""The tail of the flying plan: made, uploaded into the spare slot, started, flown.

A replan flies in two parts (:mod:`groundstation.bundling`); :class:`TailFlow` follows the
second from the worker (:class:`~groundstation.mission.events.TailReady` for a head on
borrowed gains) to the drone: uploaded ``TAIL_LEAD_S`` before the head's end (unless a newer
replan took the spare slot first), started at the head's end, where it takes the head's
place; a newer replan may take its slot even from a tail on board (``TAIL_YIELD_S``); a
tail that does not reach the drone in time lands it. Mixed into
:class:`~groundstation.mission.plan_flow.PlanFlow`, whose state and notes it uses.
"""

from dataclasses import dataclass, replace

from groundstation.mission.events import (
    FLYING,
    Action,
    FlownPlan,
    PlanSwitch,
    Start,
    StartAcknowledged,
    TailReady,
    Upload,
    Uploaded,
)

TAIL_LEAD_S = 2.5
"""A plan's tail goes up this long before its head ends [s], or as soon as the head flies
and the tail is made when the head is shorter (its upload takes about 0.5 s, up to 1.5 s
with 10 % radio loss; the rest is room to send it again)."""
TAIL_YIELD_S = 1.0
"""A replan may take the spare slot from the flying plan's tail (on board or not yet sent)
if it switches in at least this long before the tail would start [s]: the tail is then
never flown, and should the replan be verified too late after all (0.2 s after its switch
at most) there is time to send the tail again (0.4–0.8 s, more with radio loss) before the
head ends; the drone would otherwise hold the head's last point, a jump of the reference at
the UGV's speed when the tail starts late (seen on the class campaign with 0.4 s)."""
TAIL_AFTER_SWITCH_S = 0.1
"""A tail goes up no sooner than this after its head's start [s]: until the drone's clock has
passed the switch too, the slot is still the flying one and refuses the upload."""
TAIL_GRACE_S = 0.5
"""A tail still on its way when the head ends may start this much later [s]; the drone
holds the head's last point meanwhile. Later than that the mission lands."""


@dataclass
class _Tail:
    """The tail of the flying plan (:mod:`groundstation.bundling`): ``due`` to upload when
    no replan uses the spare slot, ``uploading``, ``starting``, ``pending`` (on board, starts
    at ``at``), ``yielded`` (a replan took its slot, :data:`TAIL_YIELD_S`) or ``flying``."""

    plan_id: int
    slot: int
    at: float
    stage: str = "due"


class TailFlow:
    """The tail's part of :class:`~groundstation.mission.plan_flow.PlanFlow` (module
    docstring)."""

    active: FlownPlan | None
    next: FlownPlan | None
    _tail: _Tail | None
    _tails_made: dict[int, str | None]
    """Plans whose tail the worker is still making (None) or failed to make (why)."""

    def _tend_tail(self, now: float) -> list[Action]:
        """The flying plan's tail: uploaded into the spare slot ``TAIL_LEAD_S`` before the
        head ends unless a replan takes over first (replans switch in before that, or wait
        until the tail flies), started at the head's end, where it takes the head's place."""
        active = self.active
        if active is None or active.tail_offset_s is None or now < active.start_time:
            return []
        if now < active.start_time + TAIL_AFTER_SWITCH_S:
            return []
        tail = self._tail
        if tail is None or tail.plan_id != active.plan_id:
            at = active.start_time + active.tail_offset_s
            tail = self._tail = _Tail(active.plan_id, 1 - active.slot, at)
        if now >= tail.at:
            if tail.stage == "pending":
                tail.stage = "flying"
                self.active = replace(active, slot=tail.slot)
                switch = PlanSwitch("tail", tail.plan_id, tail.plan_id, tail.slot, tail.at)
                self._note(
                    now, f"plan {tail.plan_id} flies its tail (slot {tail.slot})", switch=switch
                )
            elif tail.stage != "flying" and (
                tail.stage == "due" or now >= tail.at + TAIL_GRACE_S
            ):  # meanwhile the drone holds the head's last point
                at = self.clock_text(tail.at)
                reason = f"the tail of plan {tail.plan_id} was not on board at {at}"
                return self._land(now, reason, "error")
            return []
        if tail.plan_id in self._tails_made:
            failure = self._tails_made[tail.plan_id]
            if failure is None:
                return []  # the worker is still making it
            return self._land(now, f"the tail of plan {tail.plan_id} failed: {failure}", "error")
        idle = self._request is None and self.next is None
        if tail.stage == "due" and idle and now >= tail.at - TAIL_LEAD_S:
            tail.stage = "uploading"
            return [Upload(tail.plan_id, tail.slot, tail=True)]
        return []

    def _tail_made(self, event: TailReady, now: float) -> list[Action]:
        """The worker's word on a tail: ready to go up, or why not (the head then lands the
        drone when it flies, :meth:`_tend_tail`)."""
        if event.plan_id not in self._tails_made:
            return []
        if event.success:
            del self._tails_made[event.plan_id]
        else:
            self._tails_made[event.plan_id] = event.reason
            self._note(now, f"the tail of plan {event.plan_id} failed: {event.reason}", "warning")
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
                            f"starts at {self.clock_text(tail.at)}")  # fmt: skip
            return []
        else:
            why = f"the drone refused to start it: {event.reason}"
        tail.stage = "due"  # again while there is time; a tail missing at its start lands
        self._note(now, f"tail of plan {tail.plan_id}: {why}; sending it again", "warning")
        return []
