"""The lockstep mission: the whole station and fake hardware on one simulated clock.

Same seed, same result: two processes (each with its own hash seed) fly the default mission
with ``groundstation mission --sim --lockstep --seed N --json`` and print the same summary,
field by field but the wall-clock ones, and the same log digest.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from groundstation.campaign.lockstep import log_digest
from groundstation.campaign.runner import EARLY_TOUCH_S
from groundstation.config.mission_file import shipped_missions
from groundstation.mission.guidance import GuidanceSettings
from logs import Topic, open_log, world_log_path

WALL_CLOCK_FIELDS = ("speedup_over_real_time", "wall_s", "log", "world_log", "figure")


def lockstep_command(seed: int, log, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "groundstation.cli", "mission", "--sim", "--lockstep",
        "--seed", str(seed), "--json", "--log", str(log), *extra,
    ]  # fmt: skip


def test_the_same_seed_flies_the_same_mission_in_two_processes(tmp_path):
    processes = []
    for name, hash_seed in (("a", "1"), ("b", "2")):
        env = dict(os.environ, PYTHONHASHSEED=hash_seed)
        processes.append(
            subprocess.Popen(
                lockstep_command(3, tmp_path / f"{name}.mcap"),
                cwd=tmp_path,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
    outputs = [process.communicate(timeout=900) for process in processes]
    for process, (_, err) in zip(processes, outputs, strict=True):
        assert process.returncode in (0, 1), err[-3000:]
    first, second = (json.loads(out) for out, _ in outputs)
    print(f"\nlockstep: {first['outcome']}; {first['speedup_over_real_time']:.2f}× real time")
    assert first["log_digest"] == log_digest(tmp_path / "a.mcap")
    assert first["world_log"] == str(world_log_path(tmp_path / "a.mcap"))
    for key in WALL_CLOCK_FIELDS:
        first.pop(key), second.pop(key)
    assert first == second
    assert first["clock"].startswith("lockstep")
    assert first["sim_world_lag_s"] == 0.0
    assert first["transitions"][0]["to"] == "preflight"
    # the station's own chain ran on the simulated clock: a plan went up and was started
    topics = set(open_log(tmp_path / "a.mcap").topics())
    assert {Topic.PLAN, Topic.BUNDLE, Topic.POSE_PAYLOAD} <= topics
    assert any("verified in slot" in t["reason"] for t in first["transitions"])
    check_terminal_guidance(tmp_path / "a.mcap")
    # a shift goes out only from a fresh forecast no older than forecast_age_s
    settings = GuidanceSettings()
    assert 0 < first["shift_reaction_p50_s"] <= first["shift_reaction_p95_s"]
    assert first["shift_reaction_p95_s"] < settings.forecast_age_s + 0.05
    check_first_touch(first)
    world = list(open_log(world_log_path(tmp_path / "a.mcap")).messages([Topic.WORLD_CONTACTS]))
    assert len(world) == len(first["contacts"])


def check_first_touch(summary):
    """The world's contact record: the hook first touched the payload at the planned grasp,
    within the strike margin, and the touch was recorded with its geoms."""
    assert summary["grasped"], summary["outcome"]
    touches = [c for c in summary["contacts"] if c["on_payload"]]
    assert touches and all(c["drone_geom"].startswith("drone/") for c in touches)
    first = min(c["first_s"] for c in touches)
    assert abs(summary["planned_grasp_s"] - first) < EARLY_TOUCH_S


def check_terminal_guidance(path):
    """In the guidance window before the last plan's grasp the twin forecast the loop afresh
    (a few times a second) and the station shifted the plan, horizontally only while the cup
    could still follow (not in the last 0.4 s, where the plan's shift response is ~0)."""
    window = GuidanceSettings().window_s
    log = open_log(path)
    plan = list(log.messages([Topic.PLAN]))[-1].message
    start = plan.start_time.seconds + plan.start_time.nanos * 1e-9
    grasp = start + plan.time_s[plan.grasp_index]
    loops = [
        m for m in log.messages([Topic.LOOP_FORECAST]) if m.message.forecast_id == plan.plan_id
    ]
    assert len(loops) >= 2 * window
    shifts = []
    for message in log.messages([Topic.GUIDANCE]):
        values = {v.name: v.value for v in message.message.values}
        if values["plan_id"] == plan.plan_id and not values["unloaded"]:
            stamp = message.message.timestamp
            shifts.append((stamp.seconds + stamp.nanos * 1e-9, values))
    assert shifts and all(grasp - window - 0.05 <= t <= grasp + 0.05 for t, _ in shifts)
    late = np.array([(v["shift_x_m"], v["shift_y_m"]) for t, v in shifts if t > grasp - 0.4])
    assert late.size and np.ptp(late, axis=0).max() < 1e-4  # a vertical ask's tilt: < 0.1 mm


def test_lockstep_options_are_refused_without_lockstep(tmp_path, capsys):
    from groundstation.cli import main

    assert main(["mission", "--sim", "--truth-inertia-scale", "1.2", "--log",
                 str(tmp_path / "f.mcap")]) == 2  # fmt: skip
    assert "--truth-inertia-scale needs --sim --lockstep" in capsys.readouterr().err
    assert main(["mission", "--lockstep", "--log", str(tmp_path / "f.mcap")]) == 2
    assert "--lockstep needs --sim" in capsys.readouterr().err


def test_a_radio_blackout_silences_the_radio_both_ways_and_the_station_hears_it(
    tmp_path, capsys, monkeypatch
):
    """``--radio-blackout 1:3`` in lockstep: the radio model loses every packet handed to it
    either way in [1, 4) s of the mission and none outside (no other loss asked), the
    station declares the link lost after its second of silence, and the summary records
    the blackout among the faults."""
    from groundstation.cli import main
    from sim_bridge.radio import RadioChannel

    handed = []
    transmit = RadioChannel.transmit

    def recorded(channel, size, now):
        arrival = transmit(channel, size, now)
        handed.append((now, arrival is None))
        return arrival

    monkeypatch.setattr(RadioChannel, "transmit", recorded)
    log = tmp_path / "blackout.mcap"
    argv = ["mission", "--sim", "--lockstep", "--radio-blackout", "1:3", "--json", "--log"]
    assert main([*argv, str(log)]) in (0, 1)
    summary = json.loads(capsys.readouterr().out)
    assert summary["faults"]["radio_blackout_s"] == 3.0
    times, lost = (np.array(column) for column in zip(*handed, strict=True))
    inside = (times >= 1.0) & (times < 4.0)
    assert inside.sum() > 100 and lost[inside].all()
    assert (times < 1.0).sum() > 100 and not lost[~inside].any()
    link = [t for t in summary["transitions"] if "link lost" in t["reason"]]
    assert link and 1.9 < link[0]["time_s"] < 2.2, summary["transitions"]


@pytest.mark.slow
def test_model_mismatch_and_faults_reach_the_world(tmp_path):
    """A lockstep run with every fault knob set flies to a safe end and records them."""
    result = subprocess.run(
        lockstep_command(
            5, tmp_path / "f.mcap", "--radio-loss", "0.05", "--radio-latency", "0.01",
            "--mocap-dropout", "20:0.2", "--mocap-rate", "100", "--truth-inertia-scale", "1.2",
            "--truth-friction-scale", "0.5",
        ),
        cwd=tmp_path, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert result.returncode in (0, 1), result.stderr[-3000:]
    summary = json.loads(result.stdout)
    assert summary["faults"]["radio_loss"] == 0.05
    assert summary["faults"]["mocap_dropout_s"] == 0.2
    assert summary["outcome"]


@pytest.mark.slow
def test_replans_converge_for_a_payload_across_its_velocity(tmp_path):
    """A payload at −77° on its trailer, the UGV at 0.95 m/s over the default rough terrain:
    its body x axis sways across 90° from its velocity, and every replan must still converge
    (with eq. 9's branch chosen per instant, 2 of 3 failed and the stale plan flew)."""
    shipped = shipped_missions()["rough_terrain"].read_text()
    text = shipped.replace("speed_m_s = 0.5", "speed_m_s = 0.95").replace(
        "payload_yaw_on_trailer_rad = 0.0", "payload_yaw_on_trailer_rad = -1.34"
    )
    assert text != shipped
    mission = tmp_path / "across.toml"
    mission.write_text(text)
    command = lockstep_command(5, tmp_path / "f.mcap")
    command.insert(command.index("--sim"), str(mission))
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert result.returncode in (0, 1), result.stderr[-3000:]
    summary = json.loads(result.stdout)
    failed = [t["reason"] for t in summary["transitions"] if " failed: " in t["reason"]]
    assert summary["replans"] >= 3 and not failed, failed
    assert summary["replans_flown"] == summary["replans"]
