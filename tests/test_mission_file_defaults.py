"""Mission files: the documented defaults, round trips, stored types, the summary, zeta as a
speed schedule, and the reference in docs/ covering every table and key."""

import re
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import get_type_hints

import pytest
from mission_file_fixtures import MINIMAL, edited

from groundstation.config.mission_file import (
    ArenaSpec,
    DroneStartSpec,
    GraspSpec,
    Mission,
    MissionError,
    PathKind,
    PayloadSpec,
    TargetSpec,
    TerrainKind,
    TerrainSpec,
    UgvSpec,
    default_mission,
    mission_to_toml,
    parse_mission,
)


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
# Zeta may be a speed schedule.
# ---------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------
# The reference documents the file.
# ---------------------------------------------------------------------------------------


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
