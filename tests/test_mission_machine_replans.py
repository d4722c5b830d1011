"""The mission state machine replanning in flight: the switch on the grid, failed and late
replans, the leads replans are given, the periodic refresh and the last replan before the
grasp."""

from dataclasses import replace

import pytest
from mission_fixtures import DURATION, GRASP, START, TIMING, one, to_tracking

from groundstation.mission.state_machine import (
    MissionMachine,
    Phase,
    PlanReady,
    RequestPlan,
    Start,
    StartAcknowledged,
    Tick,
    Upload,
    Uploaded,
    WorldChanged,
)
from groundstation.plan.options import RECHOOSE_LEAD_S


@pytest.mark.parametrize("step", [0.05, 0.08])
def test_a_replan_switches_on_the_grid_of_the_missions_planner(step):
    machine = MissionMachine(TIMING, START, step_s=step)
    started = to_tracking(machine)
    replan = one(machine.handle(WorldChanged("terrain part 2 revealed"), started + 2.01),
                 RequestPlan)  # fmt: skip
    steps = (replan.start_time - started) / step
    assert steps == pytest.approx(round(steps))


def test_world_change_replans_into_the_spare_slot_and_switches_at_the_stated_time():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    now = started + 2.02
    replan = one(machine.handle(WorldChanged("terrain part 2 revealed"), now), RequestPlan)
    assert replan.previous_plan_id == 1 and replan.from_flight
    assert replan.start_time >= now + TIMING.replan_lead_s
    steps = (replan.start_time - started) / machine.step_s
    assert steps == pytest.approx(round(steps))  # on the flown plan's grid
    # news while replanning: remembered, asked for after this replan settles
    assert machine.handle(WorldChanged("terrain part 3 revealed"), now + 0.1) == []
    upload = one(
        machine.handle(PlanReady(2, True, "ok", DURATION - 3, GRASP - 3), now + 0.4), Upload
    )
    assert upload.slot == 1
    one(machine.handle(Uploaded(2, 1, True), now + 0.6), Start)
    machine.handle(StartAcknowledged(2, 1, True), now + 0.65)
    assert machine.active.plan_id == 1 and machine.next.plan_id == 2
    machine.handle(Tick(START), replan.start_time - 0.01)
    assert machine.active.plan_id == 1
    again = one(machine.handle(Tick(START), replan.start_time), RequestPlan)
    assert machine.active.plan_id == 2 and machine.counters.replans_flown == 1
    assert again.previous_plan_id == 2 and "part 3" in again.reason
    assert any("switched from plan 1 to plan 2" in t.reason for t in machine.transitions)


def test_a_failed_or_late_replan_keeps_the_current_plan():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    replan = one(machine.handle(WorldChanged("payload drifted 0.2 m"), started + 1), RequestPlan)
    assert machine.handle(PlanReady(replan.plan_id, False, "not converged"), started + 1.5) == []
    assert machine.active.plan_id == 1 and machine.phase is Phase.TRACK
    replan = one(machine.handle(WorldChanged("payload drifted 0.2 m"), started + 2), RequestPlan)
    machine.handle(PlanReady(replan.plan_id, True, "ok", DURATION, GRASP), started + 2.5)
    late = replan.start_time + TIMING.late_join_s
    assert machine.handle(Uploaded(replan.plan_id, 1, True), late) == []
    assert machine.active.plan_id == 1 and machine.next is None
    assert machine.counters.replans_failed == 1 and machine.counters.replans_late == 1
    notes = [t for t in machine.transitions if t.level == "warning"]
    assert len(notes) == 2 and all("keeping plan 1" in t.reason for t in notes)


def test_a_replan_verified_just_after_its_switch_time_joins_late():
    """The drone flies a replan from its own clock when it arrives up to ``late_join_s``
    after its switch time; later than that it is dropped and the current plan kept."""
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    replan = one(machine.handle(WorldChanged("payload drifted 0.06 m"), started + 1), RequestPlan)
    machine.handle(PlanReady(replan.plan_id, True, "ok", DURATION, GRASP), started + 1.5)
    joined = replan.start_time + 0.5 * TIMING.late_join_s
    start = one(machine.handle(Uploaded(replan.plan_id, 1, True), joined), Start)
    assert start.at_time == replan.start_time  # on its own clock: the switch is behind it
    machine.handle(StartAcknowledged(replan.plan_id, 1, True), joined + 0.05)
    machine.handle(Tick(START), joined + 0.06)
    assert machine.active.plan_id == replan.plan_id and machine.counters.replans_late == 0
    assert machine.counters.reactions_s == [pytest.approx(joined + 0.06 - (started + 1))]
    again = one(machine.handle(WorldChanged("payload drifted 0.06 m"), joined + 1), RequestPlan)
    machine.handle(PlanReady(again.plan_id, True, "ok", DURATION, GRASP), joined + 1.5)
    too_late = again.start_time + TIMING.late_join_s
    assert machine.handle(Uploaded(again.plan_id, 0, True), too_late) == []
    assert machine.active.plan_id == replan.plan_id and machine.counters.replans_late == 1


def test_no_replan_close_to_the_grasp():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    assert machine.handle(WorldChanged("terrain part 5"), started + GRASP - 1.5) == []
    assert machine.counters.replans_skipped == 1


def _a_replan_planned():
    """A machine tracking plan 1 whose replan, asked at ``now``, is planned and yet to be
    uploaded: (machine, the replan, now)."""
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    now = started + 0.5
    replan = one(machine.handle(WorldChanged("terrain part 1"), now), RequestPlan)
    machine.handle(PlanReady(replan.plan_id, True, "ok", DURATION, GRASP), now + 0.5)
    return machine, replan, now


def test_a_slow_replan_stretches_the_next_replans_lead():
    machine, replan, now = _a_replan_planned()
    one(machine.handle(Uploaded(replan.plan_id, 1, True), now + 0.6), Start)
    took = 1.4  # request to verified start, close to the configured 1.5 s lead
    machine.handle(StartAcknowledged(replan.plan_id, 1, True), now + took)
    machine.handle(Tick(START), replan.start_time)
    now = replan.start_time + 0.01
    again = one(machine.handle(WorldChanged("terrain part 2"), now), RequestPlan)
    assert again.start_time - now >= 1.25 * took > TIMING.replan_lead_s


def test_a_replan_verified_too_late_stretches_the_next_replans_lead():
    machine, replan, now = _a_replan_planned()
    took = replan.start_time + TIMING.late_join_s - now  # a slow radio: past the late join
    assert machine.handle(Uploaded(replan.plan_id, 1, True), now + took) == []
    assert machine.counters.replans_late == 1
    later = now + took + 0.01
    again = one(machine.handle(WorldChanged("terrain part 2"), later), RequestPlan)
    assert again.start_time - later >= 1.25 * took > TIMING.replan_lead_s


def test_a_replan_that_may_move_the_grasp_node_is_given_the_longer_lead():
    timing = replace(TIMING, replan_lead_s=0.5, replan_lead_far_s=1.2, track_refresh_s=0.0)
    machine = MissionMachine(timing, START)
    started = to_tracking(machine)
    grasp = started + GRASP
    now = grasp - RECHOOSE_LEAD_S - 1.0  # far: its replan may choose the grasp node again
    far = one(machine.handle(WorldChanged("terrain part 1"), now), RequestPlan)
    assert far.start_time - now >= timing.replan_lead_far_s - 1e-9
    machine.handle(PlanReady(far.plan_id, False, "no plan"), now + 0.3)
    now = grasp - RECHOOSE_LEAD_S + 0.5  # near: the node stays, the head borrows the gains
    near = one(machine.handle(WorldChanged("terrain part 2"), now), RequestPlan)
    assert timing.replan_lead_s <= near.start_time - now < timing.replan_lead_far_s


def test_tracking_refreshes_the_forecast_periodically_until_close_to_the_grasp():
    timing = replace(TIMING, track_refresh_s=2.0)
    machine = MissionMachine(timing, START)
    started = to_tracking(machine)
    assert machine.handle(Tick(START), started + 1.9) == []
    for at in (2.0, 4.0, 6.0):  # 2 s after the last request, each; failures keep plan 1
        request = one(machine.handle(Tick(START), started + at), RequestPlan)
        assert request.from_flight and request.previous_plan_id == 1
        assert "fresh forecast" in machine.transitions[-1].reason
        assert machine.handle(Tick(START), started + at + 0.1) == []
        machine.handle(PlanReady(request.plan_id, False, "solver gave up"), started + at + 0.5)
    # at 8 s a replan would switch in at 9.5 s, after the grasp (9 s) minus the 1 s cutoff
    for at in (8.0, 8.05, 8.1):
        assert machine.handle(Tick(START), started + at) == []
    assert machine.counters.replans_requested == 3
    assert not [t for t in machine.transitions if "too close" in t.reason]  # no note per tick


def test_the_last_replan_before_the_grasp_comes_as_late_as_it_can_switch_in():
    timing = replace(TIMING, track_refresh_s=4.0)
    machine = MissionMachine(timing, START)
    started = to_tracking(machine)
    periodic = one(machine.handle(Tick(START), started + 4.0), RequestPlan)
    machine.handle(PlanReady(periodic.plan_id, False, "solver gave up"), started + 4.5)
    # the next periodic one (8 s) would switch in after the grasp (9 s) minus the cutoff (1 s);
    # the last one is asked for where it still switches in before that: 9 - 1 - 1.5 - 0.1
    assert machine.handle(Tick(START), started + 6.3) == []
    last = one(machine.handle(Tick(START), started + 6.45), RequestPlan)
    assert "last forecast before the grasp" in machine.transitions[-1].reason
    assert last.start_time <= started + GRASP - timing.replan_cutoff_s
    machine.handle(PlanReady(last.plan_id, False, "solver gave up"), started + 6.9)
    for at in (7.0, 7.5):
        assert machine.handle(Tick(START), started + at) == []


def test_the_last_replan_judges_the_forecast_by_when_it_was_measured():
    """A replan that switched in shortly before the last replan's time still had its forecast
    measured at its request, 1.5 s earlier: the last replan is asked all the same."""
    timing = replace(TIMING, track_refresh_s=4.0)
    machine = MissionMachine(timing, START)
    started = to_tracking(machine)
    periodic = one(machine.handle(Tick(START), started + 4.0), RequestPlan)
    elapsed = periodic.start_time - started
    ready = PlanReady(periodic.plan_id, True, "ok", DURATION - elapsed, GRASP - elapsed)
    one(machine.handle(ready, started + 4.4), Upload)
    one(machine.handle(Uploaded(periodic.plan_id, 1, True), started + 4.6), Start)
    machine.handle(StartAcknowledged(periodic.plan_id, 1, True), started + 4.65)
    machine.handle(Tick(START), periodic.start_time)
    assert machine.active.plan_id == periodic.plan_id
    # the last replan switches in at 9 - 1 s: asked at 9 - 1 - 1.5 - 0.1 s, 0.9 s after
    # the flying plan's start but 2.4 s after its forecast was measured
    last = one(machine.handle(Tick(START), started + 6.45), RequestPlan)
    assert "last forecast before the grasp" in machine.transitions[-1].reason
    assert last.previous_plan_id == periodic.plan_id
