"""The planning worker in this process: a cold plan, then a replan from flight (slow)."""

import numpy as np
import pytest

from drivers.protocol.bundle import decode_bundle
from groundstation.config.mission_file import default_mission
from groundstation.estimate.tracks import BodyTrack
from groundstation.geometry import wrap_angle
from groundstation.model.dynamics import YAW
from groundstation.pipeline import FORECAST_PAST_WINDOW_S, PipelineWorker
from groundstation.plan_jobs import PlanJob
from groundstation.scenario import Scenario
from groundstation.stages import PipelineError, forecast_payload
from groundstation.twin.predictor import measure


def track(body, t: float) -> BodyTrack:
    w, x, y, z = body.quaternion
    return BodyTrack(t, body.position, body.velocity, np.array([x, y, z, w]),
                     body.angular_velocity)  # fmt: skip


@pytest.mark.slow
def test_a_cold_plan_and_a_replan_from_flight():
    mission = default_mission()
    worker = PipelineWorker(mission)
    scenario = Scenario.from_mission(mission)
    scenario.drive(1.0)
    truth = measure(scenario.world, scenario.controller)
    hook = scenario.drone_start_hook_state(worker.model)
    job = PlanJob(1, 102.0, 100.0, track(truth.car, 100.0), track(truth.trailer, 100.0),
                  track(truth.payload, 100.0), hook)  # fmt: skip
    first = worker.run(job)
    print(f"\ncold: {first.timings}, bundle {len(first.bundle)} bytes")
    assert first.success, first.reason
    bundle = decode_bundle(first.bundle)
    assert bundle.plan_id == 1 and bundle.start_time == 102.0
    assert bundle.switch_time == pytest.approx(first.grasp_time_s + 0.05)  # first heavy stage
    lo, hi = mission.grasp.window_s
    assert lo <= first.grasp_time_s <= hi
    scenario.drive(2.0)
    truth = measure(scenario.world, scenario.controller)
    job = PlanJob(2, 105.0, 102.0, track(truth.car, 102.0), track(truth.trailer, 102.0),
                  track(truth.payload, 102.0), hook, previous_plan_id=1, from_flight=True,
                  revealed_parts=(0, 1), carried_shift=(0.02, -0.01, 0.005),
                  requested_at=102.0)  # fmt: skip
    second = worker.run(job)
    print(f"replan: {second.timings}, bundle {len(second.bundle)} bytes")
    assert second.success, second.reason
    assert worker.terrain.revealed == {0, 1}
    shift = 60  # (105 − 102) s / 0.05 s
    carried = first.states[shift, :16].copy()
    carried[0:3] += [0.02, -0.01, 0.005]  # from where the shifted reference is
    assert second.states[0, :16] == pytest.approx(carried)
    head = decode_bundle(second.bundle)
    assert head.carried_shift == pytest.approx((0.02, -0.01, 0.005))
    assert second.grasp_time_s == pytest.approx(first.grasp_time_s - 3.0, abs=0.5)
    # the grasp node was chosen again (more than 4 s ahead) and moved inside the head: plan
    # 1's gains do not serve it, so it goes up whole with its own
    assert "grasp moved" in second.reason and not second.tail_pending
    assert not head.borrows_gains and second.tail_offset_s is None
    assert head.duration == pytest.approx(second.duration_s)
    # the twin ran only to just past the grasp window: the forecast holds after that
    window_end = hi - 3.0
    assert second.predicted_s == pytest.approx(3.0 + window_end + FORECAST_PAST_WINDOW_S)
    after = second.forecast.times > window_end + FORECAST_PAST_WINDOW_S + 0.1
    assert np.all(second.forecast.position[after] == second.forecast.position[-1])

    # a replan of plan 2 under 4 s before its grasp keeps the node: its head flies plan 2's
    # gains (it goes up without any), the tail brings its own
    at = 105.0 + second.grasp_time_s - 3.5
    scenario.drive(at - 0.5 - 102.0)
    truth = measure(scenario.world, scenario.controller)
    job = PlanJob(4, at, at - 0.5, track(truth.car, at - 0.5), track(truth.trailer, at - 0.5),
                  track(truth.payload, at - 0.5), hook, previous_plan_id=2, from_flight=True,
                  revealed_parts=(0, 1), requested_at=at - 0.5)  # fmt: skip
    fourth = worker.run(job)
    assert fourth.success and fourth.tail_pending, fourth.reason
    assert fourth.grasp_time_s == pytest.approx(second.grasp_time_s - (at - 105.0))
    borrowing = decode_bundle(fourth.bundle)
    assert borrowing.borrows_gains and fourth.shift_response is None
    assert borrowing.duration == pytest.approx(fourth.tail_offset_s)
    tail = worker.run_tail(4)
    assert tail.success and set(tail.timings) == {"tail_lqr", "tail_encode"}
    tail_bundle = decode_bundle(tail.tail)
    assert not tail_bundle.borrows_gains and tail_bundle.plan_id == 4
    assert tail_bundle.start_time == pytest.approx(at + fourth.tail_offset_s)
    assert tail.shift_response is not None and tail.gains.shape[1:] == (4, 16)
    with pytest.raises(PipelineError, match="no tail waiting"):
        worker.run_tail(4)
    scenario = Scenario.from_mission(mission)  # the attempt below measures from the start again
    scenario.drive(3.0)

    # a new attempt after a miss: cold, from plan 1's state, its window opening 3 s on
    start = 102.0 + first.grasp_time_s + 1.5
    scenario.drive(start - 1.0 - 103.0)
    truth = measure(scenario.world, scenario.controller)
    at = start - 1.0
    job = PlanJob(3, start, at, track(truth.car, at), track(truth.trailer, at),
                  track(truth.payload, at), hook, previous_plan_id=1, from_flight=True,
                  revealed_parts=(0, 1), new_attempt=True, window_lead_s=3.0,
                  grasp_by=start + 4.5)  # fmt: skip
    third = worker.run(job)
    assert third.success, third.reason
    assert third.reason.startswith("sqp: best of")  # a fresh choice of the grasp node
    shift = round((start - 102.0) / 0.05)
    expected = first.states[shift, :16].copy()
    expected[YAW] = wrap_angle(expected[YAW])  # a cold plan counts its yaw from (−π, π]
    assert third.states[0, :16] == pytest.approx(expected)
    assert 3.0 - 1e-9 <= third.grasp_time_s <= 4.5 + 1e-9  # its window cut at grasp_by


