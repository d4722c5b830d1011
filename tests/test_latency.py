"""The lockstep's latency model: what it charges for a worker job, and its refit."""

from dataclasses import replace

import numpy as np
import pytest

from groundstation.campaign.latency import Charger, LatencyModel
from groundstation.plan.forecast import PayloadForecast
from groundstation.plan_jobs import PlanJob, PlanOutcome, TailOutcome
from groundstation.worker import run_job, run_tail_job


def job_and_outcome(horizon_s=16.5, iterations=4, nodes=330, timings=None):
    times = np.linspace(0.0, horizon_s, nodes + 1)
    forecast = PayloadForecast(times, np.zeros((nodes + 1, 3)), np.zeros((nodes + 1, 3)), times)
    job = PlanJob(2, 10.5, 10.0, None, None, None, np.zeros(16), iterations=8)
    outcome = PlanOutcome(
        2, True, "ok", 10.5, timings or {"predict": 0.2, "plan": 0.1, "lqr": 0.1, "encode": 0.1},
        solver={"iterations": iterations, "solve_time_s": 0.1}, times=times, forecast=forecast,
    )  # fmt: skip
    return job, outcome


def test_the_charge_is_linear_in_what_the_job_did():
    model = LatencyModel()
    job, outcome = job_and_outcome()
    stages = model.stages(job, outcome)
    assert stages["predict"] == pytest.approx(0.01 + 17.0 / model.twin_real_time_factor)
    assert stages["plan"] == pytest.approx(model.plan_fixed_s + 4 * model.plan_per_iteration_s)
    assert stages["lqr"] == pytest.approx(330 * model.lqr_per_node_s)
    delay, charged = Charger(model)(run_job, (job,), outcome)
    assert delay == pytest.approx(sum(stages.values()))
    assert charged.timings == stages and charged.solver["solve_time_s"] == stages["plan"]
    assert outcome.timings["plan"] == 0.1  # the measured outcome is kept as it was


def test_a_refit_recovers_per_unit_costs_from_measured_timings():
    truth = LatencyModel(twin_real_time_factor=80.0, plan_per_iteration_s=0.03)
    samples = []
    for horizon, iterations, nodes in ((16.5, 3, 330), (8.0, 8, 160), (12.0, 2, 240)):
        job, outcome = job_and_outcome(horizon, iterations, nodes)
        stages = truth.stages(job, outcome)
        stages["predict"] -= truth.predict_fixed_s  # fit: the per-unit parts
        stages["plan"] -= truth.plan_fixed_s
        samples.append((job, job_and_outcome(horizon, iterations, nodes, stages)[1]))
    fitted = LatencyModel.fit(samples)
    assert fitted.twin_real_time_factor == pytest.approx(80.0)
    assert fitted.plan_per_iteration_s == pytest.approx(0.03)
    assert fitted.lqr_per_node_s == pytest.approx(truth.lqr_per_node_s)


def test_a_head_on_borrowed_gains_is_charged_without_them_and_its_tail_with_them():
    model = LatencyModel()
    job, outcome = job_and_outcome()
    head = replace(outcome, tail_pending=True, tail_offset_s=2.0, predicted_s=4.0)
    stages = model.stages(job, head)
    assert stages["predict"] == pytest.approx(0.01 + 4.0 / model.twin_real_time_factor)
    assert stages["lqr"] == pytest.approx(330 * model.reference_per_node_s)
    assert stages["encode"] == pytest.approx(40 * model.encode_per_node_s)  # 2 s of nodes
    charger = Charger(model)
    charger(run_job, (job,), head)
    tail = TailOutcome(2, True, "ok", {"tail_lqr": 0.2, "tail_encode": 0.1}, b"x")
    delay, charged = charger(run_tail_job, (2,), tail)
    assert charged.timings == {
        "tail_lqr": pytest.approx(330 * model.lqr_per_node_s),
        "tail_encode": pytest.approx(330 * model.encode_per_node_s),
    }
    assert delay == pytest.approx(sum(charged.timings.values()))
