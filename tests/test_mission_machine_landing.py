"""The mission state machine ending a mission early or on the ground: a plan flown out
without a grasp, holds and failsafes, the release, and a payload lost off the hook or the
trailer."""

import pytest
from mission_fixtures import DURATION, GRASP, START, TIMING, one, to_tracking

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
    PayloadDropped,
    PayloadLeftTrailer,
    Phase,
    PlanReady,
    PreflightChecked,
    Release,
    Released,
    RequestPlan,
    Safety,
    Tick,
    WorldChanged,
)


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
