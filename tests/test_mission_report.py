"""The mission summary: what it tells a person and what its JSON holds."""

import json
from pathlib import Path
from types import SimpleNamespace

from mission_fixtures import fly_a_replan_and_its_tail

from groundstation.mission.report import (
    SIM_LAG_WARNING_S,
    MissionSummary,
    StageTiming,
    summarize,
)


def summary(**changes) -> MissionSummary:
    fields = dict(
        outcome="done",
        grasped=True,
        grasp_time_s=7.5,
        hook_error_at_grasp_m=0.004,
        delivered=True,
        delivery_error_m=0.01,
        timings={"plan": StageTiming.of([0.5, 0.7])},
        replans=2,
        replans_flown=1,
        max_replan_s=0.8,
        transitions=(),
        log_path=Path("flight.mcap"),
        log_dropped=0,
        faults={"radio_loss": 0.0},
    )
    return MissionSummary(**{**fields, **changes})


def test_a_world_that_fell_behind_real_time_is_a_warning_in_the_report_and_the_json():
    behind = summary(sim_world_lag_s=0.42)
    assert "WARNING: the world fell up to 0.42 s behind real time" in behind.report()
    assert json.loads(behind.to_json())["sim_world_lag_s"] == 0.42
    kept = summary(sim_world_lag_s=SIM_LAG_WARNING_S / 2)
    assert "the world kept real time (worst lag 25 ms)" in kept.report()
    assert "WARNING" not in kept.report()


def test_on_hardware_the_report_says_nothing_about_a_simulation():
    hardware = summary()
    assert "simulation" not in hardware.report()
    assert json.loads(hardware.to_json())["sim_world_lag_s"] is None


def test_the_summary_counts_transition_and_plan_switch_times_from_the_station_start():
    machine, replan_at, tail_at = fly_a_replan_and_its_tail()
    station = SimpleNamespace(
        machine=machine, outcomes={}, uploads=[], pose_latency=[], t0=2.0, first_start=None,
        delivery_error=None, shift_reactions=[], hook_error_at_grasp=None, miss_at_grasp=None,
        planned_grasp_at=None, options=SimpleNamespace(log_path=Path("flight.mcap")),
        log=SimpleNamespace(dropped={}),
    )  # fmt: skip
    transitions = summarize(station, {}).transitions
    assert [t.time for t in transitions] == [t.time - 2.0 for t in machine.transitions]
    switches = [t.switch for t in transitions if t.switch is not None]
    assert [(s.kind, s.at) for s in switches[1:]] == [
        ("replan", replan_at - 2.0),
        ("tail", tail_at - 2.0),
    ]


def test_the_report_ends_with_the_paths_of_the_log_the_world_log_and_the_figure():
    simulated = summary(world_log_path=Path("flight.world.mcap"), figure_path=Path("flight.png"))
    assert simulated.report().splitlines()[-3:] == [
        "log          flight.mcap",
        "world log    flight.world.mcap",
        "figure       flight.png",
    ]
    assert json.loads(simulated.to_json())["world_log"] == "flight.world.mcap"
    hardware = summary()
    assert "world log" not in hardware.report()
    assert json.loads(hardware.to_json())["world_log"] is None
