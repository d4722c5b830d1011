"""The mission state machine flying a replan in two parts: its head, then its tail (made
by the worker, sent, lost, late, or replaced by a newer replan)."""

from dataclasses import replace

import pytest
from mission_fixtures import DURATION, START, TIMING, head_flying, one, split_replan, to_tracking

from groundstation.mission.state_machine import (
    Land,
    MissionMachine,
    Phase,
    PlanReady,
    RequestPlan,
    Start,
    StartAcknowledged,
    TailReady,
    Tick,
    Upload,
    Uploaded,
    WorldChanged,
)
from groundstation.mission.tail_flow import TAIL_GRACE_S, TAIL_LEAD_S, TAIL_YIELD_S


def _borrowed_head_flying(offset: float = 2.0):
    """A machine flying a replan's head on borrowed gains whose tail is still being made:
    (machine, the replan, when its tail starts)."""
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    at = started + 1.0
    replan = one(machine.handle(WorldChanged("payload drifted"), at), RequestPlan)
    ready = PlanReady(replan.plan_id, True, "ok", DURATION - 3, 10.0, None, offset, True)
    upload = one(machine.handle(ready, at + 0.3), Upload)
    start = one(machine.handle(Uploaded(replan.plan_id, upload.slot, True), at + 0.4), Start)
    machine.handle(StartAcknowledged(replan.plan_id, upload.slot, True), at + 0.45)
    machine.handle(Tick(START), start.at_time)
    return machine, replan, start.at_time + offset


def test_a_tail_goes_up_once_the_worker_has_made_it():
    machine, replan, tail_at = _borrowed_head_flying()
    assert machine.handle(Tick(START), tail_at - 1.8) == []  # the head flies, no tail yet
    assert machine.handle(TailReady(replan.plan_id, True), tail_at - 1.7) == []
    upload = one(machine.handle(Tick(START), tail_at - 1.7), Upload)
    assert upload.tail and upload.plan_id == replan.plan_id


def test_a_tail_the_worker_could_not_make_lands_the_drone():
    machine, replan, tail_at = _borrowed_head_flying()
    machine.handle(TailReady(replan.plan_id, False, "no gains"), tail_at - 1.8)
    land = one(machine.handle(Tick(START), tail_at - 1.7), Land)
    assert "tail of plan 2 failed: no gains" in land.reason


def test_a_replan_in_two_parts_sends_its_tail_shortly_before_the_head_ends():
    machine, replan, start, tail_at = head_flying(replace(TIMING, track_refresh_s=0.0))
    assert machine.handle(Tick(START), start.at_time) == []  # the head flies
    assert machine.handle(Tick(START), tail_at - TAIL_LEAD_S - 0.01) == []
    tail_upload = one(machine.handle(Tick(START), tail_at - TAIL_LEAD_S), Upload)
    assert tail_upload.tail and tail_upload.slot == 0 and tail_upload.plan_id == replan.plan_id
    assert machine.replanning  # the spare slot is the tail's: no replan meanwhile
    assert machine.handle(WorldChanged("news"), tail_at - 1.4) == []
    tail_start = one(
        machine.handle(Uploaded(replan.plan_id, 0, True, tail=True), tail_at - 0.9), Start
    )
    assert tail_start.tail and tail_start.at_time == pytest.approx(tail_at)
    machine.handle(StartAcknowledged(replan.plan_id, 0, True, tail=True), tail_at - 0.85)
    assert machine.active.slot == 1  # the head still flies
    actions = machine.handle(Tick(START), tail_at)
    assert machine.active.plan_id == replan.plan_id and machine.active.slot == 0
    assert any("flies its tail (slot 0)" in t.reason for t in machine.transitions)
    assert one(actions, RequestPlan).reason == "news"  # the news waited for the tail
    assert machine.phase is Phase.TRACK


def test_a_tail_that_does_not_reach_the_drone_is_sent_again_then_lands():
    machine, replan, _start, tail_at = head_flying()
    one(machine.handle(Tick(START), tail_at - TAIL_LEAD_S), Upload)
    failed = Uploaded(replan.plan_id, 0, False, "chunk 3 unanswered", tail=True)
    assert machine.handle(failed, tail_at - 0.9) == []
    again = one(machine.handle(Tick(START), tail_at - 0.89), Upload)
    assert again.tail
    machine.handle(Uploaded(replan.plan_id, 0, False, "link down", tail=True), tail_at - 0.3)
    one(machine.handle(Tick(START), tail_at - 0.29), Upload)
    assert machine.handle(Tick(START), tail_at) == []  # on its way: the drone holds, waits
    land = one(machine.handle(Tick(START), tail_at + TAIL_GRACE_S), Land)
    assert "tail of plan 2 was not on board" in land.reason
    assert machine.phase is Phase.LAND


