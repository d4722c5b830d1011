"""Campaigns: the spec file, its expansion into seeded runs, the rates and the executors."""

import json
from importlib.resources import files
from pathlib import Path
from types import SimpleNamespace

import pytest

from groundstation.campaign.bench import same_run
from groundstation.campaign.report import rate_line, wilson_interval
from groundstation.campaign.runner import cause_of, execute, handled_by_station, replay_command
from groundstation.campaign.spec import campaign_from_document, load_campaign, seeds_campaign
from groundstation.errors import ConfigError


def document(**fields):
    return {"format_version": 1, "mission": "rough_terrain", **fields}


def test_a_grid_and_a_sample_expand_into_seeded_runs_the_same_way_twice():
    spec = campaign_from_document(
        document(
            seed=7,
            runs=2,
            grid={"ugv.speed_m_s": [0.3, 1.0]},
            sample={
                "payload.mass_kg": {"uniform": [0.05, 0.2]},
                "drone_start.position_m": {"uniform": [[-1.5, -1.5, 0.8], [1.5, 1.5, 1.5]]},
                "terrain.seed": {"integers": [0, 1000]},
                "faults.radio_loss": {"choice": [0.0, 0.1]},
                "truth.inertia_scale": {"uniform": [0.8, 1.2]},
            },
        )
    )
    runs = spec.expand()
    assert [r.seed for r in runs] == [7, 8, 7, 8]  # each grid point flies the same seeds
    assert [r.mission.ugv.speed_m_s for r in runs] == [0.3, 0.3, 1.0, 1.0]
    for run in runs:
        assert 0.05 <= run.mission.payload.mass_kg <= 0.2
        assert run.mission.terrain.seed == run.values["terrain.seed"]
        assert run.run.radio_loss in (0.0, 0.1)
        assert 0.8 <= run.run.inertia_scale <= 1.2
        assert run.run.truth().quadrotor.inertia_x == pytest.approx(1.5e-3 * run.run.inertia_scale)
    assert [r.values for r in spec.expand()] == [r.values for r in runs]
    assert len({r.mission.payload.mass_kg for r in runs}) == 2
    assert runs[0].values["payload.mass_kg"] == runs[2].values["payload.mass_kg"]


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"runs": 0}, "runs must be an integer"),
        ({"grid": {"speed": [1]}}, "expected section.field"),
        ({"grid": {"faults.wind": [1]}}, "unknown fault"),
        ({"sample": {"payload.mass_kg": {"normal": [0, 1]}}}, "expected one of"),
        ({"sample": {"payload.mass_kg": {"uniform": [0.2, 0.1]}}}, "lo ≤ hi"),
        ({"grid": {"ugv.speed_m_s": [9.0]}}, "speed_m_s"),
        ({"grid": {"ugv.speed_m_s": [0.5]}, "sample": {"ugv.speed_m_s": {"choice": [1]}}}, "both"),
        ({"colour": "red"}, "unknown key"),
    ],
)
def test_a_bad_campaign_is_refused_before_anything_flies(fields, message):
    with pytest.raises(ConfigError, match=message):
        campaign_from_document(document(**fields))


def test_wilson_interval():
    lo, hi = wilson_interval(9, 10)
    assert (lo, hi) == (pytest.approx(0.5958, abs=1e-3), pytest.approx(0.9821, abs=1e-3))
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert wilson_interval(10, 10)[0] == pytest.approx(0.7225, abs=1e-3)


def test_causes_come_from_the_outcome():
    assert cause_of("plan 3 ended without a grasp", False, False) == "missed the grasp"
    assert cause_of("safety: tracking error 0.50 m above 0.5 m", False, False) == "tracking alarm"
    assert cause_of("anything", True, True) == "success"
    struck = "missed: struck the payload before the grasp"
    assert cause_of("plan 3 ended without a grasp", False, False, 0.4) == struck
    assert cause_of("plan 3 ended without a grasp", False, False, 0.05) == "missed the grasp"
    assert cause_of("plan 3 ended without a grasp", False, False, None) == "missed the grasp"
    delivered = "plan 5 flown with the payload: delivered"
    caught = f"{delivered}; release failed: the hook is still 0.06 m from the loop (caught)"
    assert cause_of(caught, False, True) == "release failed"
    assert cause_of(f"{delivered}; release not done in 45.0 s", False, True) == "release failed"
    unconfirmed = f"{delivered}; payload set down (landing not confirmed in 12.0 s)"
    assert cause_of(unconfirmed, False, True) == "landing not confirmed"
    assert cause_of("plan 5 flown with the payload: 0.3 m off", False, True) == "not delivered"


