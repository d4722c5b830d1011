"""The mission state machine after a missed grasp: the plan flown out, or a new attempt
(planned, failed, late, refused, cut to the mission's time, or sharing the spare slot
with a tail)."""

from dataclasses import replace

import pytest
from mission_fixtures import DURATION, GRASP, START, TIMING, head_flying, one, to_tracking

from groundstation.mission.plan_flow import (
    ATTEMPT_BEFORE_TAIL_S,
    ATTEMPT_LATER_S,
    MIN_ATTEMPT_WINDOW_S,
)
from groundstation.mission.state_machine import (
    GraspDetected,
    GraspMissed,
    Land,
    MissionMachine,
    PayloadAfterMiss,
    Phase,
    PlanReady,
    Release,
    RequestPlan,
    Start,
    StartAcknowledged,
    Tick,
    Upload,
    Uploaded,
)
from groundstation.mission.tail_flow import TAIL_LEAD_S


def test_a_missed_grasp_is_noted_and_the_plan_flown_out():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    assert machine.handle(GraspMissed(started + GRASP + 0.3), started + GRASP + 0.3) == []
    assert machine.missed_at == started + GRASP + 0.3 and machine.phase is Phase.TRACK
    land = one(machine.handle(Tick(START), started + DURATION), Land)
    assert "without a grasp" in land.reason


def _attempt(machine: MissionMachine, missed: float, settled: float) -> RequestPlan:
    """A miss seen at ``missed`` with the payload still on its seat at ``settled`` [s]: the
    new attempt asked for."""
    assert machine.handle(GraspMissed(missed), missed) == []
    return one(machine.handle(PayloadAfterMiss(settled, None), settled), RequestPlan)


def test_a_missed_grasp_with_the_payload_on_its_seat_is_tried_again_once():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    missed, settled = started + GRASP + 0.3, started + GRASP + 0.8
    attempt = _attempt(machine, missed, settled)
    assert attempt.new_attempt and attempt.from_flight and attempt.previous_plan_id == 1
    assert attempt.start_time >= settled + TIMING.attempt_lead_s - 1e-9
    assert (attempt.start_time - started) / machine.step_s == pytest.approx(
        round((attempt.start_time - started) / machine.step_s)
    )  # on the flying plan's grid
    at = attempt.start_time
    upload = one(
        machine.handle(PlanReady(attempt.plan_id, True, "ok", DURATION, GRASP), at - 1.0), Upload
    )
    assert upload.slot == 1
    one(machine.handle(Uploaded(attempt.plan_id, 1, True), at - 0.6), Start)
    machine.handle(StartAcknowledged(attempt.plan_id, 1, True), at - 0.55)
    machine.handle(Tick(START), at)
    assert machine.active.plan_id == attempt.plan_id and machine.attempt == 2
    assert machine.missed_at is None and machine.attempt_started_at == at
    assert machine.counters.attempts_flown == 1 and machine.counters.replans_flown == 0
    assert machine.counters.reactions_s == []  # an attempt is not a replan's reaction
    second_miss = at + GRASP + 0.3
    assert machine.handle(GraspMissed(second_miss), second_miss) == []
    assert machine.handle(PayloadAfterMiss(second_miss, None), second_miss) == []  # no third
    land = one(machine.handle(Tick(START), at + DURATION), Land)
    assert "without a grasp after 2 attempts" in land.reason


def test_a_grasp_at_the_second_attempt_says_so_when_delivered():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    attempt = _attempt(machine, started + GRASP + 0.3, started + GRASP + 0.5)
    at = attempt.start_time
    one(machine.handle(PlanReady(attempt.plan_id, True, "ok", DURATION, GRASP), at - 1.0), Upload)
    one(machine.handle(Uploaded(attempt.plan_id, 1, True), at - 0.6), Start)
    machine.handle(StartAcknowledged(attempt.plan_id, 1, True), at - 0.55)
    machine.handle(Tick(START), at)
    machine.handle(GraspDetected(at + GRASP + 0.1), at + GRASP + 0.2)
    assert machine.phase is Phase.CARRY
    one(machine.handle(Tick(START), at + DURATION), Release)
    assert machine.outcome.endswith("delivered (grasped at attempt 2)")