def test_a_replan_before_the_tail_is_due_replaces_the_plan_and_its_tail():
    machine, _first, start, tail_at = head_flying(replace(TIMING, track_refresh_s=0.0))
    machine.handle(Tick(START), start.at_time)
    second, second_start, second_tail = split_replan(machine, start.at_time + 1.0)
    assert second_start.at_time < tail_at - TAIL_LEAD_S
    machine.handle(Tick(START), second_start.at_time)
    assert machine.active.plan_id == second.plan_id
    assert machine.handle(Tick(START), tail_at - TAIL_LEAD_S) == []  # the old tail is moot
    upload = one(machine.handle(Tick(START), second_tail - TAIL_LEAD_S), Upload)
    assert upload.tail and upload.plan_id == second.plan_id


def test_a_replan_that_would_switch_in_shortly_before_the_tail_waits_for_it():
    machine, _first, _start, tail_at = head_flying(replace(TIMING, track_refresh_s=0.0))
    late = tail_at - TAIL_YIELD_S - TIMING.replan_lead_s + 0.1
    assert machine.handle(WorldChanged("news"), late) == []
    assert not any("replanning" in t.reason and t.time == late for t in machine.transitions)
    one(machine.handle(Tick(START), tail_at - TAIL_LEAD_S), Upload)


def _tail_on_board():
    """A machine flying a replan's head whose tail waits on board to start: (machine, the
    replan, when its tail starts)."""
    machine, first, _start, tail_at = head_flying(replace(TIMING, track_refresh_s=0.0))
    one(machine.handle(Tick(START), tail_at - TAIL_LEAD_S), Upload)
    one(machine.handle(Uploaded(first.plan_id, 0, True, tail=True), tail_at - 2.45), Start)
    machine.handle(StartAcknowledged(first.plan_id, 0, True, tail=True), tail_at - 2.44)
    return machine, first, tail_at


def test_a_replan_takes_the_slot_of_a_tail_on_board_and_gives_it_back_if_it_fails():
    machine, first, tail_at = _tail_on_board()
    asked = tail_at - TAIL_YIELD_S - TIMING.replan_lead_s - 0.1
    replan = one(machine.handle(WorldChanged("news"), asked), RequestPlan)
    assert replan.start_time <= tail_at - TAIL_YIELD_S
    ready = PlanReady(replan.plan_id, True, "ok", DURATION - 5, 6.0, None, 2.0)
    upload = one(machine.handle(ready, asked + 0.3), Upload)
    assert upload.slot == 0 and not upload.tail  # the tail's slot
    machine.handle(Uploaded(replan.plan_id, 0, False, "chunk 3 unanswered"), asked + 0.5)
    again = one(machine.handle(Tick(START), asked + 0.51), Upload)  # the tail after all
    assert again.tail and again.plan_id == first.plan_id and again.slot == 0


def test_a_replan_that_took_the_tails_slot_replaces_the_plan_and_its_tail():
    machine, _first, tail_at = _tail_on_board()
    asked = tail_at - TAIL_YIELD_S - TIMING.replan_lead_s - 0.1
    second, second_start, _ = split_replan(machine, asked, offset=2.0)
    machine.handle(Tick(START), second_start.at_time)
    assert machine.active.plan_id == second.plan_id and machine.active.slot == 0
    actions = machine.handle(Tick(START), tail_at)  # the old tail is moot: no landing
    assert not any(isinstance(a, Land) for a in actions) and machine.phase is Phase.TRACK
    assert all(a.plan_id == second.plan_id for a in actions if isinstance(a, Upload))


def test_a_tail_verified_just_after_the_head_ends_still_starts():
    machine, replan, _start, tail_at = head_flying()
    one(machine.handle(Tick(START), tail_at - TAIL_LEAD_S), Upload)
    assert machine.handle(Tick(START), tail_at + 0.1) == []  # slow upload, 10 % loss
    late = one(machine.handle(Uploaded(replan.plan_id, 0, True, tail=True), tail_at + 0.2), Start)
    assert late.tail and late.at_time == tail_at
    machine.handle(StartAcknowledged(replan.plan_id, 0, True, tail=True), tail_at + 0.21)
    machine.handle(Tick(START), tail_at + 0.25)
    assert machine.active.slot == 0 and machine.phase is Phase.TRACK