def test_a_payload_lost_by_the_ugv_is_handled_only_where_the_drone_never_touched_it():
    def summary(outcome, lost=None, contacts=(), landed=True):
        return SimpleNamespace(outcome=outcome, payload_left_trailer_s=lost, contacts=contacts,
                               landed=landed)  # fmt: skip

    fell = "the payload fell off the trailer at 11.00 s, before the grasp: nothing to grasp"
    touch = {"on_payload": True, "first_s": 10.5}
    assert cause_of(fell, False, False) == "payload off the UGV"
    assert handled_by_station(summary("refused before take-off: no plan"))
    assert handled_by_station(summary(fell, 11.0))
    assert handled_by_station(summary(fell, 11.0, ({"on_payload": True, "first_s": 12.0},)))
    assert not handled_by_station(summary(fell, 11.0, (touch,)))  # the drone knocked it
    assert not handled_by_station(summary(fell, 11.0, None))  # no world: cannot tell
    assert not handled_by_station(summary(fell, 11.0, landed=False))
    assert not handled_by_station(summary("plan 3 ended without a grasp"))


def test_the_replay_command_carries_every_knob(tmp_path):
    spec = campaign_from_document(
        document(
            sample={
                "faults.radio_loss": {"uniform": [0.0, 0.1]},
                "faults.radio_bit_errors": {"uniform": [1e-4, 1e-3]},
                "truth.friction_scale": {"uniform": [0.5, 2.0]},
                "truth.ugv_speed_scale": {"uniform": [0.95, 1.05]},
            }
        )
    )
    run = spec.expand()[0]
    command = replay_command(run, tmp_path / "m.toml", tmp_path / "l.mcap")
    assert f"--radio-loss {run.run.radio_loss!r}" in command
    assert f"--radio-bit-errors {run.run.radio_bit_errors!r}" in command
    assert f"--truth-friction-scale {run.run.friction_scale!r}" in command
    assert f"--truth-ugv-speed-scale {run.run.ugv_speed_scale!r}" in command
    assert "--lockstep --seed 0" in command


def test_the_shipped_campaigns_expand():
    shipped = sorted((files("groundstation") / "scenarios" / "campaigns").iterdir())
    assert len(shipped) >= 3
    for path in shipped:
        runs = load_campaign(Path(str(path))).expand()
        assert runs, path.name
    paired = load_campaign(Path(str(shipped[0].parent / "guidance_paired.toml"))).expand()
    off = [r for r in paired if r.run.guidance_window_s == 0.0]
    on = [r for r in paired if r.run.guidance_window_s > 0.0]
    assert len(off) == len(on) == 24
    assert [r.seed for r in off] == [r.seed for r in on]  # the same missions, paired


def test_the_local_pool_and_ray_give_the_same_rows(tmp_path):
    """Two seeded runs of the default mission on the local pool and on a local Ray instance
    (lockstep: the executor changes nothing but the wall-clock time)."""
    spec = seeds_campaign("rough_terrain", 2, first_seed=11)
    runs = spec.expand()
    local, local_wall = execute(runs, tmp_path / "local", executor="local", workers=2)
    ray_rows, _ = execute(runs, tmp_path / "ray", executor="ray", workers=2)
    assert [same_run(r) for r in local] == [same_run(r) for r in ray_rows]
    assert [r.run for r in local] == [0, 1]
    for row in local:
        assert row.cause != "error", row.outcome
        assert row.speedup_over_real_time > 0
        assert (tmp_path / "local" / "missions" / f"run_{row.run:05d}.toml").exists()
    print("\n" + rate_line(f"rough terrain, seeds 11-12, {local_wall:.0f} s", local))
    assert json.loads(local[0].values) == {}
