"""Set-up shared by the mission state machine's tests (``test_mission_machine*.py``): the
timing and start pose they fly with, the plan they are given, and machines driven to a known
point of a mission (tracking its first plan; flying a replan in two parts)."""

import numpy as np
import pytest

from groundstation.mission.state_machine import (
    Connected,
    MissionMachine,
    MissionTiming,
    Phase,
    PlanReady,
    PreflightChecked,
    RequestPlan,
    RunPreflight,
    Start,
    StartAcknowledged,
    TakeOff,
    Tick,
    Upload,
    Uploaded,
    WorldChanged,
)
from groundstation.mission.tail_flow import TAIL_LEAD_S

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


def split_replan(machine: MissionMachine, at: float, offset: float = 6.0):
    """A replan asked at ``at`` and flown in two parts (its tail from ``offset`` on)."""
    replan = one(machine.handle(WorldChanged("payload drifted"), at), RequestPlan)
    ready = PlanReady(replan.plan_id, True, "ok", DURATION - 3, 10.0, None, offset)
    upload = one(machine.handle(ready, at + 0.4), Upload)
    assert not upload.tail
    start = one(machine.handle(Uploaded(replan.plan_id, upload.slot, True), at + 0.5), Start)
    machine.handle(StartAcknowledged(replan.plan_id, upload.slot, True), at + 0.55)
    return replan, start, start.at_time + offset


def head_flying(timing: MissionTiming = TIMING):
    """A machine tracking plan 1, with a replan in two parts verified: (machine, the replan,
    its start, when its tail starts)."""
    machine = MissionMachine(timing, START)
    started = to_tracking(machine)
    replan, start, tail_at = split_replan(machine, started + 1.0)
    return machine, replan, start, tail_at


def fly_a_replan_and_its_tail() -> tuple[MissionMachine, float, float]:
    """A machine that flew plan 1, then a replan in two parts (plan 2), now on its tail:
    (machine, when plan 2 switched in, when its tail did [s])."""
    machine, replan, start, tail_at = head_flying()
    machine.handle(Tick(START), start.at_time)
    one(machine.handle(Tick(START), tail_at - TAIL_LEAD_S), Upload)
    one(machine.handle(Uploaded(replan.plan_id, 0, True, tail=True), tail_at - 0.9), Start)
    machine.handle(StartAcknowledged(replan.plan_id, 0, True, tail=True), tail_at - 0.85)
    machine.handle(Tick(START), tail_at)
    return machine, start.at_time, tail_at
