"""Mission files: angles given in degrees."""

import math
import tomllib

import pytest
from mission_file_fixtures import edited

from groundstation.config.mission_file import (
    default_mission,
    mission_from_document,
    mission_to_toml,
    parse_mission,
)
from groundstation.errors import ConfigError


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
