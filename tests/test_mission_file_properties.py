"""Mission files, property tests: any text gives a mission or a ConfigError, faults name
lines of the text, and writing then reading a mission is the identity."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st
from mission_file_fixtures import MINIMAL

from groundstation.config.mission_file import (
    ControllerSpec,
    DroneStartSpec,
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
    mission_to_toml,
    parse_mission,
)
from groundstation.errors import ConfigError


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
