"""The mission state machine as pure transitions, driven by fake events: the mission as a
whole, the record of its transitions, its timing, and any sequence of events.

The parts of a mission are tested in ``test_mission_machine_<topic>.py``; their shared
set-up is in ``mission_fixtures``. ``fly_a_replan_and_its_tail`` is imported from here by
the report and logbook tests.
"""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mission_fixtures import (
    DURATION,
    GRASP,
    START,
    TIMING,
    fly_a_replan_and_its_tail,
    one,
    to_tracking,
)

from groundstation.errors import ConfigError
from groundstation.mission.safety import SafetyAction, SafetyVerdict
from groundstation.mission.state_machine import (
    Connected,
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
    Safety,
    Start,
    StartAcknowledged,
    Tick,
    Uploaded,
    WorldChanged,
    describe,
)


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
