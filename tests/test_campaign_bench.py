"""``groundstation bench campaign``: both passes fly the same seeds, and (slow) its figures."""

import os
from dataclasses import replace
from types import SimpleNamespace

import pytest

from groundstation.campaign import bench
from groundstation.campaign.bench import bench_campaign, same_run
from groundstation.campaign.runner import RunRow

WIDE = max(2, os.cpu_count() or 1)
KEYS = {
    "mission", "runs_per_pass", "seeds", "runs_per_hour_1_worker",
    f"runs_per_hour_{WIDE}_workers", "ratio", "speedup_over_real_time", "worker_peak_rss_mb",
    "same_results", "succeeded",
}  # fmt: skip


def row(run) -> RunRow:
    return RunRow(
        run.index, run.seed, "{}", True, False, True, True, True, True, "success", "delivered",
        None, None, None, None, 0, 30.0, 10.0, 3.0, 400.0, "run.mcap", "lockstep", "real time",
    )  # fmt: skip


@pytest.mark.parametrize("runs", [1, 3])
def test_both_passes_fly_the_same_seeds_a_multiple_of_the_workers(monkeypatch, runs):
    flown = {}

    def execute(missions, directory, workers):
        flown[workers] = [m.seed for m in missions]
        return [replace(row(m), wall_s=10.0 * workers) for m in missions], 10.0 / workers

    monkeypatch.setattr(bench, "execute", execute)
    results = bench_campaign(runs=runs)
    count = WIDE * -(-runs // WIDE)
    assert flown == {1: list(range(count)), WIDE: list(range(count))}
    assert set(results) == KEYS
    assert results["runs_per_pass"] == count and results["seeds"] == list(range(count))
    assert results["ratio"] == pytest.approx(WIDE)
    assert results["same_results"]  # wall-clock fields aside
    assert results["worker_peak_rss_mb"] == 400.0


def test_same_run_tells_a_different_outcome_apart():
    first = row(SimpleNamespace(index=0, seed=0))
    assert same_run(first) == same_run(replace(first, wall_s=99.0, log="elsewhere.mcap"))
    assert same_run(first) != same_run(replace(first, outcome="missed"))


@pytest.mark.slow
def test_bench_campaign_of_one_run_gives_its_figures():
    results = bench_campaign(runs=1)
    print(results)
    assert set(results) == KEYS
    assert results["runs_per_pass"] == WIDE and results["seeds"] == list(range(WIDE))
    assert results["same_results"] is True
    assert results["runs_per_hour_1_worker"] > 0 and results["ratio"] > 0
    spread = results["speedup_over_real_time"]
    assert 0 < spread["min"] <= spread["median"] <= spread["max"]
    assert results["worker_peak_rss_mb"] > 50
    assert 0 <= results["succeeded"] <= WIDE