def test_a_new_attempt_that_fails_to_plan_is_asked_once_more_with_a_later_window():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    settled = started + GRASP + 0.5
    attempt = _attempt(machine, started + GRASP + 0.3, settled)
    assert attempt.window_lead_s == TIMING.attempt_window_lead_s
    failed = PlanReady(attempt.plan_id, False, "no grasp node gave a converged plan")
    again = one(machine.handle(failed, settled + 0.4), RequestPlan)
    assert again.new_attempt and again.previous_plan_id == 1
    assert again.window_lead_s == TIMING.attempt_window_lead_s + ATTEMPT_LATER_S
    assert machine.handle(PlanReady(again.plan_id, False, "again"), settled + 0.8) == []
    assert machine.active.plan_id == 1 and machine.counters.replans_failed == 0


def test_a_new_attempt_whose_plan_comes_late_is_asked_once_more_further_ahead():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    settled = started + GRASP + 0.5
    attempt = _attempt(machine, started + GRASP + 0.3, settled)
    late = attempt.start_time + TIMING.late_join_s  # a slow machine: it took 2 s and more
    again = one(
        machine.handle(PlanReady(attempt.plan_id, True, "ok", DURATION, GRASP), late),
        RequestPlan,
    )
    assert "ready after its start time" in machine.transitions[-2].reason
    assert again.new_attempt and again.window_lead_s == attempt.window_lead_s
    assert again.start_time >= late + 1.5 * (late - settled) - 1e-9
    later = again.start_time + TIMING.late_join_s
    assert machine.handle(PlanReady(again.plan_id, True, "ok", DURATION, GRASP), later) == []
    assert machine.active.plan_id == 1  # asked once more only


def test_a_payload_knocked_off_its_seat_is_not_tried_again():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    missed = started + GRASP + 0.3
    machine.handle(GraspMissed(missed), missed)
    knocked = "the payload is 20.0 cm from its seat on the trailer"
    assert machine.handle(PayloadAfterMiss(missed + 1.0, knocked), missed + 1.0) == []
    assert f"no other attempt at the grasp: {knocked}" in machine.transitions[-1].reason
    assert machine.handle(Tick(START), missed + 2.0) == []
    one(machine.handle(Tick(START), started + DURATION), Land)


def test_a_new_attempt_is_only_made_while_the_flying_plan_lasts():
    machine = MissionMachine(replace(TIMING, grasp_attempts=3), START)
    started = to_tracking(machine)
    late = started + DURATION - TIMING.attempt_lead_s
    machine.handle(GraspMissed(late), late)
    assert machine.handle(PayloadAfterMiss(late, None), late) == []
    assert "no time for another attempt" in machine.transitions[-1].reason


def test_a_second_attempt_grasps_by_the_mission_s_duration_and_two_laps_after_the_take_off():
    takeoff = 0.0  # to_tracking passes the preflight at 0
    tracked = to_tracking(MissionMachine(TIMING, START))
    missed = tracked + GRASP + 0.3
    opens = missed + TIMING.attempt_lead_s + TIMING.attempt_window_lead_s  # and the grid
    for grasp_by, tried in ((opens + MIN_ATTEMPT_WINDOW_S + 0.1, True), (opens + 0.5, False)):
        lap = (grasp_by - takeoff - DURATION) / 2
        machine = MissionMachine(TIMING, START, lap_s=lap, duration_s=DURATION)
        assert to_tracking(machine) == tracked and machine.takeoff_at == takeoff
        assert machine.grasp_by(1) == pytest.approx(DURATION + lap)
        machine.handle(GraspMissed(missed), missed)
        actions = machine.handle(PayloadAfterMiss(missed, None), missed)
        requests = [a for a in actions if isinstance(a, RequestPlan)]
        assert bool(requests) == tried
        if tried:
            assert requests[0].grasp_by == pytest.approx(grasp_by)  # the worker cuts its window
        else:
            assert "the mission's duration and 2 laps" in machine.transitions[-1].reason


