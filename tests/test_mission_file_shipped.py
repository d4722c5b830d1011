"""Mission files: the shipped scenarios carry the paper's numbers and load without warnings;
the paper's weights are the defaults."""

import logging
import math

import pytest

from groundstation.config.mission_file import (
    ControllerSpec,
    DroneStartSpec,
    Fault,
    PathKind,
    PlannerSpec,
    TargetSpec,
    TerrainKind,
    TerrainSpec,
    default_mission,
    load_mission,
    mission_to_toml,
    parse_mission,
    shipped_missions,
)


def test_shipped_missions_are_the_papers_four() -> None:
    assert set(shipped_missions()) == {"rough_terrain", "flight_1", "flight_2", "flight_3"}


@pytest.mark.parametrize("name", ["rough_terrain", "flight_1", "flight_2", "flight_3"])
def test_every_shipped_mission_loads_and_round_trips(name: str) -> None:
    mission = load_mission(shipped_missions()[name])
    assert mission.name == name
    assert mission.description
    assert parse_mission(mission_to_toml(mission)) == mission
    assert mission.planner == PlannerSpec()
    assert mission.controller == ControllerSpec()
    assert mission.ugv.path is PathKind.PAPERCLIP
    assert mission.grasp.zeta == 1.0
    assert mission.payload.mass_kg == 0.1


def test_rough_terrain_is_paper_section_vi_b() -> None:
    mission = default_mission()
    assert mission == load_mission(shipped_missions()["rough_terrain"])
    assert mission.ugv.speed_m_s == 0.5
    assert mission.grasp.window_s == (7.5, 10.5)
    assert mission.grasp.duration_s == 16.5
    assert mission.terrain == TerrainSpec(
        kind=TerrainKind.ROUGH,
        parts=6,
        height_range_m=(0.0, 0.12),
        grid_spacing_m=0.25,
        min_reveal_interval_s=1.4,
        seed=0,
    )
    assert mission.drone_start == DroneStartSpec(position_m=(1.0, 1.0, 1.1), yaw_rad=0.0)
    assert mission.target == TargetSpec(position_m=(1.0, 1.13, 0.4), yaw_rad=0.0)


@pytest.mark.parametrize(
    ("name", "speed", "window", "duration", "start", "payload_yaw_deg"),
    [
        ("flight_1", 0.6, (5.5, 8.5), 14.5, (1.0, 1.0, 1.1), 135.0),
        ("flight_2", 0.8, (4.5, 7.5), 13.5, (1.0, 0.0, 1.1), 45.0),
        ("flight_3", 0.8, (4.2, 7.2), 13.2, (-0.5, -1.5, 1.1), 0.0),
    ],
)
def test_flight_scenarios_are_paper_section_vi_c(
    name: str, speed: float, window: tuple, duration: float, start: tuple, payload_yaw_deg: float
) -> None:
    mission = load_mission(shipped_missions()[name])
    assert mission.ugv.speed_m_s == speed
    assert mission.grasp.window_s == window
    assert mission.grasp.duration_s == duration
    assert mission.drone_start.position_m == start
    assert mission.drone_start.yaw_rad == 0.0
    assert math.isclose(mission.ugv.payload_yaw_on_trailer_rad, math.radians(payload_yaw_deg))
    assert mission.terrain.kind is TerrainKind.FLAT
    assert mission.target.position_m == (1.2, 0.6, 0.25)
    assert math.isclose(mission.target.yaw_rad, math.pi / 2)


def test_paper_weights_are_the_defaults() -> None:
    planner, controller = PlannerSpec(), ControllerSpec()
    assert (planner.step_s, planner.delay_steps, planner.slack_max) == (0.05, 10, 1e-3)
    assert planner.state_weights == (1, 1, 1, 0.1, 0.1, 0.1, 0, 0, 3, 0.5, 0.5, 0.5, 0, 0, 1, 1)
    assert planner.input_weights == (20, 20, 20, 20)
    paper_lqr = (10, 10, 10, 1, 1, 10, 0.1, 0.1, 0.1, 1, 1, 1, 0.1, 0.1, 0.1, 0.1)
    assert controller.state_weights == controller.terminal_weights == paper_lqr
    assert controller.input_weights == (5, 40, 40, 40)
    assert controller.rate_hz == 500


@pytest.mark.parametrize("name", ["rough_terrain", "flight_1", "flight_2", "flight_3"])
def test_shipped_missions_load_without_warnings(name: str, caplog) -> None:
    warnings: list[Fault] = []
    with caplog.at_level(logging.DEBUG, logger="groundstation.config.mission_file"):
        load_mission(shipped_missions()[name], warn=warnings.append)
    assert warnings == []
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []
