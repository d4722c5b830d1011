"""What a campaign writes and prints: a tiny campaign through the command line (two runs
that end before take-off, tracking lost from the start, so each takes seconds), and the
report's binned rates and figure note on made-up rows."""

import contextlib
import csv
import io
import json
import shutil
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from groundstation.campaign.report import (
    bins,
    plot_success,
    report_text,
    scalar_values,
    wilson_interval,
)
from groundstation.campaign.runner import RunRow
from groundstation.cli import main

TINY = """\
format_version = 1
name = "tiny"
mission = "rough_terrain"
seed = 4
runs = 2

[grid]
"faults.mocap_dropout" = [[0.0, 100.0]]

[sample]
"faults.radio_latency_s" = { uniform = [0.002, 0.004] }
"truth.inertia_scale" = { uniform = [0.9, 1.1] }
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny campaign flown once with ``--json``: (its directory, the printed JSON)."""
    folder = tmp_path_factory.mktemp("campaign")
    spec = folder / "tiny.toml"
    spec.write_text(TINY)
    out = folder / "out"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["campaign", str(spec), "--out", str(out), "--workers", "2", "--json"])
    assert code == 0
    return out, json.loads(printed.getvalue())


def test_the_json_and_summary_json_give_the_campaigns_figures(tiny):
    out, printed = tiny
    keys = {"runs", "succeeded", "success_rate", "wall_s", "runs_per_hour", "executor"}
    assert keys <= set(printed)
    assert printed["runs"] == 2 and printed["succeeded"] == 0 and printed["success_rate"] == 0
    assert printed["executor"] == "local" and printed["wall_s"] > 0
    assert printed["runs_per_hour"] == pytest.approx(3600 * 2 / printed["wall_s"])
    assert printed["causes"] == {"refused": 2}
    assert json.loads((out / "summary.json").read_text()) == printed


def test_runs_csv_has_every_row_field_and_each_varied_value(tiny):
    out, _ = tiny
    with (out / "runs.csv").open() as file:
        reader = csv.DictReader(file)
        lines = list(reader)
    varied = ["faults.mocap_dropout", "faults.radio_latency_s", "truth.inertia_scale"]
    assert reader.fieldnames == [f.name for f in fields(RunRow)] + varied
    assert [line["run"] for line in lines] == ["0", "1"]
    assert [line["seed"] for line in lines] == ["4", "5"]
    for line in lines:
        assert line["cause"] == "refused" and line["success"] == "False"
        assert json.loads(line["faults.mocap_dropout"]) == [0.0, 100.0]
        assert 0.9 <= float(line["truth.inertia_scale"]) <= 1.1
        assert line["replay"].endswith(f"--truth-inertia-scale {line['truth.inertia_scale']}")
        assert (
            "--rerun  # left out, lockstep only: --truth-inertia-scale"
            in (line["replay_real_time"])
        )
        assert Path(line["log"]).exists()


def test_the_report_lists_each_failure_with_both_replay_commands(tiny):
    out, _ = tiny
    journal = (out / "runs.jsonl").read_text().splitlines()
    rows = sorted((RunRow(**json.loads(line)) for line in journal), key=lambda r: r.run)
    sampled = ["faults.radio_latency_s", "truth.inertia_scale"]
    text = report_text("tiny", rows, ["faults.mocap_dropout"], 10.0, "local", sampled, sampled)
    lines = text.splitlines()
    assert "success (grasped, delivered, released, landed): 0/2 = 0 %" in lines[1]
    assert "  faults.mocap_dropout = [0.0, 100.0]: 0/2 = 0 % [95 % CI 0–66 %]" in lines
    for row in rows:
        at = lines.index(f"  run {row.run} (refused): {row.outcome}")
        assert lines[at + 1] == f"    lockstep:  {row.replay}"
        assert lines[at + 2] == f"    real time: {row.replay_real_time}"
        assert row.replay.startswith(f"groundstation mission {out / 'missions'}")
        assert "--mocap-dropout 0.0:100.0" in row.replay
        assert " --sim --seed " in row.replay_real_time
        value = json.loads(row.values)["faults.radio_latency_s"]
        assert f"  faults.radio_latency_s = {value:g}: 0/1 = 0 %" in text
    assert text.endswith("success.png: success rate against " + ", ".join(sampled))


