"""Mission files: the shipped scenarios, defaults, every kind of refusal, all faults at once
with their lines, angles in degrees, plausibility warnings, and property tests."""

import logging
import math
import pickle
import re
import tomllib
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import get_type_hints

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.config.mission_file import (
    ArenaSpec,
    ControllerSpec,
    DroneStartSpec,
    Fault,
    GraspSpec,
    Mission,
    MissionError,
    PathKind,
    PayloadSpec,
    PlannerSpec,
    TargetSpec,
    TerrainKind,
    TerrainSpec,
    UgvSpec,
    default_mission,
    load_mission,
    mission_from_document,
    mission_to_toml,
    parse_mission,
    shipped_missions,
)
from groundstation.errors import ConfigError

MINIMAL = """\
format_version = 1
name = "minimal"

[ugv]
speed_m_s = 0.6

[grasp]
window_s = [5.5, 8.5]
duration_s = 14.5
zeta = 1.0

[target]
position_m = [1.2, 0.6, 0.25]
yaw_rad = 1.5

[payload]
mass_kg = 0.1

[drone_start]
position_m = [1.0, 1.0, 1.1]
"""


def edited(*replacements: tuple[str, str]) -> str:
    """MINIMAL with each (old, new) replaced once; fails loudly if ``old`` is not there."""
    text = MINIMAL
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


# ---------------------------------------------------------------------------------------
# Shipped missions carry the paper's numbers.
# ---------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------
# Defaults and round trips.
# ---------------------------------------------------------------------------------------


def test_minimal_file_gets_the_documented_defaults() -> None:
    built = Mission(
        name="minimal",
        ugv=UgvSpec(speed_m_s=0.6),
        grasp=GraspSpec(window_s=(5.5, 8.5), duration_s=14.5, zeta=1.0),
        target=TargetSpec(position_m=(1.2, 0.6, 0.25), yaw_rad=1.5),
        payload=PayloadSpec(mass_kg=0.1),
        drone_start=DroneStartSpec(position_m=(1.0, 1.0, 1.1)),
    )
    parsed = parse_mission(MINIMAL)
    assert parsed == built
    assert parsed.description == ""
    assert parsed.terrain == TerrainSpec() and parsed.terrain.kind is TerrainKind.FLAT
    assert parsed.arena == ArenaSpec(min_m=(-2.5, -2.5, 0.05), max_m=(2.5, 2.5, 2.2))
    assert parsed.ugv.path is PathKind.PAPERCLIP and parsed.ugv.path_points_m == ()
    assert parsed.ugv.start_arc_length_m == parsed.ugv.payload_yaw_on_trailer_rad == 0.0
    assert parsed.drone_start.yaw_rad == 0.0
    assert parse_mission(mission_to_toml(parsed)) == parsed


def test_path_given_as_points() -> None:
    square = "path_points_m = [[-1, -1], [1, -1], [1, 1], [-1, 1]]\n"
    mission = parse_mission(edited(("speed_m_s = 0.6\n", "speed_m_s = 0.6\n" + square)))
    assert mission.ugv.path is PathKind.POINTS
    assert mission.ugv.path_points_m == ((-1, -1), (1, -1), (1, 1), (-1, 1))
    assert parse_mission(mission_to_toml(mission)) == mission


def test_values_are_stored_as_floats_and_tuples() -> None:
    mission = parse_mission(edited(("[1.0, 1.0, 1.1]", "[1, 1, 2]")))
    assert mission.drone_start.position_m == (1.0, 1.0, 2.0)
    assert all(type(v) is float for v in mission.drone_start.position_m)
    with pytest.raises(AttributeError):
        mission.name = "other"  # type: ignore[misc]


def test_summary_lines_are_aligned_and_carry_the_numbers() -> None:
    lines = default_mission().summary().splitlines()
    assert 5 <= len(lines) <= 12
    columns = {re.search(r"\S\s{2,}(?=\S)", line).end() for line in lines}  # type: ignore[union-attr]
    assert len(columns) == 1
    text = "\n".join(lines)
    for fragment in ("0.5 m/s", "7.5–10.5 s", "16.5 s", "0.1 kg", "6 parts", "(1, 1.13, 0.4) m"):
        assert fragment in text


