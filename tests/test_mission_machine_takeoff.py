"""The mission state machine from connect to its first plan: the preflight, the take-off
and the first plan (failed, late, refreshed, started later than asked)."""

import pytest
from mission_fixtures import DURATION, GRASP, START, TIMING, one

from groundstation.mission.plan_flow import (
    FIRST_PLAN_ATTEMPTS,
    FIRST_PLAN_RETRY_S,
)
from groundstation.mission.state_machine import (
    Connected,
    Finish,
    Land,
    MissionMachine,
    MissionTiming,
    Phase,
    PlanReady,
    PreflightChecked,
    RequestPlan,
    Start,
    StartAcknowledged,
    Tick,
    Upload,
    Uploaded,
)


def test_a_failed_preflight_refuses_before_take_off():
    machine = MissionMachine(TIMING, START)
    machine.handle(Connected(), 0.0)
    finish = one(machine.handle(PreflightChecked(("target outside the arena",)), 0.1), Finish)
    assert "refused before take-off" in finish.outcome and "target" in finish.outcome
    assert machine.done and machine.handle(Tick(START), 1.0) == []


def test_take_off_that_never_settles_lands():
    machine = MissionMachine(TIMING, START)
    machine.handle(Connected(), 0.0)
    machine.handle(PreflightChecked(()), 0.0)
    assert machine.handle(Tick(START + 1.0), 10.0) == []
    land = one(machine.handle(Tick(START + 1.0), 16.0), Land)
    assert "start pose" in land.reason


def test_a_failed_first_plan_is_tried_again_later_then_lands():
    machine = MissionMachine(TIMING, START)
    machine.handle(Connected(), 0.0)
    machine.handle(PreflightChecked(()), 0.0)
    machine.handle(Tick(START), 1.0)
    request = one(machine.handle(Tick(START), 1.5), RequestPlan)
    now = 3.0
    for _ in range(FIRST_PLAN_ATTEMPTS - 1):
        again = one(
            machine.handle(PlanReady(request.plan_id, False, "no grasp node"), now), RequestPlan
        )
        assert again.previous_plan_id is None and again.plan_id == request.plan_id + 1
        assert again.start_time >= request.start_time + FIRST_PLAN_RETRY_S
        assert machine.phase is Phase.PLAN
        request, now = again, now + 2.0
    land = one(machine.handle(PlanReady(request.plan_id, False, "infeasible"), now), Land)
    assert "no plan to fly" in land.reason and "infeasible" in land.reason


def test_a_late_first_plan_is_replanned_from_the_hover():
    machine = MissionMachine(TIMING, START)
    machine.handle(Connected(), 0.0)
    machine.handle(PreflightChecked(()), 0.0)
    machine.handle(Tick(START), 1.0)
    request = one(machine.handle(Tick(START), 1.5), RequestPlan)
    late = request.start_time + 1.0
    ready = PlanReady(request.plan_id, True, "ok", DURATION, GRASP)
    retry = one(machine.handle(ready, late), RequestPlan)
    assert retry.previous_plan_id is None and not retry.from_flight
    took = late - 1.5
    assert retry.start_time == pytest.approx(late + 1.5 * took)
    for _ in range(2):
        late = retry.start_time + 1.0
        ready = PlanReady(retry.plan_id, True, "ok", DURATION, GRASP)
        actions = machine.handle(ready, late)
        if actions and isinstance(actions[0], RequestPlan):
            retry = actions[0]
    land = one(actions, Land)
    assert "no plan to fly" in land.reason and machine.phase is Phase.LAND


def test_a_first_plan_verified_early_is_refreshed_shortly_before_its_start():
    timing = MissionTiming(first_plan_lead_s=20.0, replan_lead_s=1.5, refresh_lead_s=4.0)
    machine = MissionMachine(timing, START)
    machine.handle(Connected(), 0.0)
    machine.handle(PreflightChecked(()), 0.0)
    machine.handle(Tick(START), 1.0)
    request = one(machine.handle(Tick(START), 1.6), RequestPlan)
    machine.handle(PlanReady(request.plan_id, True, "ok", DURATION, GRASP), 1.7)
    machine.handle(Uploaded(request.plan_id, 0, True), 1.8)
    machine.handle(StartAcknowledged(request.plan_id, 0, True), 1.9)
    assert machine.handle(Tick(START), 2.0) == []  # 19.6 s before the start: too early
    refresh = one(machine.handle(Tick(START), request.start_time - 3.9), RequestPlan)
    assert refresh.previous_plan_id == request.plan_id and refresh.from_flight
    assert refresh.start_time == pytest.approx(request.start_time)
    assert "refresh" in refresh.reason


def test_a_first_plan_may_start_later_than_asked_never_earlier():
    machine = MissionMachine(TIMING, START)
    machine.handle(Connected(), 0.0)
    machine.handle(PreflightChecked(()), 0.0)
    machine.handle(Tick(START), 2.0)
    request = one(machine.handle(Tick(START), 2.3), RequestPlan)
    later = request.start_time + 4.0
    one(machine.handle(PlanReady(request.plan_id, True, "ok", DURATION, GRASP, later), 3.0),
        Upload)  # fmt: skip
    start = one(machine.handle(Uploaded(request.plan_id, 0, True), 3.5), Start)
    assert start.at_time == later
    assert any("later than asked" in t.reason for t in machine.transitions)
    machine = MissionMachine(TIMING, START)
    machine.handle(Connected(), 0.0)
    machine.handle(PreflightChecked(()), 0.0)
    machine.handle(Tick(START), 2.0)
    request = one(machine.handle(Tick(START), 2.3), RequestPlan)
    earlier = request.start_time - 1.0
    machine.handle(PlanReady(request.plan_id, True, "ok", DURATION, GRASP, earlier), 3.0)
    start = one(machine.handle(Uploaded(request.plan_id, 0, True), 3.5), Start)
    assert start.at_time == request.start_time