def test_success_png_is_written_when_a_value_varies(tiny):
    out, _ = tiny
    assert (out / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def snapshot(directory: Path) -> dict[Path, tuple[bytes, int]]:
    """Every file under ``directory``: its bytes and modification time."""
    return {
        path: (path.read_bytes(), path.stat().st_mtime_ns)
        for path in directory.rglob("*")
        if path.is_file()
    }


def test_a_second_campaign_into_the_same_directory_is_refused_without_overwrite(
    tiny, tmp_path, capsys
):
    out = tmp_path / "out"
    shutil.copytree(tiny[0], out)
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    before = snapshot(out)
    assert main(["campaign", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --out {out}: {out / 'runs.jsonl'} exists")
    assert "--overwrite" in err
    assert snapshot(out) == before
    for name in ("runs.csv", "summary.json", "runs.jsonl", "success.png", "missions"):
        path = out / name
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    assert main(["campaign", "--mission", "flight_3", "--seeds", "1", "--out", str(out)]) == 2
    assert f"{out / 'logs' / 'run_00000.mcap'} exists" in capsys.readouterr().err


def test_overwrite_replaces_an_earlier_campaigns_results(tiny, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(tiny[0], out)
    (out / "logs" / "run_00009.mcap").write_bytes(b"a run of a larger campaign")
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY.replace('"truth.inertia_scale" = { uniform = [0.9, 1.1] }\n', ""))
    assert main(["campaign", str(spec), "--out", str(out), "--workers", "2", "--overwrite"]) == 0
    assert {path.name.split(".")[0] for path in (out / "logs").iterdir()} == {
        "run_00000",
        "run_00001",
    }
    with (out / "runs.csv").open() as file:
        assert "truth.inertia_scale" not in next(csv.reader(file))


def made_up_rows(values: list[dict], successes: list[bool]) -> list[RunRow]:
    base = RunRow(
        0, 0, "{}", True, False, True, True, True, True, "success", "delivered", None, None,
        None, None, 0, None, None, None, 100.0, "run.mcap", "lockstep", "real time",
    )  # fmt: skip
    return [
        replace(base, run=i, seed=i, values=json.dumps(v), success=ok,
                cause="success" if ok else "missed the grasp")
        for i, (v, ok) in enumerate(zip(values, successes, strict=True))
    ]  # fmt: skip


def test_a_sampled_scalar_gets_a_rate_per_bin_with_its_interval():
    rng = np.random.default_rng(0)
    masses = rng.uniform(0.05, 0.2, 60)
    successes = list(masses < 0.12)  # heavier payloads fail
    rows = made_up_rows(
        [{"payload.mass_kg": m, "drone_start.position_m": [0, 0, m]} for m in masses], successes
    )
    assert list(scalar_values(rows)) == ["payload.mass_kg"]  # the vector is not binned
    found = bins(scalar_values(rows)["payload.mass_kg"])
    assert len(found) == 6 and sum(int(b.members.sum()) for b in found) == 60
    sampled = ["payload.mass_kg", "drone_start.position_m"]
    text = report_text("made up", rows, [], 1.0, "local", sampled, ["payload.mass_kg"])
    binned = [line for line in text.splitlines() if line.startswith("  payload.mass_kg in [")]
    assert len(binned) == 6
    for line, found_bin in zip(binned, found, strict=True):
        n, k = int(found_bin.members.sum()), int(np.sum(np.array(successes)[found_bin.members]))
        lo, hi = wilson_interval(k, n)
        assert f": {k}/{n} = {100 * k / n:.0f} % [95 % CI {100 * lo:.0f}–{100 * hi:.0f} %]" in line
    assert binned[0].startswith(f"  payload.mass_kg in [{masses.min():.4g}, ")
    assert all("): " in line for line in binned[:-1]) and "]: " in binned[-1]
    assert "drone_start.position_m" not in text
    assert text.splitlines()[-1] == "success.png: success rate against payload.mass_kg"


def test_no_success_png_when_nothing_varies_and_the_report_says_so(tmp_path):
    rows = made_up_rows([{"ugv.speed_m_s": 0.5}] * 3, [True, False, True])
    stale = tmp_path / "success.png"
    stale.write_bytes(b"an earlier campaign's")
    assert plot_success(rows, stale) == []
    assert not stale.exists()
    text = report_text("flat", rows, [], 1.0, "local", ["ugv.speed_m_s"], [])
    assert text.splitlines()[-1] == "no success.png: no scalar value varied across the runs"
    assert "ugv.speed_m_s" not in text  # one value: no rate per bin
    assert plot_success(made_up_rows([{"k": 1}, {"k": 2}], [True, False]), stale) == ["k"]
    assert stale.exists()