# ---------------------------------------------------------------------------------------
# Every refusal names the file, the field and the kind of fault.
# ---------------------------------------------------------------------------------------

BAD_FILES = {
    "missing field": (
        edited(("zeta = 1.0\n", "")),
        r"grasp\.zeta: missing required field",
    ),
    "missing table": (
        edited(("[payload]\nmass_kg = 0.1\n", "")),
        r"payload: missing required table \[payload\]",
    ),
    "missing name": (edited(('name = "minimal"\n', "")), r": name: missing required field"),
    "unknown key": (
        edited(("window_s", "windw_s")),
        r"grasp\.windw_s: unknown key; did you mean 'window_s'\?; "
        r"valid keys of \[grasp\]: window_s, duration_s, zeta",
    ),
    "unknown table": (
        MINIMAL + "[controler]\nrate_hz = 500\n",
        r"controler: unknown key; did you mean 'controller'\?; valid keys of the top level: "
        r"format_version, name, ",
    ),
    "wrong type string": (
        edited(("speed_m_s = 0.6", 'speed_m_s = "fast"')),
        r"ugv\.speed_m_s: wrong type: expected a number, got string 'fast'",
    ),
    "wrong type boolean": (
        edited(("zeta = 1.0", "zeta = true")),
        r"grasp\.zeta: wrong type: expected a number, got boolean true",
    ),
    "wrong type integer": (
        MINIMAL + '[terrain]\nkind = "rough"\nparts = 6.5\n',
        r"terrain\.parts: wrong type: expected an integer, got number 6\.5",
    ),
    "wrong type table": (
        edited(
            ("[payload]\nmass_kg = 0.1\n", ""), ('name = "minimal"', 'name = "m"\npayload = 0.1')
        ),
        r"payload: wrong type: expected a table \[payload\], got number 0\.1",
    ),
    "wrong type vector": (
        edited(("position_m = [1.2, 0.6, 0.25]", "position_m = 1.2")),
        r"target\.position_m: wrong type: expected an array of 3 numbers, got number 1\.2",
    ),
    "yaw in degrees": (
        edited(("yaw_rad = 1.5", "yaw_rad = 90")),
        r"target\.yaw_rad: out of range: 90 is outside .*; degrees\? 90° is 1\.5708 rad",
    ),
    "speed in km/h": (
        edited(("speed_m_s = 0.6", "speed_m_s = 20")),
        r"ugv\.speed_m_s: out of range: 20 is outside \(0, 3\] m/s; km/h\? 20 km/h is 5\.556",
    ),
    "mass in grams": (
        edited(("mass_kg = 0.1", "mass_kg = 100")),
        r"payload\.mass_kg: out of range: 100 is outside \(0, 0\.5\] kg; g\? 100 g is 0\.1 kg",
    ),
    "zero speed": (
        edited(("speed_m_s = 0.6", "speed_m_s = 0")),
        r"ugv\.speed_m_s: out of range: 0 is outside \(0, 3\] m/s$",
    ),
    "not finite": (
        edited(("speed_m_s = 0.6", "speed_m_s = nan")),
        r"ugv\.speed_m_s: out of range: must be finite, got nan",
    ),
    "window past duration": (
        edited(("duration_s = 14.5", "duration_s = 8.0")),
        r"grasp\.window_s: window \[5\.5, 8\.5\] s is not inside \(0, duration_s\) = \(0, 8\) s",
    ),
    "window ends at duration": (
        edited(("duration_s = 14.5", "duration_s = 8.5")),
        r"grasp\.window_s: window \[5\.5, 8\.5\] s is not inside \(0, duration_s\)",
    ),
    "window from zero": (
        edited(("[5.5, 8.5]", "[0, 8.5]")),
        r"grasp\.window_s: window \[0, 8\.5\] s is not inside \(0, duration_s\)",
    ),
    "window reversed": (
        edited(("[5.5, 8.5]", "[8.5, 5.5]")),
        r"grasp\.window_s: reversed: start 8\.5 s is after end 5\.5 s",
    ),
    "window length": (
        edited(("[5.5, 8.5]", "[5.5]")),
        r"grasp\.window_s: wrong length: expected 2 numbers, got 1",
    ),
    "wrong version": (
        edited(("format_version = 1", "format_version = 2")),
        r"format_version: unsupported format_version 2; this ground station reads versions: 1",
    ),
    "missing version": (
        edited(("format_version = 1\n", "")),
        r"format_version: missing required field; start the file with format_version = 1",
    ),
    "version as string": (
        edited(("format_version = 1", 'format_version = "1"')),
        r"format_version: wrong type: expected an integer, got string '1'",
    ),
    "bad TOML syntax": (
        edited(("zeta = 1.0", "zeta = ")),
        r": line 10: TOML syntax error: Invalid value \(column 8\)$",
    ),
    "duplicate key": (
        edited(("zeta = 1.0", "zeta = 1.0\nzeta = 2.0")),
        r": line 11: grasp\.zeta: duplicate key zeta \(first at line 10\)$",
    ),
    "duplicate table": (
        MINIMAL + "[ugv]\nspeed_m_s = 0.6\n",
        r": line 21: ugv: duplicate table \[ugv\] \(first at line 4\)$",
    ),
    "weight length": (
        MINIMAL + "[planner]\nstate_weights = [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n",
        r"planner\.state_weights: wrong length: expected 16 numbers, got 15",
    ),
    "negative weight": (
        MINIMAL + "[planner]\ninput_weights = [20, -20, 20, 20]\n",
        r"planner\.input_weights\[1\]: out of range: weight must be non-negative, got -20",
    ),
    "zero LQR input weight": (
        MINIMAL + "[controller]\ninput_weights = [5, 0, 40, 40]\n",
        r"controller\.input_weights\[1\]: out of range: weight must be positive, got 0",
    ),
    "start outside arena": (
        edited(("position_m = [1.0, 1.0, 1.1]", "position_m = [1.0, 1.0, 5.0]")),
        r"drone_start\.position_m: out of range: \(1, 1, 5\) m lies outside the arena: "
        r"z = 5 m is not in \[0\.05, 2\.2\] m$",
    ),
    "start in millimetres": (
        edited(("position_m = [1.0, 1.0, 1.1]", "position_m = [1000, 1000, 1100]")),
        r"drone_start\.position_m: out of range: .*; millimetres\?",
    ),
    "target outside arena": (
        MINIMAL + "[arena]\nmin_m = [0, 0, 0.3]\nmax_m = [2, 2, 2]\n",
        r"target\.position_m: out of range: \(1\.2, 0\.6, 0\.25\) m lies outside the arena",
    ),
    "arena inverted": (
        MINIMAL + "[arena]\nmin_m = [0, 0, 2]\nmax_m = [2, 2, 1]\n",
        r"arena\.max_m: out of range: on axis z max 1 m is not above min 2 m",
    ),
    "unknown terrain kind": (
        MINIMAL + '[terrain]\nkind = "bumpy"\n',
        r"terrain\.kind: unknown value 'bumpy'; valid values: \"flat\", \"rough\"",
    ),
    "rough key on flat terrain": (
        MINIMAL + "[terrain]\nparts = 6\n",
        r'terrain\.parts: only used with kind = "rough", but kind is "flat"',
    ),
    "terrain heights in cm": (
        MINIMAL + '[terrain]\nkind = "rough"\nheight_range_m = [0, 12]\n',
        r"terrain\.height_range_m\[1\]: out of range: .*; cm\? 12 cm is 0\.12 m",
    ),
    "step in ms": (
        MINIMAL + "[planner]\nstep_s = 50\n",
        r"planner\.step_s: out of range: 50 is outside \(0, 1\] s; ms\? 50 ms is 0\.05 s",
    ),
    "step longer than phase": (
        edited(("duration_s = 14.5", "duration_s = 9.0")) + "[planner]\nstep_s = 0.6\n",
        r"planner\.step_s: out of range: the step 0\.6 s must fit .* duration_s \(0\.5 s\)",
    ),
    "too few path points": (
        edited(("speed_m_s = 0.6", "speed_m_s = 0.6\npath_points_m = [[0, 0], [1, 0], [1, 1]]")),
        r"ugv\.path_points_m: wrong length: a closed path needs at least 4 points, got 3",
    ),
    "path closed twice": (
        edited(("speed_m_s = 0.6", "speed_m_s = 0.6\npath_points_m = [[0,0],[1,0],[1,1],[0,0]]")),
        r"ugv\.path_points_m: zero-length segment: the path closes by itself",
    ),
    "path and paperclip": (
        edited(
            ("speed_m_s = 0.6", 'speed_m_s = 0.6\npath = "paperclip"\n'),
            ("\n[grasp]", "path_points_m = [[0, 0], [1, 0], [1, 1], [0, 1]]\n\n[grasp]"),
        ),
        r'ugv\.path_points_m: conflicts with path = "paperclip"',
    ),
    "path point outside arena": (
        edited(("speed_m_s = 0.6", "speed_m_s = 0.6\npath_points_m = [[0,0],[9,0],[1,1],[0,1]]")),
        r"ugv\.path_points_m\[1\]: out of range: \(9, 0\) m lies outside the arena",
    ),
}


