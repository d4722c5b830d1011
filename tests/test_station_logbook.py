"""The station's log vocabulary: every record it writes comes back from the reader."""

import time

import numpy as np
import pytest
from mission_fixtures import fly_a_replan_and_its_tail

from drivers.link import LinkStatistics, UploadReport
from groundstation.config.mocap_axes import BodyNames
from groundstation.estimate.tracks import RodTrack
from groundstation.loop_forecast import LoopForecast
from groundstation.mission.events import Phase, PlanSwitch, Transition
from groundstation.mission.logbook import StationLog
from groundstation.plan.forecast import PayloadForecast
from groundstation.plan_jobs import PlanOutcome
from logs import PlanSwitchKind, PlanSwitchLog, Topic, convert, open_log


def outcome(plan_id: int = 3, success: bool = True) -> PlanOutcome:
    k = 11
    t = 0.05 * np.arange(k)
    states = np.zeros((k, 17))
    states[:, 0] = t
    states[:6, 16] = 1.0
    inputs = np.zeros((k - 1, 5))
    inputs[5, 4] = 1.0
    forecast = PayloadForecast(t, np.column_stack([t, t, t]), np.ones((k, 3)), np.zeros(k))
    return PlanOutcome(
        plan_id=plan_id, success=success, reason="sqp: converged", start_time=time.monotonic(),
        timings={"predict": 0.1, "plan": 0.2, "lqr": 0.05, "encode": 0.01}, duration_s=0.5,
        grasp_time_s=0.25, bundle=b"HGMB-bytes", times=t, states=states, inputs=inputs,
        hook_path=states[:, :3], forecast=forecast, gain_times=t, gains=np.ones((k, 4, 16)),
        solver={"iterations": 7, "solve_time_s": 0.2, "objective": 3.5, "max_gap": 1e-9,
                "grasp_index": 5},
    )  # fmt: skip


def test_every_station_record_is_read_back(tmp_path):
    path = tmp_path / "log.mcap"
    log = StationLog.open(path, {"mission": {"name": "test"}})
    now = time.monotonic()
    started = PlanSwitch("start", 3, None, 0, now)
    log.transition(
        Transition(now, Phase.WAIT_START, Phase.TRACK, "plan 3 started", "info", started)
    )
    log.transition(Transition(now, Phase.TRACK, Phase.CARRY, "grasp seen", "info"))
    log.note(now, "replan kept out", "warning")
    bodies = BodyNames()
    for name in ("drone", "hook", "ugv", "trailer", "payload", "rod"):
        log.pose(name, bodies, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), now)
    log.rod(RodTrack(now, np.array([0.1, -0.2]), np.array([0.0, 0.5])), now)
    log.tracking(0.03, np.array([0.01, 0.02, 0.0]), now)
    log.shift(3, np.array([0.01, -0.02, 0.0]), False, now)
    log.shift(3, np.zeros(3), False, now + 0.02, np.array([0.0, 0.01, 0.0]), np.ones(3) * 0.005)
    statistics = LinkStatistics(
        "udp://127.0.0.1:1", True, False, 0, 0.01, 12.0, float("nan"), 10, 9, 5, 1, 0,
        0.0, 0.0, None,
    )  # fmt: skip
    log.link(statistics, now)
    log.outcome(outcome(), 0.4, 10.0)
    log.outcome(outcome(4, success=False), 0.3, 10.5)
    log.loop_forecast(LoopForecast(3, now - 0.05, outcome().forecast))
    log.loop_forecast(LoopForecast(3, now, None, "ValueError: no track"))  # nothing to log
    log.upload(outcome(), 1, UploadReport(1, 2, 10, 123, 4, 0, 0.05), 11.0, tail=False)
    log.close()
    assert sum(log.dropped.values()) == 0

    reader = open_log(path)
    topics = set(reader.topics())
    for topic in Topic:
        if topic not in (Topic.SCENE, Topic.WORLD_CONTACTS):  # the scene's and the world's
            assert topic in topics, topic
    (loop,) = reader.messages([Topic.LOOP_FORECAST])
    assert loop.message.forecast_id == 3 and len(loop.message.time_s) == 11
    shift, aimed = ({v.name: v.value for v in m.message.values}
                    for m in reader.messages([Topic.GUIDANCE]))  # fmt: skip
    assert shift["shift_y_m"] == -0.02 and "goal_x_m" not in shift
    assert aimed["goal_y_m"] == 0.01 and aimed["expected_z_m"] == 0.005
    events = [m.message.reason for m in reader.messages([Topic.EVENTS])]
    assert "grasp seen" in events and "replan kept out" in events
    assert any("plan 4 failed" in e for e in events)
    plans = list(reader.messages([Topic.PLAN]))
    assert len(plans) == 1 and plans[0].message.plan_id == 3  # only the plan that succeeded
    stages = {m.message.stage for m in reader.messages([Topic.TIMING])}
    assert stages == {"predict", "plan", "lqr", "encode", "pipeline", "upload"}
    assert [a.data for a in reader.attachments() if a.name.startswith("bundle_3_")] == [
        b"HGMB-bytes"
    ]
    (switch,) = reader.messages([Topic.PLAN_SWITCH])
    assert convert.plan_switch_from_proto(switch.message) == PlanSwitchLog(
        PlanSwitchKind.START, 3, 0, 0, log.ns(now)
    )
    angles = next(iter(reader.messages([Topic.ROD_ANGLES]))).message
    assert angles is not None
    assert reader.metadata()["mission"]["name"] == "test"


def test_log_times_follow_the_station_clock(tmp_path):
    log = StationLog.open(tmp_path / "t.mcap", {})
    now = time.monotonic()
    assert log.ns(now + 1.0) - log.ns(now) == pytest.approx(1e9, abs=1)
    log.close()
    epoch = 1_800_000_000_000_000_000
    log = StationLog.open(tmp_path / "e.mcap", {}, epoch_ns=epoch)
    assert log.ns(2.5) == epoch + 2_500_000_000  # station time 0 is the given wall-clock time
    log.close()


def test_a_flown_replan_and_its_tail_are_logged_as_plan_switches_in_order(tmp_path):
    """The machine starts plan 1, switches to a replan (plan 2) flown in two parts, then to
    its tail: one ``/plan/switch`` each, in that order, stamped as its event on ``/events``."""
    machine, replan_at, tail_at = fly_a_replan_and_its_tail()
    log = StationLog.open(tmp_path / "log.mcap", {}, epoch_ns=1_800_000_000_000_000_000)
    for transition in machine.transitions:
        log.transition(transition)
    log.close()
    reader = open_log(tmp_path / "log.mcap")
    switches = list(reader.messages([Topic.PLAN_SWITCH]))
    started = next(t.time for t in machine.transitions if t.reason.startswith("plan 1 started"))
    assert [convert.plan_switch_from_proto(m.message) for m in switches] == [
        PlanSwitchLog(PlanSwitchKind.START, 1, 0, 0, log.ns(started)),
        PlanSwitchLog(PlanSwitchKind.REPLAN, 2, 1, 1, log.ns(replan_at)),
        PlanSwitchLog(PlanSwitchKind.TAIL, 2, 2, 0, log.ns(tail_at)),
    ]
    events = {m.message.reason: m.publish_time_ns for m in reader.messages([Topic.EVENTS])}
    assert [m.publish_time_ns for m in switches] == [
        events["plan 1 started at the agreed time"],
        events["switched from plan 1 to plan 2 (slot 1)"],
        events["plan 2 flies its tail (slot 0)"],
    ]
