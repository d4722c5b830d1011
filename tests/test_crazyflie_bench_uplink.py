"""``groundstation bench uplink`` on a synthetic 17 s bundle: the figures it reports.

The bench runs the fakes as processes and uploads through the real links; nothing here
asserts on a time (benchmarks are not timing tests), only on what the figures mean.
"""

import json

import pytest
from link_fixtures import mission_bundle_bytes

from groundstation.bench.report import jsonable
from groundstation.bench.uplink import bench_uplink
from groundstation.cli.parser import build_parser


def test_the_bench_uploads_over_both_links_at_both_losses_and_through_bit_errors():
    data = mission_bundle_bytes(plan_id=3)
    results = bench_uplink(data, runs=1, progress=lambda message: None)
    json.dumps(jsonable(results))  # one JSON object
    assert results["bundle_bytes"] == len(data)
    assert results["duration_s"] == pytest.approx(17.0)
    for link, payload in (("crazyflie", 24), ("tunnel", 122)):
        clean, lossy = results[link]["loss_0.00"], results[link]["loss_0.10"]
        noisy = results[link]["bit_errors_0.001"]
        assert clean["packets"] >= len(data) / payload and clean["resent"] == 0
        assert lossy["packets"] >= clean["packets"] and clean["upload_s"] > 0
        assert noisy["packets"] >= clean["packets"] and noisy["upload_s"] > 0
    # the MAVLink radio does not resend a packet its check caught, the upload does
    assert results["tunnel"]["bit_errors_0.001"]["resent"] > 0
    keys = {"loss_0.00", "loss_0.10", "bit_errors_0.001"}
    assert set(results["ratio_crazyflie_over_tunnel"]) == keys
    assert "gain_error_relative" not in results  # no uncompressed schedule was given


def test_the_cli_knows_the_bench_and_the_mission_pass_through_options():
    parser = build_parser()
    assert parser.parse_args(["bench", "uplink", "--json"]).what == "uplink"
    args = parser.parse_args(
        ["mission", "--sim", "--mocap-dropout", "3:2", "--mocap-dropout", "9:1",
         "--mavlink", "udpout:127.0.0.1:14560", "--signing-key", "k.key"]
    )  # fmt: skip
    assert args.mocap_dropout == ["3:2", "9:1"] and args.signing_key == "k.key"
