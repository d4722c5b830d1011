"""Mission files: all faults at once, each with its line; misplaced keys say where they
belong; the error survives pickling."""

import pickle

import pytest
from mission_file_fixtures import MINIMAL, edited

from groundstation.config.mission_file import (
    Fault,
    GraspSpec,
    MissionError,
    UgvSpec,
    parse_mission,
)
from groundstation.errors import ConfigError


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


def test_a_reversed_window_is_reported_with_a_fault_of_another_grasp_field() -> None:
    text = edited(("zeta = 1.0", "zeta = -1"), ("window_s = [5.5, 8.5]", "window_s = [8.5, 5.5]"))
    with pytest.raises(MissionError) as caught:
        parse_mission(text, source="case.toml")
    assert str(caught.value).splitlines() == [
        "case.toml: line 8: grasp.window_s: reversed: start 8.5 s is after end 5.5 s; "
        "write [T_g_lo, T_g_hi]",
        "case.toml: line 10: grasp.zeta: out of range: -1 is outside (0, inf] ",
    ]
    with pytest.raises(MissionError) as caught:
        GraspSpec(window_s=(8.5, 5.5), duration_s=14.5, zeta=-1.0, approach="sideways")
    assert [item.path for item in caught.value.faults] == [
        "grasp.zeta",
        "grasp.approach",
        "grasp.window_s",
    ]


def test_a_window_is_not_judged_against_a_faulty_duration() -> None:
    text = edited(("duration_s = 14.5", "duration_s = -1"), ("zeta = 1.0", "zeta = -1"))
    assert faults_of(text) == [(9, "grasp.duration_s"), (10, "grasp.zeta")]


def test_a_target_outside_the_arena_is_reported_with_a_field_fault_of_another_table() -> None:
    text = edited(
        ("position_m = [1.2, 0.6, 0.25]", "position_m = [9.2, 0.6, 0.25]"),
        ("mass_kg = 0.1", "mass_kg = -1"),
    )
    with pytest.raises(MissionError) as caught:
        parse_mission(text, source="case.toml")
    assert str(caught.value).splitlines() == [
        "case.toml: line 13: target.position_m: out of range: (9.2, 0.6, 0.25) m lies outside "
        "the arena: x = 9.2 m is not in [-2.5, 2.5] m",
        "case.toml: line 17: payload.mass_kg: out of range: -1 is outside (0, 0.5] kg",
    ]


def test_the_step_against_the_window_is_reported_with_the_other_faults() -> None:
    text = edited(("mass_kg = 0.1", "mass_kg = -1")) + "\n[planner]\nstep_s = 0.5\n"
    text = text.replace("window_s = [5.5, 8.5]", "window_s = [0.2, 8.5]", 1)
    assert faults_of(text) == [(17, "payload.mass_kg"), (23, "planner.step_s")]


def test_a_faulty_arena_is_no_yardstick_for_the_points_in_it() -> None:
    """The target lies outside the faulty arena, but only the arena's fault is reported."""
    text = MINIMAL + "\n[arena]\nmin_m = [-2.5, -2.5, 0.05]\nmax_m = [1, 2.5, -1]\n"
    assert faults_of(text) == [(24, "arena.max_m")]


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
