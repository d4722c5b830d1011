"""``groundstation bench replan``, small: a cold plan and two replans through the station's
worker, uploaded through the fake Crazyflie. Nothing here asserts on a time (benchmarks are
not timing tests), only on what the figures are and how they add up."""

import json
import statistics

import pytest

from groundstation.bench.replan import STAGES, bench_replan
from groundstation.bench.report import format_table, jsonable
from groundstation.cli.parser import build_parser


@pytest.fixture(scope="module")
def results():
    return bench_replan(replans=2, progress=lambda message: None)


def test_every_stage_is_reported_and_the_reaction_is_their_sum(results):
    text = json.dumps(jsonable(results))  # one JSON object
    assert "reaction_p50_s" in text and "reaction_p95_s" in text
    assert results["replans"] == 2 and results["replans_failed"] == 0, results["failures"]
    assert set(results["stages"]) == set(STAGES)
    for name, spread in results["stages"].items():
        assert 0 < spread["min"] <= spread["median"] <= spread["p95"] <= spread["max"], name
    reactions = results["reaction_per_replan_s"]
    assert len(reactions) == 2
    assert results["reaction_p50_s"] == pytest.approx(statistics.median(reactions))
    assert max(reactions) <= sum(s["max"] for s in results["stages"].values()) + 1e-9
    assert min(reactions) >= sum(s["min"] for s in results["stages"].values()) - 1e-9
    assert results["upload_packets"]["min"] >= results["bundle_bytes"]["min"] / 30
    assert "reaction_p95_s" in format_table(results)


def test_the_guidance_shift_path_is_measured_at_the_same_points(results):
    shift = results["shift"]
    assert shift["forecast"]["min"] > 0
    assert 0 <= shift["wait"]["min"] <= shift["wait"]["max"] <= 0.1  # the forecast period
    lowest = shift["wait"]["min"] + shift["forecast"]["min"] + shift["radio_one_way_s"]
    highest = shift["wait"]["max"] + shift["forecast"]["max"] + shift["radio_one_way_s"]
    assert lowest - 1e-9 <= shift["reaction_p50_s"] <= shift["reaction_p95_s"] <= highest + 1e-9


def test_the_reference_solves_the_same_gains_by_the_numpy_route(results):
    reference = results["reference"]
    assert set(reference["lqr_numpy_s"]) == {"min", "median", "p95", "max"}
    assert reference["lqr_gain_difference_relative_max"] < 1e-12


def test_the_cli_knows_the_bench():
    args = build_parser().parse_args(["bench", "replan", "--json", "--replans", "4"])
    assert (args.what, args.json, args.replans) == ("replan", True, 4)