def test_the_forecast_is_resampled_onto_the_plans_grid():
    mission = default_mission()
    scenario = Scenario.from_mission(mission)
    scenario.drive(1.0)
    truth = measure(scenario.world, scenario.controller)
    predictor = scenario.predictor
    raw = predictor.predict(truth, 3.0)
    shifted = forecast_payload(predictor, truth, 0.5, 2.0, 0.05)
    assert shifted.times[0] == 0.0 and shifted.times[-1] == pytest.approx(2.0)
    assert shifted.position[0] == pytest.approx(raw.position[10], abs=1e-9)
    between = forecast_payload(predictor, truth, 0.525, 1.0, 0.05)
    expected = 0.5 * (raw.position[10] + raw.position[11])
    assert between.position[0] == pytest.approx(expected, abs=1e-9)
    short = forecast_payload(predictor, truth, 0.5, 2.0, 0.05, needed_s=1.0)
    assert short.times[-1] == pytest.approx(2.0)  # the whole grid, the twin run only 1.6 s
    assert short.position[20] == pytest.approx(raw.position[30], abs=1e-9)
    assert np.all(short.position[34:] == short.position[-1])


def test_a_cold_plan_starts_when_the_payload_comes_near_the_drone():
    """best_start: within the window, the moment the Phase 1 reference's first point (the
    payload T_d steps earlier) is nearest the drone, checked against a direct forecast."""
    mission = default_mission()
    worker = PipelineWorker(mission, compile_functions=False)
    scenario = Scenario.from_mission(mission)
    scenario.drive(1.0)
    truth = measure(scenario.world, scenario.controller)
    hook = scenario.drone_start_hook_state(worker.model)
    job = PlanJob(1, 103.0, 100.0, track(truth.car, 100.0), track(truth.trailer, 100.0),
                  track(truth.payload, 100.0), hook, start_window_s=16.0)  # fmt: skip
    chosen = worker.best_start(job)
    assert 103.0 <= chosen <= 119.0
    delay = worker.task.delay_steps * worker.task.step_s
    raw = worker.predictor.predict(worker.measurement(job), 20.0)

    def distance(start: float) -> float:
        t = start - 100.0 - delay
        xy = [np.interp(t, raw.times, raw.position[:, j]) for j in (0, 1)]
        return float(np.linalg.norm(np.array(xy) - hook[0:2]))

    others = [distance(103.0 + s) for s in np.arange(0.0, 16.0, 0.25)]
    print(
        f"\nstart {chosen - 103.0:.2f} s later: {distance(chosen):.3f} m from the drone "
        f"(asked-for start {distance(103.0):.3f} m, farthest {max(others):.3f} m)"
    )
    assert distance(chosen) <= min(others) + 0.02