def _attempt_before_the_tail():
    """A machine whose replan's head flies, its tail not yet sent, asking for a new attempt
    after a miss: (machine, the replan, the attempt's request, when it was asked, when the
    tail starts)."""
    machine, replan, start, tail_at = head_flying()
    machine.handle(Tick(START), start.at_time)
    missed = tail_at - TAIL_LEAD_S - 0.6
    machine.handle(GraspMissed(missed), missed)
    settled = tail_at - ATTEMPT_BEFORE_TAIL_S - TIMING.attempt_lead_s - 0.05
    attempt = one(machine.handle(PayloadAfterMiss(settled, None), settled), RequestPlan)
    return machine, replan, attempt, settled, tail_at


def test_a_new_attempt_takes_the_spare_slot_from_a_tail_not_yet_sent():
    machine, replan, attempt, settled, tail_at = _attempt_before_the_tail()
    assert attempt.start_time <= tail_at - ATTEMPT_BEFORE_TAIL_S
    failed = PlanReady(attempt.plan_id, False, "no converged plan")
    assert machine.handle(failed, settled + 0.3) == []  # asked again only after the tail
    upload = one(machine.handle(Tick(START), settled + 0.31), Upload)  # the tail after all
    assert upload.tail and upload.plan_id == replan.plan_id
    one(machine.handle(Uploaded(replan.plan_id, 0, True, tail=True), tail_at - 0.5), Start)
    machine.handle(StartAcknowledged(replan.plan_id, 0, True, tail=True), tail_at - 0.45)
    later = one(machine.handle(Tick(START), tail_at), RequestPlan)
    assert later.new_attempt
    assert later.window_lead_s == TIMING.attempt_window_lead_s + ATTEMPT_LATER_S


def test_a_new_attempt_verified_too_late_gives_the_tails_slot_back():
    machine, replan, attempt, settled, _tail_at = _attempt_before_the_tail()
    ready = PlanReady(attempt.plan_id, True, "ok", DURATION - 3, 5.0)
    upload = one(machine.handle(ready, settled + 0.3), Upload)
    assert upload.slot == 0 and not upload.tail  # the tail's slot
    late = attempt.start_time + TIMING.late_join_s  # a slow radio: too late to start
    machine.handle(Uploaded(attempt.plan_id, 0, True), late)
    again = [a for a in machine.handle(Tick(START), late + 0.01) if isinstance(a, Upload)]
    assert again and again[0].tail and again[0].plan_id == replan.plan_id  # not lost


def test_a_new_attempt_waits_for_the_tail_that_holds_the_spare_slot():
    machine, replan, start, tail_at = head_flying()
    machine.handle(Tick(START), start.at_time)
    missed = tail_at - ATTEMPT_BEFORE_TAIL_S - TIMING.attempt_lead_s + 0.3  # too late for it
    machine.handle(GraspMissed(missed), missed)
    assert machine.handle(PayloadAfterMiss(missed, None), missed) == []
    one(machine.handle(Tick(START), missed + 0.01), Upload)
    one(machine.handle(Uploaded(replan.plan_id, 0, True, tail=True), tail_at - 0.9), Start)
    machine.handle(StartAcknowledged(replan.plan_id, 0, True, tail=True), tail_at - 0.85)
    attempt = one(machine.handle(Tick(START), tail_at), RequestPlan)  # once the tail flies
    assert attempt.new_attempt and attempt.previous_plan_id == replan.plan_id


def test_a_grasp_seen_after_the_miss_test_gave_up_is_carried():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    machine.handle(GraspMissed(started + GRASP + 2.5), started + GRASP + 2.5)
    machine.handle(GraspDetected(started + GRASP + 2.9), started + GRASP + 3.0)
    assert machine.phase is Phase.CARRY and machine.grasped_at == started + GRASP + 2.9
    assert "after the miss test gave up" in machine.transitions[-1].reason
