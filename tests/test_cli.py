"""The ``groundstation`` command line: what it lists, what it prints, how it fails."""

import json
import subprocess
import sys

import pytest

from groundstation.cli import build_parser, main
from groundstation.mission_file import shipped_missions


def test_only_finished_subcommands_are_listed():
    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command")
    assert sorted(commands.choices) == [
        "analyze",
        "bench",
        "campaign",
        "check",
        "lap",
        "mission",
        "plan",
        "review",
    ]


@pytest.mark.parametrize("name", sorted(shipped_missions()))
def test_check_accepts_every_shipped_mission(name, capsys):
    assert main(["check", str(shipped_missions()[name])]) == 0
    out = capsys.readouterr().out
    assert name in out
    assert "hover before grasp" in out and "hover after grasp" in out
    assert out.rstrip().endswith("the model is consistent")


def test_check_refuses_a_bad_file_with_a_message(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("format_version = 1\nname = 'x'\n")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "bad.toml" in err and "missing" in err


def test_bench_twin_prints_the_real_time_factor_as_json(capsys):
    assert main(["bench", "twin", "--runs", "1", "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    assert results["real_time_factor"] > 1.0
    assert results["ratio_twin_over_world"] > 1.0


@pytest.mark.slow
def test_plan_solves_a_shipped_mission_and_writes_its_figure(tmp_path, capsys):
    figure = tmp_path / "plan.png"
    mission = str(shipped_missions()["flight_3"])
    assert main(["plan", mission, "--out", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "plan: solved" in out
    assert figure.stat().st_size > 10_000


@pytest.mark.slow
def test_bench_station_prints_pose_out_latency_at_360_hz(capsys):
    assert main(["bench", "station", "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    assert results["rate_hz"] == 360.0
    assert 0 < results["p50_ms"] <= results["p99_ms"]
    assert results["frames"] > 0


@pytest.mark.slow
def test_bench_plan_prints_the_figures_the_issue_names(capsys):
    assert main(["bench", "plan", "--runs", "1", "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    for key in (
        "sqp_cold_s",
        "sqp_warm_s",
        "ipopt_s",
        "ratio_ipopt_over_sqp",
        "grasp_time_s",
        "grasp_position_error_m",
        "grasp_velocity_error_mps",
    ):
        assert key in results
    assert results["grasp_position_error_m"] < 0.01
    assert results["objective_gap_relative"] < 0.01


def test_lap_renders_a_picture(tmp_path):
    """In a fresh process: the off-screen GL platform must be chosen before mujoco loads."""
    out = tmp_path / "lap.png"
    result = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "lap", "--out", str(out), "--frames", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if result.returncode != 0 and ("EGL" in result.stderr or "OpenGL" in result.stderr):
        pytest.skip(f"no off-screen OpenGL here: {result.stderr.strip().splitlines()[-1]}")
    assert result.returncode == 0, result.stderr
    assert out.stat().st_size > 10_000


def test_review_saves_a_recording_of_a_flight_log(tmp_path, capsys):
    from test_logs_roundtrip import write_synthetic_flight

    log = tmp_path / "flight.mcap"
    write_synthetic_flight(log)
    out = tmp_path / "flight.rrd"
    assert main(["review", str(log), "--save", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert "recording written" in capsys.readouterr().out


def test_review_of_a_missing_log_is_a_clear_error(tmp_path, capsys):
    assert main(["review", str(tmp_path / "nothing.mcap"), "--save", str(tmp_path / "x.rrd")]) == 2
    assert "nothing.mcap" in capsys.readouterr().err


def test_mission_without_sim_or_drone_is_a_clear_error(tmp_path, capsys):
    assert main(["mission", "--log", str(tmp_path / "f.mcap")]) == 2
    assert "--sim" in capsys.readouterr().err


@pytest.mark.slow
def test_the_main_job_grasps_the_payload_through_the_real_drivers(tmp_path):
    """The README's first command, ``groundstation mission --sim`` on its embedded default
    (rough terrain): sim_bridge as a process, cflib, NatNet, the station. Slow: about a
    minute, and it needs a machine quiet enough for the world to keep real time (under a load
    of 5 on 2 cores its world fell 0.19 s behind and the grasp was missed)."""
    result = subprocess.run(
        [sys.executable, "-m", "groundstation.cli", "mission", "--sim", "--json"],
        capture_output=True, text=True, timeout=900, cwd=tmp_path,
    )  # fmt: skip
    summary = json.loads(result.stdout)
    print(f"\nmain job: {summary['outcome']}; sim world lag {summary['sim_world_lag_s']} s")
    assert summary["grasped"], result.stderr[-2000:]
    assert summary["delivered"]
    assert result.returncode == 0
    assert summary["sim_world_lag_s"] is not None  # sim_bridge said how it kept time
    assert (tmp_path / "flight.mcap").stat().st_size > 10_000


@pytest.mark.slow
def test_analyze_one_case_prints_a_sound_bound(capsys):
    mission = str(shipped_missions()["flight_1"])
    assert main(["analyze", mission, "--cases", "1", "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    case = results["cases"][0]
    assert case["rho_m"] is not None, case["error"]
    assert case["mc_m"] <= case["rho_m"]