@pytest.mark.parametrize(("text", "message"), BAD_FILES.values(), ids=BAD_FILES.keys())
def test_bad_file_gives_its_specific_error(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as caught:
        parse_mission(text, source="case.toml")
    assert str(caught.value).startswith("case.toml: ")
    assert isinstance(caught.value, ValueError)


def test_missing_file_is_named(tmp_path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: mission file not found$"):
        load_mission(path)
    with pytest.raises(ConfigError, match="is a directory"):
        load_mission(tmp_path)


def test_errors_in_a_file_name_the_file(tmp_path) -> None:
    path = tmp_path / "typo.toml"
    path.write_text(edited(("zeta", "zta")), encoding="utf-8")
    with pytest.raises(ConfigError) as caught:
        load_mission(str(path))
    assert str(caught.value).splitlines() == [
        f"{path}: line 7: grasp.zeta: missing required field",
        f"{path}: line 10: grasp.zta: unknown key; did you mean 'zeta'?; valid keys of [grasp]: "
        "window_s, duration_s, zeta, approach",
    ]
    path.write_bytes(b'format_version = 1\nname = "\xff"\n')
    with pytest.raises(ConfigError, match=r": line 2: TOML syntax error: not UTF-8"):
        load_mission(path)


def test_dataclasses_built_in_python_are_checked_too() -> None:
    with pytest.raises(ConfigError, match=r"^grasp\.window_s: reversed"):
        GraspSpec(window_s=(3.0, 2.0), duration_s=5.0, zeta=1.0)
    with pytest.raises(ConfigError, match=r"^ugv\.path: unknown value 'oval'"):
        UgvSpec(speed_m_s=0.5, path="oval")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^name: out of range: must not be empty"):
        Mission(
            name=" ",
            ugv=UgvSpec(speed_m_s=0.5),
            grasp=GraspSpec(window_s=(1.0, 2.0), duration_s=5.0, zeta=1.0),
            target=TargetSpec(position_m=(0.0, 0.0, 0.5), yaw_rad=0.0),
            payload=PayloadSpec(mass_kg=0.1),
            drone_start=DroneStartSpec(position_m=(0.0, 0.0, 1.0)),
        )


# ---------------------------------------------------------------------------------------
# All faults at once, each with its line.
# ---------------------------------------------------------------------------------------


def faults_of(text: str) -> list[tuple[int | None, str]]:
    """(line, path) of every fault of ``text``; fails unless it is refused."""
    with pytest.raises(MissionError) as caught:
        parse_mission(text, source="case.toml")
    return [(item.line, item.path) for item in caught.value.faults]


def test_three_faults_are_reported_at_once_with_their_lines() -> None:
    text = edited(
        ("speed_m_s = 0.6", "speed_m_s = 5"),
        ("zeta = 1.0", "zeta = true"),
        ("mass_kg = 0.1", "mass_kg = 100"),
    )
    with pytest.raises(ConfigError) as caught:
        parse_mission(text, source="case.toml")
    assert str(caught.value).splitlines() == [
        "case.toml: line 5: ugv.speed_m_s: out of range: 5 is outside (0, 3] m/s; "
        "km/h? 5 km/h is 1.389 m/s",
        "case.toml: line 10: grasp.zeta: wrong type: expected a number, got boolean true",
        "case.toml: line 17: payload.mass_kg: out of range: 100 is outside (0, 0.5] kg; "
        "g? 100 g is 0.1 kg",
    ]
    assert [item[:2] for item in caught.value.faults] == [
        (5, "ugv.speed_m_s"),
        (10, "grasp.zeta"),
        (17, "payload.mass_kg"),
    ]
    assert all(isinstance(item, Fault) for item in caught.value.faults)


def test_every_fault_of_one_table_is_reported() -> None:
    text = MINIMAL + "[planner]\nstep_s = 50\ninput_weights = [20, -20, 20, 20]\ndelay = 3\n"
    assert faults_of(text) == [
        (22, "planner.step_s"),
        (23, "planner.input_weights[1]"),
        (24, "planner.delay"),
    ]
    with pytest.raises(ConfigError) as caught:
        UgvSpec(speed_m_s=0.0, start_arc_length_m=-1.0)
    assert str(caught.value).splitlines() == [
        "ugv.speed_m_s: out of range: 0 is outside (0, 3] m/s",
        "ugv.start_arc_length_m: out of range: -1 is outside [0, 10000] m",
    ]


def test_a_missing_table_has_no_line_and_comes_last() -> None:
    text = edited(("[payload]\nmass_kg = 0.1\n", ""), ("zeta = 1.0", "zeta = -1"))
    assert faults_of(text) == [(10, "grasp.zeta"), (None, "payload")]


def test_lines_step_over_values_on_several_lines() -> None:
    description = 'description = """\n[ugv]\nspeed_m_s = 0.6\n"""'  # lines 3 to 6
    points = "path_points_m = [\n  [0, 0],\n  [1, 0],\n]\nstart_arc_length_m = -1\n"
    text = edited(
        ('name = "minimal"', f'name = "minimal"\n{description}'), ("zeta = 1.0", "zeta = 0")
    )
    assert faults_of(text.replace("speed_m_s = 0.6\n\n", f"{points}\n", 1)) == [
        (8, "ugv.speed_m_s"),
        (18, "grasp.zeta"),
    ]
    assert faults_of(text.replace("speed_m_s = 0.6\n\n", f"speed_m_s = 0.6\n{points}\n", 1)) == [
        (10, "ugv.path_points_m"),
        (14, "ugv.start_arc_length_m"),
        (19, "grasp.zeta"),
    ]


def test_a_duplicate_key_is_named_and_the_rest_still_checked() -> None:
    text = edited(("zeta = 1.0", "zeta = 1.0\nzeta = 2.0"), ("mass_kg = 0.1", "mass_kg = 900"))
    with pytest.raises(ConfigError) as caught:
        parse_mission(text, source="case.toml")
    message = str(caught.value)
    assert "Cannot overwrite" not in message
    assert message.splitlines()[0] == (
        "case.toml: line 11: grasp.zeta: duplicate key zeta (first at line 10)"
    )
    assert [item[:2] for item in caught.value.faults] == [
        (11, "grasp.zeta"),
        (18, "payload.mass_kg"),
    ]


MISPLACED = {
    "above its table": (
        edited(("[ugv]\nspeed_m_s = 0.6\n", "speed_m_s = 0.6\n[ugv]\n")),
        "line 4: speed_m_s: unknown key; speed_m_s belongs in [ugv]",
    ),
    "in another table": (
        edited(("speed_m_s = 0.6\n", ""), ("mass_kg = 0.1", "mass_kg = 0.1\nspeed_m_s = 0.6")),
        "line 17: payload.speed_m_s: unknown key; speed_m_s belongs in [ugv]",
    ),
    "top-level key in a table": (
        edited(('name = "minimal"\n', ""), ("mass_kg = 0.1", 'mass_kg = 0.1\nname = "minimal"')),
        "line 17: payload.name: unknown key; name belongs at the top level, above the first table",
    ),
    "key of two tables": (
        edited(("mass_kg = 0.1", "mass_kg = 0.1\nyaw_deg = 90")),
        "line 18: payload.yaw_deg: unknown key; yaw_deg belongs in [target] or [drone_start]",
    ),
}


def test_zeta_may_be_a_speed_schedule() -> None:
    mission = parse_mission(edited(("zeta = 1.0", "zeta = [[0.75, 1.0], [0.85, 1.4]]")))
    assert mission.grasp.zeta == ((0.75, 1.0), (0.85, 1.4))
    assert parse_mission(mission_to_toml(mission)) == mission


@pytest.mark.parametrize(
    ("value", "fault"),
    [
        ("[[0.75, 1.0]]", r"grasp\.zeta: wrong length: expected a number or 2\+ rows"),
        ("[[0.85, 1.0], [0.75, 1.4]]", r"grasp\.zeta: out of order: row speeds"),
        ("[[0.75, 1.0], [0.85, 0]]", r"grasp\.zeta\[1\]\[1\]: out of range: 0 is outside"),
        ("[[0.75], [0.85, 1.4]]", r"grasp\.zeta\[0\]: wrong length: expected 2 numbers"),
    ],
)
def test_a_bad_zeta_schedule_is_refused(value: str, fault: str) -> None:
    with pytest.raises(MissionError, match=fault):
        parse_mission(edited(("zeta = 1.0", f"zeta = {value}")))


@pytest.mark.parametrize(("text", "fault"), MISPLACED.values(), ids=MISPLACED.keys())
def test_a_misplaced_key_says_where_it_belongs(text: str, fault: str) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_mission(text, source="case.toml")
    assert f"case.toml: {fault}" in str(caught.value).splitlines()


def test_mission_error_survives_pickling() -> None:
    with pytest.raises(MissionError) as caught:
        parse_mission(edited(("zeta = 1.0", "zeta = 0")), source="case.toml")
    copy = pickle.loads(pickle.dumps(caught.value))
    assert (copy.faults, copy.source, str(copy)) == (
        caught.value.faults,
        "case.toml",
        str(caught.value),
    )


# ---------------------------------------------------------------------------------------
# Angles in degrees.
# ---------------------------------------------------------------------------------------


def test_angles_in_degrees_are_converted_to_radians() -> None:
    start = "position_m = [1.0, 1.0, 1.1]"
    in_degrees = edited(
        ("yaw_rad = 1.5", "yaw_deg = 135"),
        (start, f"{start}\nyaw_deg = -90"),
        ("speed_m_s = 0.6", "speed_m_s = 0.6\npayload_yaw_on_trailer_deg = 45"),
    )
    in_radians = edited(
        ("yaw_rad = 1.5", f"yaw_rad = {3 * math.pi / 4!r}"),
        (start, f"{start}\nyaw_rad = {-math.pi / 2!r}"),
        ("speed_m_s = 0.6", f"speed_m_s = 0.6\npayload_yaw_on_trailer_rad = {math.pi / 4!r}"),
    )
    mission = parse_mission(in_degrees)
    assert mission == parse_mission(in_radians)
    assert mission.target.yaw_rad == 3 * math.pi / 4
    assert parse_mission(mission_to_toml(mission)) == mission


def test_yaw_in_radians_and_degrees_both_is_refused() -> None:
    text = edited(("yaw_rad = 1.5", "yaw_rad = 1.5\nyaw_deg = 90"))
    with pytest.raises(ConfigError) as caught:
        parse_mission(text, source="case.toml")
    assert (
        str(caught.value) == "case.toml: line 15: target.yaw_deg: give yaw_rad or yaw_deg, not both"
    )


def test_yaw_in_degrees_is_checked_in_degrees() -> None:
    with pytest.raises(ConfigError) as caught:
        parse_mission(edited(("yaw_rad = 1.5", "yaw_deg = 400")), source="case.toml")
    assert str(caught.value) == (
        "case.toml: line 14: target.yaw_deg: out of range: 400 is outside [-360, 360] °"
    )


def test_a_document_may_give_degrees_and_its_faults_have_no_line() -> None:
    document = tomllib.loads(mission_to_toml(default_mission()))
    document["target"] = {"position_m": [1.0, 1.13, 0.4], "yaw_deg": 180}
    assert mission_from_document(document).target.yaw_rad == math.pi
    document["grasp"]["zeta"] = 0
    with pytest.raises(ConfigError) as caught:
        mission_from_document(document)
    assert str(caught.value) == "grasp.zeta: out of range: 0 is outside (0, inf] "


# ---------------------------------------------------------------------------------------
# Plausibility warnings: legal but unlikely values are logged, not refused.
# ---------------------------------------------------------------------------------------


def warnings_of(text: str, caplog: pytest.LogCaptureFixture) -> list[Fault]:
    """The warnings passed to ``warn``, after checking they were also logged as such."""
    caplog.clear()
    warnings: list[Fault] = []
    with caplog.at_level(logging.WARNING, logger="groundstation.config.mission_file"):
        parse_mission(text, source="case.toml", warn=warnings.append)
    assert [r.getMessage() for r in caplog.records] == [f"case.toml: {w}" for w in warnings]
    assert all(r.levelno == logging.WARNING for r in caplog.records)
    return warnings


@pytest.mark.parametrize("value", ["5", "-4.0", "6.0", "1"])
def test_a_yaw_that_looks_like_degrees_warns(value: str, caplog) -> None:
    value_rad = float(value)
    (warning,) = warnings_of(edited(("yaw_rad = 1.5", f"yaw_rad = {value}")), caplog)
    assert (warning.line, warning.path) == (14, "target.yaw_rad")
    assert warning.message.startswith(f"looks like degrees: {value_rad:g} rad is ")
    assert warning.message.endswith(f"write yaw_deg = {value_rad:g}")


@pytest.mark.parametrize("value", ["0", "0.0", "1.5", "3.0", "-3.0", "2.356194490192345"])
def test_a_yaw_in_radians_does_not_warn(value: str, caplog) -> None:
    assert warnings_of(edited(("yaw_rad = 1.5", f"yaw_rad = {value}")), caplog) == []


def test_a_degree_yaw_does_not_warn(caplog) -> None:
    assert warnings_of(edited(("yaw_rad = 1.5", "yaw_deg = 5")), caplog) == []


def test_unlikely_speed_and_mass_warn(caplog) -> None:
    text = edited(("speed_m_s = 0.6", "speed_m_s = 1.5"), ("mass_kg = 0.1", "mass_kg = 0.3"))
    assert warnings_of(text, caplog) == [
        Fault(5, "ugv.speed_m_s", "faster than the twin is validated for: 1.5 m/s is above 1 m/s"),
        Fault(17, "payload.mass_kg", "unlikely payload mass: 0.3 kg is outside 0.05–0.2 kg"),
    ]
    light = edited(("speed_m_s = 0.6", "speed_m_s = 1.0"), ("mass_kg = 0.1", "mass_kg = 0.01"))
    assert [w.path for w in warnings_of(light, caplog)] == ["payload.mass_kg"]


@pytest.mark.parametrize("name", ["rough_terrain", "flight_1", "flight_2", "flight_3"])
def test_shipped_missions_load_without_warnings(name: str, caplog) -> None:
    warnings: list[Fault] = []
    with caplog.at_level(logging.DEBUG, logger="groundstation.config.mission_file"):
        load_mission(shipped_missions()[name], warn=warnings.append)
    assert warnings == []
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []


def test_the_reference_documents_every_table_and_key() -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "mission_file.md").read_text()
    parts = re.findall(r"^## (.*?)\n(.*?)(?=^## |\Z)", text, re.MULTILINE | re.DOTALL)
    sections = dict(parts)
    tables = {name: cls for name, cls in get_type_hints(Mission).items() if is_dataclass(cls)}
    assert {f"`[{name}]`" for name in tables} <= {title.partition(":")[0] for title in sections}
    for name, cls in tables.items():
        (body,) = [body for title, body in parts if title.startswith(f"`[{name}]`")]
        for f in fields(cls):
            assert f"| `{f.name}`" in body, f"{name}.{f.name}"
    top = sections["Top level"]
    assert all(f"| `{key}`" in top for key in ("format_version", "name", "description"))


# ---------------------------------------------------------------------------------------
# Property tests.
# ---------------------------------------------------------------------------------------


def _assert_mission_or_config_error(text: str) -> None:
    """Any other exception escapes and fails the test; a refusal names the source."""
    try:
        result = parse_mission(text, source="fuzz")
    except ConfigError as exc:
        assert str(exc).startswith("fuzz: ")
    else:
        assert isinstance(result, Mission)


@settings(max_examples=300, deadline=None)
@given(st.text())
def test_any_text_gives_a_mission_or_a_config_error(text: str) -> None:
    _assert_mission_or_config_error(text)


_ODD_VALUES = st.one_of(
    st.sampled_from(
        [
            '"x"',
            "true",
            "[]",
            "[[]]",
            "{}",
            "nan",
            "-inf",
            "1e400",
            "-0.0",
            "[1, 2]",
            "[[1, 2]]",
            "1979-05-27",
            "07:32:00",
            "99999999999999999999",
            "{a = 1}",
            '[1, "a"]',
            "0x10",
        ]
    ),
    st.integers().map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
)
_LINES = MINIMAL.splitlines()


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(_LINES) - 1), _ODD_VALUES), min_size=1, max_size=3))
def test_mutated_missions_give_a_mission_or_a_config_error(edits: list) -> None:
    lines = list(_LINES)
    for index, value in edits:
        key, sep, _ = lines[index].partition(" = ")
        lines[index] = f"{key} = {value}" if sep else f"{lines[index]}\nextra = {value}"
    _assert_mission_or_config_error("\n".join(lines))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, len(_LINES) - 1), st.integers(0, len(_LINES))), max_size=4)
)
def test_repeated_lines_give_faults_on_lines_of_the_text(copies: list) -> None:
    """Lines copied elsewhere (keys and headers given twice, keys in other tables): every
    fault found names a line of the text, or none."""
    lines = list(_LINES)
    for source, target in copies:
        lines.insert(target, lines[source])
    try:
        parse_mission("\n".join(lines), source="fuzz")
    except MissionError as exc:
        assert all(f.line is None or 1 <= f.line <= len(lines) for f in exc.faults)
        assert str(exc).startswith("fuzz: ")


