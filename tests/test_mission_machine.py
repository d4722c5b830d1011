"""The mission state machine as pure transitions, driven by fake events."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.errors import ConfigError
from groundstation.mission.plan_flow import (
    ATTEMPT_BEFORE_TAIL_S,
    ATTEMPT_LATER_S,
    FIRST_PLAN_ATTEMPTS,
    FIRST_PLAN_RETRY_S,
    MIN_ATTEMPT_WINDOW_S,
)
from groundstation.mission.safety import SafetyAction, SafetyVerdict
from groundstation.mission.state_machine import (
    Connected,
    EmergencyStop,
    Failure,
    Finish,
    GraspDetected,
    GraspMissed,
    Interrupted,
    Land,
    Landed,
    MissionMachine,
    MissionTiming,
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
    Uploaded,
    WorldChanged,
    describe,
)
from groundstation.mission.tail_flow import TAIL_GRACE_S, TAIL_LEAD_S, TAIL_YIELD_S
from groundstation.plan.options import RECHOOSE_LEAD_S

START = np.array([1.0, 1.0, 1.1])
TIMING = MissionTiming(first_plan_lead_s=5.0, replan_lead_s=1.5, refresh_lead_s=0.0, settle_s=0.2)
DURATION, GRASP = 16.5, 9.0


def one(actions, kind):
    found = [a for a in actions if isinstance(a, kind)]
    assert len(found) == 1, actions
    return found[0]


def to_tracking(machine: MissionMachine) -> float:
    """Drive a machine from connect to tracking its first plan; return the time."""
    now = 0.0
    assert isinstance(one(machine.handle(Connected(), now), RunPreflight), RunPreflight)
    one(machine.handle(PreflightChecked(()), now), TakeOff)
    assert machine.phase is Phase.TAKEOFF
    now = 2.0
    assert machine.handle(Tick(START + 0.5), now) == []  # not there yet
    assert machine.handle(Tick(START + 0.01), now) == []  # there, settling
    request = one(machine.handle(Tick(START), now + 0.3), RequestPlan)
    now += 0.3
    assert machine.phase is Phase.PLAN
    assert request.previous_plan_id is None and not request.from_flight
    assert request.start_time == pytest.approx(now + TIMING.first_plan_lead_s)
    upload = one(
        machine.handle(PlanReady(request.plan_id, True, "ok", DURATION, GRASP), now + 3), Upload
    )
    assert upload.slot == 0 and machine.phase is Phase.UPLOAD
    start = one(machine.handle(Uploaded(request.plan_id, 0, True), now + 3.5), Start)
    assert start.at_time == request.start_time
    assert machine.handle(StartAcknowledged(request.plan_id, 0, True), now + 3.6) == []
    assert machine.phase is Phase.WAIT_START
    machine.handle(Tick(START), request.start_time)
    assert machine.phase is Phase.TRACK
    return request.start_time


from groundstation.mission.state_machine import Upload  # noqa: E402


def test_the_whole_mission_grasps_carries_and_lands():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    machine.handle(GraspDetected(started + GRASP), started + GRASP + 0.1)
    assert machine.phase is Phase.CARRY
    assert machine.handle(Tick(START), started + 10.0) == []
    one(machine.handle(Tick(START), started + DURATION), Release)
    assert machine.phase is Phase.RELEASE
    released = Released(True, "payload set down")
    land = one(machine.handle(released, started + DURATION + 5), Land)
    assert "delivered" in land.reason and "set down" in land.reason
    assert machine.phase is Phase.LAND
    finish = one(machine.handle(Landed(), started + DURATION + 7), Finish)
    assert "delivered" in finish.outcome and machine.done and machine.landed and machine.released
    phases = [t.to_phase for t in machine.transitions if t.to_phase != t.from_phase]
    assert phases == [
        Phase.PREFLIGHT, Phase.TAKEOFF, Phase.PLAN, Phase.UPLOAD, Phase.WAIT_START,
        Phase.TRACK, Phase.CARRY, Phase.RELEASE, Phase.LAND, Phase.DONE,
    ]  # fmt: skip
    assert all(t.reason for t in machine.transitions)
    assert len(describe(machine.transitions)) == len(machine.transitions)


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


def test_a_plan_ending_without_a_grasp_lands_with_a_warning():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    land = one(machine.handle(Tick(START), started + DURATION), Land)
    assert "without a grasp" in land.reason
    assert machine.transitions[-1].level == "warning"
    late = started + DURATION + TIMING.land_timeout_s + 1
    finish = one(machine.handle(Tick(START), late), Finish)
    assert "not confirmed" in finish.outcome


def test_hold_then_recovery_resumes_tracking():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    hold = SafetyVerdict(SafetyAction.HOLD, "mocap dropout")
    assert machine.handle(Safety(hold), started + 1) == []
    assert machine.phase is Phase.HOLD
    assert machine.handle(WorldChanged("terrain"), started + 1.1) == []  # no replan while held
    machine.handle(Safety(SafetyVerdict(SafetyAction.NOMINAL, "all checks pass")), started + 1.2)
    assert machine.phase is Phase.TRACK


def test_a_long_hold_lands():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    machine.handle(Safety(SafetyVerdict(SafetyAction.HOLD, "mocap dropout")), started + 1)
    land = one(machine.handle(Tick(None), started + 1 + TIMING.max_hold_s + 0.1), Land)
    assert "held" in land.reason


def test_a_hold_while_planning_plans_again_on_recovery():
    machine = MissionMachine(TIMING, START)
    machine.handle(Connected(), 0.0)
    machine.handle(PreflightChecked(()), 0.0)
    machine.handle(Tick(START), 1.0)
    request = one(machine.handle(Tick(START), 1.5), RequestPlan)
    machine.handle(Safety(SafetyVerdict(SafetyAction.HOLD, "mocap dropout")), 2.0)
    assert machine.handle(PlanReady(request.plan_id, True, "ok", DURATION, GRASP), 2.1) == []
    again = one(machine.handle(Safety(SafetyVerdict(SafetyAction.NOMINAL, "ok")), 2.2), RequestPlan)
    assert machine.phase is Phase.PLAN and again.plan_id == request.plan_id + 1


@pytest.mark.parametrize(
    "event, words",
    [
        (Safety(SafetyVerdict(SafetyAction.LAND, "mocap lost")), "mocap lost"),
        (Failure("worker died"), "worker died"),
        (Interrupted("Ctrl-C"), "Ctrl-C"),
    ],
)
def test_safety_failures_and_interrupts_land_from_tracking(event, words):
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    land = one(machine.handle(event, started + 1), Land)
    assert words in land.reason and machine.phase is Phase.LAND
    assert machine.handle(WorldChanged("terrain"), started + 2) == []
    one(machine.handle(Landed(), started + 4), Finish)


def test_emergency_stop_ends_the_mission_at_once():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    verdict = SafetyVerdict(SafetyAction.EMERGENCY_STOP, "geofence")
    actions = machine.handle(Safety(verdict), started + 1)
    assert isinstance(actions[0], EmergencyStop) and isinstance(actions[1], Finish)
    assert machine.done


def test_timing_is_validated():
    with pytest.raises(ConfigError, match="replan_lead_s"):
        MissionTiming(replan_lead_s=0)
    with pytest.raises(ConfigError, match="refresh_lead_s"):
        MissionTiming(replan_lead_s=2.0, refresh_lead_s=1.0)
    with pytest.raises(ConfigError, match="start_margin_s"):
        MissionTiming(replan_lead_s=0.2, start_margin_s=0.3)


EVENTS = st.one_of(
    st.just(Connected()),
    st.builds(PreflightChecked, st.sampled_from([(), ("bad",)])),
    st.builds(Tick, st.sampled_from([None, START, START + 1])),
    st.builds(PlanReady, st.integers(1, 4), st.booleans(), st.just("r"), st.just(DURATION),
              st.just(GRASP), st.none(), st.sampled_from([None, 3.0])),
    st.builds(Uploaded, st.integers(1, 4), st.integers(0, 1), st.booleans(), st.just(""),
              st.booleans()),
    st.builds(StartAcknowledged, st.integers(1, 4), st.integers(0, 1), st.booleans(),
              st.just(""), st.booleans()),
    st.builds(WorldChanged, st.just("news")),
    st.builds(GraspDetected, st.floats(0, 100)),
    st.builds(PayloadDropped, st.floats(0, 100)),
    st.builds(PayloadLeftTrailer, st.floats(0, 100), st.just("off")),
    st.builds(GraspMissed, st.floats(0, 100)),
    st.builds(PayloadAfterMiss, st.floats(0, 100), st.sampled_from([None, "knocked"])),
    st.just(Landed()),
    st.builds(Safety, st.builds(SafetyVerdict, st.sampled_from(list(SafetyAction)), st.just("s"))),
    st.just(Interrupted()),
)  # fmt: skip


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(EVENTS, st.floats(0, 5)), max_size=40))
def test_any_event_sequence_keeps_the_machine_consistent(steps):
    machine = MissionMachine(TIMING, START)
    now = 0.0
    for event, dt in steps:
        now += dt
        actions = machine.handle(event, now)
        assert all(not isinstance(a, Start) or a.slot in (0, 1) for a in actions)
        if any(isinstance(a, Finish) for a in actions):
            assert machine.done and machine.outcome
    for earlier, later in zip(machine.transitions, machine.transitions[1:], strict=False):
        assert earlier.time <= later.time and later.from_phase == earlier.to_phase


def test_a_slow_replan_stretches_the_next_replans_lead():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    now = started + 0.5
    replan = one(machine.handle(WorldChanged("terrain part 1"), now), RequestPlan)
    machine.handle(PlanReady(replan.plan_id, True, "ok", DURATION, GRASP), now + 0.5)
    one(machine.handle(Uploaded(replan.plan_id, 1, True), now + 0.6), Start)
    took = 1.4  # request to verified start, close to the configured 1.5 s lead
    machine.handle(StartAcknowledged(replan.plan_id, 1, True), now + took)
    machine.handle(Tick(START), replan.start_time)
    now = replan.start_time + 0.01
    again = one(machine.handle(WorldChanged("terrain part 2"), now), RequestPlan)
    assert again.start_time - now >= 1.25 * took > TIMING.replan_lead_s


def test_a_replan_verified_too_late_stretches_the_next_replans_lead():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    now = started + 0.5
    replan = one(machine.handle(WorldChanged("terrain part 1"), now), RequestPlan)
    machine.handle(PlanReady(replan.plan_id, True, "ok", DURATION, GRASP), now + 0.5)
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


def test_a_release_that_fails_or_takes_too_long_lands_anyway():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    machine.handle(GraspDetected(started + GRASP), started + GRASP + 0.1)
    one(machine.handle(Tick(START), started + DURATION), Release)
    land = one(
        machine.handle(Released(False, "payload never rested"), started + DURATION + 1), Land
    )
    assert "release failed: payload never rested" in land.reason and not machine.released
    other = MissionMachine(TIMING, START)
    started = to_tracking(other)
    other.handle(GraspDetected(started + GRASP), started + GRASP + 0.1)
    one(other.handle(Tick(START), started + DURATION), Release)
    late = started + DURATION + TIMING.release_timeout_s + 0.1
    assert "release not done" in one(other.handle(Tick(START), late), Land).reason
    assert not other.released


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
    machine, replan, start, tail_at = _head_flying()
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
    machine, replan, start, tail_at = _head_flying()
    machine.handle(Tick(START), start.at_time)
    missed = tail_at - ATTEMPT_BEFORE_TAIL_S - TIMING.attempt_lead_s + 0.3  # too late for it
    machine.handle(GraspMissed(missed), missed)
    assert machine.handle(PayloadAfterMiss(missed, None), missed) == []
    one(machine.handle(Tick(START), missed + 0.01), Upload)
    one(machine.handle(Uploaded(replan.plan_id, 0, True, tail=True), tail_at - 0.9), Start)
    machine.handle(StartAcknowledged(replan.plan_id, 0, True, tail=True), tail_at - 0.85)
    attempt = one(machine.handle(Tick(START), tail_at), RequestPlan)  # once the tail flies
    assert attempt.new_attempt and attempt.previous_plan_id == replan.plan_id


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


def test_a_grasp_seen_after_the_miss_test_gave_up_is_carried():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    machine.handle(GraspMissed(started + GRASP + 2.5), started + GRASP + 2.5)
    machine.handle(GraspDetected(started + GRASP + 2.9), started + GRASP + 3.0)
    assert machine.phase is Phase.CARRY and machine.grasped_at == started + GRASP + 2.9
    assert "after the miss test gave up" in machine.transitions[-1].reason


def _split_replan(machine: MissionMachine, at: float, offset: float = 6.0):
    """A replan asked at ``at`` and flown in two parts (its tail from ``offset`` on)."""
    replan = one(machine.handle(WorldChanged("payload drifted"), at), RequestPlan)
    ready = PlanReady(replan.plan_id, True, "ok", DURATION - 3, 10.0, None, offset)
    upload = one(machine.handle(ready, at + 0.4), Upload)
    assert not upload.tail
    start = one(machine.handle(Uploaded(replan.plan_id, upload.slot, True), at + 0.5), Start)
    machine.handle(StartAcknowledged(replan.plan_id, upload.slot, True), at + 0.55)
    return replan, start, start.at_time + offset


def _head_flying(timing: MissionTiming = TIMING):
    """A machine tracking plan 1, with a replan in two parts verified: (machine, the replan,
    its start, when its tail starts)."""
    machine = MissionMachine(timing, START)
    started = to_tracking(machine)
    replan, start, tail_at = _split_replan(machine, started + 1.0)
    return machine, replan, start, tail_at


def fly_a_replan_and_its_tail() -> tuple[MissionMachine, float, float]:
    """A machine that flew plan 1, then a replan in two parts (plan 2), now on its tail:
    (machine, when plan 2 switched in, when its tail did [s])."""
    machine, replan, start, tail_at = _head_flying()
    machine.handle(Tick(START), start.at_time)
    one(machine.handle(Tick(START), tail_at - TAIL_LEAD_S), Upload)
    one(machine.handle(Uploaded(replan.plan_id, 0, True, tail=True), tail_at - 0.9), Start)
    machine.handle(StartAcknowledged(replan.plan_id, 0, True, tail=True), tail_at - 0.85)
    machine.handle(Tick(START), tail_at)
    return machine, start.at_time, tail_at


def test_each_plan_the_drone_starts_to_fly_rides_on_its_transition_as_a_plan_switch():
    machine, replan_at, tail_at = fly_a_replan_and_its_tail()
    switched = [t for t in machine.transitions if t.switch is not None]
    assert [t.reason for t in switched] == [
        "plan 1 started at the agreed time",
        "switched from plan 1 to plan 2 (slot 1)",
        "plan 2 flies its tail (slot 0)",
    ]
    assert [t.switch for t in switched] == [
        PlanSwitch("start", 1, None, 0, switched[0].time),
        PlanSwitch("replan", 2, 1, 1, replan_at),
        PlanSwitch("tail", 2, 2, 0, tail_at),
    ]


def test_a_replan_in_two_parts_sends_its_tail_shortly_before_the_head_ends():
    machine, replan, start, tail_at = _head_flying(replace(TIMING, track_refresh_s=0.0))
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
    machine, replan, _start, tail_at = _head_flying()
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
    machine, _first, start, tail_at = _head_flying(replace(TIMING, track_refresh_s=0.0))
    machine.handle(Tick(START), start.at_time)
    second, second_start, second_tail = _split_replan(machine, start.at_time + 1.0)
    assert second_start.at_time < tail_at - TAIL_LEAD_S
    machine.handle(Tick(START), second_start.at_time)
    assert machine.active.plan_id == second.plan_id
    assert machine.handle(Tick(START), tail_at - TAIL_LEAD_S) == []  # the old tail is moot
    upload = one(machine.handle(Tick(START), second_tail - TAIL_LEAD_S), Upload)
    assert upload.tail and upload.plan_id == second.plan_id


def test_a_replan_that_would_switch_in_shortly_before_the_tail_waits_for_it():
    machine, _first, _start, tail_at = _head_flying(replace(TIMING, track_refresh_s=0.0))
    late = tail_at - TAIL_YIELD_S - TIMING.replan_lead_s + 0.1
    assert machine.handle(WorldChanged("news"), late) == []
    assert not any("replanning" in t.reason and t.time == late for t in machine.transitions)
    one(machine.handle(Tick(START), tail_at - TAIL_LEAD_S), Upload)


def _tail_on_board():
    """A machine flying a replan's head whose tail waits on board to start: (machine, the
    replan, when its tail starts)."""
    machine, first, _start, tail_at = _head_flying(replace(TIMING, track_refresh_s=0.0))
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
    second, second_start, _ = _split_replan(machine, asked, offset=2.0)
    machine.handle(Tick(START), second_start.at_time)
    assert machine.active.plan_id == second.plan_id and machine.active.slot == 0
    actions = machine.handle(Tick(START), tail_at)  # the old tail is moot: no landing
    assert not any(isinstance(a, Land) for a in actions) and machine.phase is Phase.TRACK
    assert all(a.plan_id == second.plan_id for a in actions if isinstance(a, Upload))


def test_a_payload_that_falls_off_the_hook_lands_the_drone():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    assert machine.handle(PayloadDropped(started + 1.0), started + 1.0) == []  # not carried yet
    machine.handle(GraspDetected(started + GRASP), started + GRASP + 0.1)
    assert machine.phase is Phase.CARRY
    dropped = started + GRASP + 3.0
    land = one(machine.handle(PayloadDropped(dropped), dropped), Land)
    assert "fell off the hook" in land.reason and machine.dropped_at == dropped
    assert machine.phase is Phase.LAND


def test_a_payload_off_the_trailer_before_the_grasp_lands_the_drone_and_says_why():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    lost = started + 1.0
    land = one(machine.handle(PayloadLeftTrailer(lost, "40 cm from its seat"), lost + 0.3), Land)
    assert "fell off the trailer" in land.reason and "40 cm from its seat" in land.reason
    assert machine.left_trailer_at == lost and machine.phase is Phase.LAND


def test_a_payload_off_the_trailer_after_the_grasp_or_a_miss_changes_nothing():
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    machine.handle(GraspDetected(started + GRASP), started + GRASP + 0.1)
    assert machine.handle(PayloadLeftTrailer(started + GRASP + 0.5, "x"), started + GRASP + 1) == []
    assert machine.phase is Phase.CARRY and machine.left_trailer_at is None
    machine = MissionMachine(TIMING, START)
    started = to_tracking(machine)
    machine.handle(GraspMissed(started + GRASP + 0.3), started + GRASP + 0.3)
    assert machine.handle(PayloadLeftTrailer(started + GRASP + 0.5, "x"), started + GRASP + 1) == []
    assert machine.phase is Phase.TRACK and machine.left_trailer_at is None


def test_a_tail_verified_just_after_the_head_ends_still_starts():
    machine, replan, _start, tail_at = _head_flying()
    one(machine.handle(Tick(START), tail_at - TAIL_LEAD_S), Upload)
    assert machine.handle(Tick(START), tail_at + 0.1) == []  # slow upload, 10 % loss
    late = one(machine.handle(Uploaded(replan.plan_id, 0, True, tail=True), tail_at + 0.2), Start)
    assert late.tail and late.at_time == tail_at
    machine.handle(StartAcknowledged(replan.plan_id, 0, True, tail=True), tail_at + 0.21)
    machine.handle(Tick(START), tail_at + 0.25)
    assert machine.active.slot == 0 and machine.phase is Phase.TRACK
