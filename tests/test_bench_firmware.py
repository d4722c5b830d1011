"""``groundstation bench firmware``, small: a real plan's bundle, 2 passes over 1000 ticks.

Benchmarks are not timing tests: nothing here asserts on how fast anything is, only on what
the figures are, that they are finite and positive, and how the counts follow the bundle.
"""

import dataclasses
import json
import math

import pytest
from plan_fixtures import planned_bundle_bytes
from test_protocol_bundle import simple_bundle

from drivers.protocol.bundle import decode_bundle, encode_bundle
from groundstation.bench.firmware import TickSetup, bench_firmware, tick_operations
from groundstation.bench.report import format_table, jsonable
from groundstation.cli.parser import build_parser

PATHS = ("core", "binding", "python_law")


@pytest.fixture(scope="module")
def planned() -> bytes:
    return planned_bundle_bytes()


@pytest.fixture(scope="module")
def results(planned):
    return bench_firmware(planned, passes=2, ticks=1000, progress=lambda m: None)


def numbers(value):
    """Every number in a nested dict of results."""
    if isinstance(value, dict):
        for item in value.values():
            yield from numbers(item)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield value


def test_every_path_is_timed_and_every_figure_is_finite_and_positive(results):
    assert json.loads(json.dumps(jsonable(results))) == jsonable(results)  # one JSON object
    assert results["ticks"] == 1000 and results["passes"] == 2
    for path in PATHS:
        spread = results["host_tick_us"][path]
        assert list(spread) == ["min", "median", "p95"]
        assert 0 < spread["min"] <= spread["median"] <= spread["p95"], path
    for name in ("ratio_python_over_core", "ratio_python_over_binding", "ratio_binding_over_core"):
        ratio = results[name]
        assert 0 < ratio["min"] <= ratio["median"] <= ratio["max"], name
    for name in ("flops_per_tick", "flops_by_part", "other_operations_per_tick", "stm32f405"):
        values = list(numbers(results[name]))
        assert values and all(math.isfinite(v) and v > 0 for v in values), name
    budget = results["stm32f405"]
    assert budget["cycles_per_tick_available"] == pytest.approx(168e6 / 500)
    assert "DDI 0439" in budget["assumptions"]


def test_the_three_paths_compute_the_same_tick(results):
    differences = results["max_abs_difference_u"]
    assert differences["core_vs_binding"] == 0.0  # the same C code on the same float32 inputs
    assert differences["python_law_vs_core"] < 1e-3  # float32 against float64 [N, N m]


def test_the_flop_counts_add_up_and_follow_the_bundle(results, planned):
    flops = results["flops_per_tick"]
    assert flops["total"] == flops["f32"] + flops["f64"] == sum(results["flops_by_part"].values())
    assert results["reference"]["coded_channels"] <= results["reference"]["channels"] == 20
    bundle = decode_bundle(planned)
    setup = TickSetup.firmware()
    parts = tick_operations(bundle, setup)
    assert parts["reference_ahead"] == parts["reference"]  # the lead reads the reference twice
    led = tick_operations(bundle, dataclasses.replace(setup, lead=0.0, unloaded=False))
    assert "reference_ahead" not in led
    assert parts["flown"]["f32_flops"] - led["flown"]["f32_flops"] == 3  # the hook's weight
    linear = decode_bundle(encode_bundle(simple_bundle()))
    assert linear.reference.degree == 1
    coded = int((linear.reference.scales != 0).sum())
    assert tick_operations(linear, setup)["reference"]["f32_flops"] == 1 + 8 * coded


def test_the_text_output_has_the_figures(results):
    text = format_table(results)
    for line in ("host_tick_us", "python_law", "ratio_python_over_core", "flops_per_tick",
                 "fpu_bound_share_of_tick", "estimate_headroom"):  # fmt: skip
        assert line in text


def test_bench_firmware_is_a_bench_subcommand():
    args = build_parser().parse_args(["bench", "firmware", "--json"])
    assert (args.what, args.json, args.runs) == ("firmware", True, 3)