def _finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _position() -> st.SearchStrategy[tuple]:
    return st.tuples(_finite(-2.5, 2.5), _finite(-2.5, 2.5), _finite(0.05, 2.2))


_YAW = _finite(-2 * math.pi, 2 * math.pi)


@st.composite
def missions(draw: st.DrawFn) -> Mission:
    duration = draw(_finite(1.0, 120.0))
    lo = draw(_finite(0.05, duration - 0.06))
    hi = draw(_finite(lo, duration - 0.06))  # the planner step 0.05 s must fit after
    heights = sorted(draw(st.tuples(_finite(0.0, 0.5), _finite(0.0, 0.5))))
    points = draw(
        st.one_of(
            st.just(()),
            st.lists(
                st.tuples(_finite(-2.5, 2.5), _finite(-2.5, 2.5)),
                min_size=4,
                max_size=8,
                unique=True,
            ).map(tuple),
        )
    )
    rough = st.builds(
        TerrainSpec,
        kind=st.just(TerrainKind.ROUGH),
        parts=st.integers(1, 100),
        height_range_m=st.just(tuple(heights)),
        grid_spacing_m=_finite(0.01, 5.0),
        min_reveal_interval_s=_finite(0.0, 60.0),
        seed=st.integers(0, 2**63 - 1),
    )
    weights = st.lists(_finite(0.0, 100.0), min_size=16, max_size=16).map(tuple)
    return Mission(
        name=draw(st.text(min_size=1).filter(str.strip)),
        description=draw(st.text()),
        ugv=UgvSpec(
            speed_m_s=draw(_finite(1e-3, 3.0)),
            path=PathKind.POINTS if points else PathKind.PAPERCLIP,
            path_points_m=points,
            start_arc_length_m=draw(_finite(0.0, 100.0)),
            payload_yaw_on_trailer_rad=draw(_YAW),
        ),
        terrain=draw(st.one_of(st.just(TerrainSpec()), rough)),
        grasp=GraspSpec(window_s=(lo, hi), duration_s=duration, zeta=draw(_finite(1e-3, 10.0))),
        target=TargetSpec(position_m=draw(_position()), yaw_rad=draw(_YAW)),
        payload=PayloadSpec(mass_kg=draw(_finite(1e-3, 0.5))),
        drone_start=DroneStartSpec(position_m=draw(_position()), yaw_rad=draw(_YAW)),
        planner=PlannerSpec(state_weights=draw(weights), delay_steps=draw(st.integers(0, 50))),
        controller=ControllerSpec(
            terminal_weights=draw(weights),
            input_weights=tuple(draw(st.lists(_finite(1e-3, 100), min_size=4, max_size=4))),
        ),
    )


@settings(max_examples=150, deadline=None)
@given(missions())
def test_write_then_read_is_the_identity(mission: Mission) -> None:
    assert parse_mission(mission_to_toml(mission)) == mission
