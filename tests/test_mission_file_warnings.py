"""Mission files: plausibility warnings, legal but unlikely values are logged, not refused."""

import logging

import pytest
from mission_file_fixtures import edited

from groundstation.config.mission_file import Fault, parse_mission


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
