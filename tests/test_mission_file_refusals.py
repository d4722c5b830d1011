"""Mission files: every refusal names the file, the field and the kind of fault; missing
and unreadable files; dataclasses built in Python are checked too."""

import re

import pytest
from mission_file_fixtures import MINIMAL, edited

from groundstation.config.mission_file import (
    DroneStartSpec,
    GraspSpec,
    Mission,
    PayloadSpec,
    TargetSpec,
    UgvSpec,
    load_mission,
    parse_mission,
)
from groundstation.errors import ConfigError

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
        "window_s, duration_s, zeta, lift_m_s, approach",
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
