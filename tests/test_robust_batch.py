"""The paper's 48-case batch: the cases, the table and JSON, and (slow) the real batch."""

import json
import os

import numpy as np
import pytest

from groundstation.cli.parser import build_parser
from groundstation.config.mission_file import load_mission, shipped_missions
from groundstation.robust.analysis import AnalysisSettings
from groundstation.robust.batch import (
    HOOK_RADIUS,
    BatchResult,
    CaseResult,
    paper_cases,
    paper_start_positions,
    run_batch,
)
from groundstation.robust.montecarlo import MonteCarloOptions
from groundstation.twin.path import paperclip


def test_paper_cases_are_sixteen_starts_times_three_speeds_outside_the_track():
    cases = paper_cases()
    assert len(cases) == 48
    assert sorted({c.speed_m_s for c in cases}) == [0.6, 0.8, 1.0]
    assert len({c.start_position_m for c in cases}) == 16
    assert [c.index for c in cases] == list(range(48))
    path = paperclip()
    track = np.array([path.position(s)[:2] for s in np.linspace(0, path.length, 400)])
    for x, y, z in paper_start_positions():
        assert z == 1.1
        assert np.min(np.linalg.norm(track - [x, y], axis=1)) > 0.5


def test_case_mission_replaces_speed_and_start_only():
    base = load_mission(shipped_missions()["flight_1"])
    case = paper_cases()[20]
    mission = case.mission(base)
    assert mission.ugv.speed_m_s == case.speed_m_s
    assert mission.drone_start.position_m == case.start_position_m
    assert mission.grasp == base.grasp and mission.target == base.target


def test_table_and_json_report_the_batch():
    cases = paper_cases()[:3]
    results = (
        CaseResult(cases[0], 0.008, 0.004, 6.1, 12.0, 3.0, 20.0),
        CaseResult(cases[1], 0.012, 0.009, 6.4, 11.0, 4.0, 22.0),
        CaseResult(cases[2], None, None, None, 9.0, 0.0, 9.0, "planner: INFEASIBLE: no"),
    )
    batch = BatchResult(results, 50.0)
    assert batch.rho_max_m == 0.012
    assert batch.mc_max_m == 0.009
    assert batch.median_case_s == 20.0
    table = batch.table()
    assert "failed: planner: INFEASIBLE" in table
    assert f"max rho* = 1.200 cm, inside the hook radius {100 * HOOK_RADIUS:.1f} cm" in table
    document = json.loads(batch.to_json())
    assert set(document) == {"cases", "rho_max_m", "mc_max_m", "median_case_s"}
    assert document["cases"][1]["ratio"] == pytest.approx(0.75)
    assert document["cases"][2]["error"].startswith("planner")


@pytest.mark.slow
def test_the_paper_batch_bounds_cover_monte_carlo():
    base = load_mission(shipped_missions()["flight_1"])
    seen = []
    batch = run_batch(
        base,
        paper_cases(),
        AnalysisSettings(monte_carlo=MonteCarloOptions(random_samples=4)),
        progress=lambda done, total, result: seen.append(done),
        workers=2,
    )
    print("\n" + batch.table())
    print(batch.to_json())
    assert seen == list(range(1, 49))
    assert batch.solved
    for result in batch.solved:
        assert result.monte_carlo_m <= result.radius_m


@pytest.mark.slow
def test_the_batch_on_ray_gives_the_local_results():
    """Two cases on the local pool and on a local Ray instance started here, both with
    single-threaded workers: the same ρ*, Monte-Carlo worst case and status."""
    base = load_mission(shipped_missions()["flight_1"])
    cases = paper_cases()[:2]
    settings = AnalysisSettings(monte_carlo=MonteCarloOptions(random_samples=0))
    here = run_batch(base, cases, settings, workers=2)
    on_ray = run_batch(base, cases, settings, workers=2, executor="ray")

    def comparable(result):
        return (result.case.index, result.radius_m, result.monte_carlo_m, result.error)

    assert [comparable(r) for r in on_ray.cases] == [comparable(r) for r in here.cases]
    assert on_ray.solved


def test_one_case_without_monte_carlo_runs_on_ray():
    """One case on a local Ray instance started here, without Monte-Carlo flights and with a
    short multiplier search (a loose but finite ρ*): the batch's Ray path, in seconds."""
    base = load_mission(shipped_missions()["flight_1"])
    settings = AnalysisSettings(monte_carlo=None, iterations=3, budget=4)
    seen = []
    batch = run_batch(
        base,
        paper_cases()[:1],
        settings,
        progress=lambda done, total, result: seen.append((done, total, result.case.index)),
        workers=1,
        executor="ray",
    )
    (result,) = batch.cases
    assert seen == [(1, 1, 0)]
    assert result.error is None and 0 < result.radius_m < 1
    assert result.monte_carlo_m is None and result.ratio is None
    assert batch.solved == (result,)


def test_analyze_runs_on_this_machines_cores_by_default(capsys):
    cores = os.cpu_count() or 1
    assert build_parser().parse_args(["analyze"]).workers == cores
    assert build_parser().parse_args(["analyze", "--workers", "1"]).workers == 1
    with pytest.raises(SystemExit):
        build_parser().parse_args(["analyze", "--help"])
    assert f"all the cores here (default: {cores})" in " ".join(capsys.readouterr().out.split())
