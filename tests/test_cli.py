"""The ``groundstation`` command line: what it lists, what it prints, how it fails."""

import json
import logging
import subprocess
import sys
from datetime import datetime

import pytest

from groundstation.cli.launcher import LogExistsError, flight_log_path
from groundstation.cli.parser import build_parser, log_level, main
from groundstation.config.mission_file import shipped_missions
from logs import world_log_path


@pytest.fixture(autouse=True)
def _root_level():
    """``main`` sets the root logger's level; give the next test the level it found."""
    level = logging.getLogger().level
    yield
    logging.getLogger().setLevel(level)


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
        "missions",
        "plan",
        "review",
    ]


@pytest.mark.parametrize("name", sorted(shipped_missions()))
def test_check_accepts_every_shipped_mission_by_name(name, capsys):
    assert main(["check", name]) == 0
    out = capsys.readouterr().out
    assert name in out
    assert "hover before grasp" in out and "hover after grasp" in out
    assert out.rstrip().endswith("the model is consistent")


def test_check_takes_a_file_and_defaults_to_rough_terrain(capsys):
    assert main(["check", str(shipped_missions()["flight_2"])]) == 0
    assert "mission      flight_2" in capsys.readouterr().out
    assert main(["check"]) == 0
    assert "mission      rough_terrain" in capsys.readouterr().out


def test_an_unknown_mission_names_the_shipped_ones(capsys):
    assert main(["check", "no_such_mission"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no_such_mission: ") and "rough_terrain" in err


def test_missions_lists_every_shipped_mission_on_one_line(capsys):
    assert main(["missions"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == sorted(shipped_missions())
    assert "rough terrain" in lines[-1] and lines[-1].startswith("rough_terrain  ")


@pytest.mark.parametrize(
    ("argv", "level"),
    [
        (["check"], logging.WARNING),
        (["-v", "check"], logging.INFO),
        (["check", "-v"], logging.INFO),
        (["-v", "check", "-v"], logging.DEBUG),
        (["check", "-q"], logging.ERROR),
        (["-q", "check"], logging.ERROR),
        (["check", "--log-level", "debug"], logging.DEBUG),
        (["--log-level", "error", "check", "--log-level", "debug"], logging.ERROR),
        (["-vv", "check", "--log-level", "warning"], logging.WARNING),
    ],
)
def test_log_options_go_before_or_after_the_subcommand(argv, level):
    assert log_level(build_parser().parse_args(argv)) == level


def test_quiet_and_verbose_together_are_refused(capsys):
    assert main(["-q", "check", "-v"]) == 2
    assert "-q and -v" in capsys.readouterr().err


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


def test_each_run_logs_to_a_new_timestamped_file(tmp_path):
    at = datetime(2026, 12, 24, 11, 30, 5)
    first = flight_log_path(None, "rough_terrain", tmp_path / "flights", now=at)
    assert first == tmp_path / "flights" / "2026-12-24T11-30-05_rough_terrain.mcap"
    assert first.parent.is_dir()
    assert world_log_path(first).name == "2026-12-24T11-30-05_rough_terrain.world.mcap"
    first.touch()
    second = flight_log_path(None, "rough_terrain", tmp_path / "flights", now=at)
    assert second.name == "2026-12-24T11-30-05_rough_terrain_2.mcap"
    second.with_suffix(".png").touch()  # a figure whose log was deleted keeps its name taken
    third = flight_log_path(None, "rough_terrain", tmp_path / "flights", now=at)
    assert third.name == "2026-12-24T11-30-05_rough_terrain_3.mcap"
    odd = flight_log_path(None, "my test/1", tmp_path, now=at)
    assert odd.parent == tmp_path and odd.name == "2026-12-24T11-30-05_my_test_1.mcap"


def test_the_default_log_is_named_before_anything_flies(tmp_path, capsys):
    assert main(["mission", "flight_3", "--log-dir", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    line = next(line for line in err.splitlines() if line.startswith("mission flight_3"))
    log = line.rsplit("log ", 1)[1]
    assert log.startswith(str(tmp_path / "runs")) and log.endswith("_flight_3.mcap")
    assert "--sim" in err  # then refused: no drone was given


@pytest.mark.parametrize("existing", ["f.mcap", "f.world.mcap", "f.png"])
def test_an_existing_log_is_not_overwritten_without_overwrite(tmp_path, capsys, existing):
    (tmp_path / existing).write_bytes(b"an earlier flight")
    log = str(tmp_path / "f.mcap")
    assert main(["mission", "--sim", "--lockstep", "--log", log]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / existing} exists" in err and "--overwrite" in err
    assert (tmp_path / existing).read_bytes() == b"an earlier flight"
    with pytest.raises(LogExistsError):
        flight_log_path(tmp_path / "f.mcap", "x", tmp_path)
    assert main(["mission", "--overwrite", "--log", log]) == 2  # past the check, then no drone
    assert "exists" not in (err := capsys.readouterr().err) and "--sim" in err


def test_the_mission_is_named_one_way_only(capsys):
    with pytest.raises(SystemExit):
        main(["mission", "--config", str(shipped_missions()["flight_1"])])
    assert "unrecognized arguments: --config" in capsys.readouterr().err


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
    (log,) = (tmp_path / "flights").glob("*_rough_terrain.mcap")
    assert summary["log"] == str(log.relative_to(tmp_path))
    assert log.stat().st_size > 10_000 and world_log_path(log).exists()
    assert summary["world_log"] == str(world_log_path(log.relative_to(tmp_path)))
    assert summary["figure"] == str(log.relative_to(tmp_path).with_suffix(".png"))
    assert log.with_suffix(".png").is_file()


@pytest.mark.slow
def test_analyze_one_case_prints_a_sound_bound(capsys):
    mission = str(shipped_missions()["flight_1"])
    assert main(["analyze", mission, "--cases", "1", "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    case = results["cases"][0]
    assert case["rho_m"] is not None, case["error"]
    assert case["mc_m"] <= case["rho_m"]


@pytest.mark.parametrize(
    ("extra", "local", "multicast"),
    [
        (["--natnet", "127.0.0.1"], "127.0.0.1", False),
        (["--natnet", "192.0.2.10"], "0.0.0.0", False),
        (["--natnet", "192.0.2.10", "--natnet-local", "192.0.2.20"], "192.0.2.20", False),
        (["--natnet", "192.0.2.10", "--natnet-multicast"], "0.0.0.0", True),
    ],
)
def test_the_natnet_client_listens_where_a_remote_motive_can_reach_it(
    extra, local, multicast, tmp_path
):
    from groundstation.cli.launcher import mission_options
    from groundstation.config.mission_file import default_mission

    command = ["mission", "--crazyflie", "radio://0/80/2M", "--log", str(tmp_path / "f.mcap")]
    args = build_parser().parse_args([*command, *extra])
    options = mission_options(args, default_mission(), None)
    assert (options.natnet_local_address, options.natnet_multicast) == (local, multicast)


def test_hardware_without_a_natnet_server_is_refused_not_silently_loopback(tmp_path, capsys):
    command = ["mission", "--crazyflie", "radio://0/80/2M", "--log", str(tmp_path / "f.mcap")]
    assert main(command) == 2
    err = capsys.readouterr().err
    assert "error: give the mocap: --natnet HOST" in err
    assert not (tmp_path / "f.mcap").exists()  # refused before anything was opened
