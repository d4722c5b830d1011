"""Mission files: one grasping task as versioned TOML, parsed at the edge into a :class:`Mission`.

A mission file is UTF-8 TOML read with :mod:`tomllib` (nothing is ever evaluated). Its keys
carry their unit in the name, and each table becomes one frozen dataclass of
:mod:`groundstation.mission_schema`, whose field names are the keys::

    format_version = 1                      # required; see SUPPORTED_FORMAT_VERSIONS
    name = "rough_terrain"                  # required
    description = "paper Sec. VI-B"         # optional

    [ugv]                                   # required
    path = "paperclip"                      # or path_points_m = [[x, y], ...] (closed, >= 4)
    speed_m_s = 0.5                         # required, (0, 3]
    start_arc_length_m = 0.0
    payload_yaw_on_trailer_rad = 0.0

    [terrain]                               # optional; kind = "flat" by default
    kind = "rough"                          # the rest only with kind = "rough":
    parts = 6
    height_range_m = [0.0, 0.12]
    grid_spacing_m = 0.25
    min_reveal_interval_s = 1.4
    seed = 0

    [grasp]                                 # required: 0 < window_s[0] <= window_s[1] < duration_s
    window_s = [7.5, 10.5]
    duration_s = 16.5
    zeta = 1.0
    approach = "loop_axis"                  # eq. (9) for |ψ̄_p| > π/2: "loop_axis" (default,
                                            # along the payload's x axis) or "paper" (side)

    [target]                                # required
    position_m = [1.0, 1.13, 0.4]
    yaw_rad = 0.0

    [payload]                               # required
    mass_kg = 0.1

    [drone_start]                           # required
    position_m = [1.0, 1.0, 1.1]
    yaw_rad = 0.0

    [arena]        # optional: min_m, max_m
    [planner]      # optional: step_s, delay_steps, state_weights (16), input_weights (4), slack_max
    [controller]   # optional: state_weights, terminal_weights (16), input_weights (4), rate_hz

Every refusal is a :class:`~groundstation.errors.ConfigError` whose message reads
``"<file>: <dotted.field>: <kind of fault>: <detail>"``, for example
``"flight_1.toml: grasp.window_s: reversed: start 8.5 s is after end 5.5 s; ..."``. The
kinds are: missing required field, unknown key (with the valid keys of that table), wrong
type, wrong length, out of range (with a hint when the number looks like the wrong unit),
reversed, unsupported format_version, TOML syntax error, mission file not found.
"""

import dataclasses
import difflib
import enum
import json
import logging
import os
import tomllib
import typing
from dataclasses import is_dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from groundstation.errors import ConfigError
from groundstation.mission_schema import (
    ArenaSpec,
    ControllerSpec,
    DroneStartSpec,
    GraspApproach,
    GraspSpec,
    Mission,
    PathKind,
    PayloadSpec,
    PlannerSpec,
    TargetSpec,
    TerrainKind,
    TerrainSpec,
    UgvSpec,
    describe,
)

__all__ = [
    "DEFAULT_MISSION",
    "FORMAT_VERSION",
    "SUPPORTED_FORMAT_VERSIONS",
    "ArenaSpec",
    "ControllerSpec",
    "DroneStartSpec",
    "GraspApproach",
    "GraspSpec",
    "Mission",
    "PathKind",
    "PayloadSpec",
    "PlannerSpec",
    "TargetSpec",
    "TerrainKind",
    "TerrainSpec",
    "UgvSpec",
    "default_mission",
    "load_mission",
    "mission_from_document",
    "mission_to_toml",
    "parse_mission",
    "shipped_missions",
]

logger = logging.getLogger(__name__)

FORMAT_VERSION = 1
"""The version :func:`mission_to_toml` writes."""
SUPPORTED_FORMAT_VERSIONS = (1,)
"""The versions :func:`parse_mission` reads."""
DEFAULT_MISSION = "rough_terrain"
"""Name of the shipped mission :func:`default_mission` returns (paper Sec. VI-B)."""

_SECTIONS: dict[str, type] = {
    name: hint for name, hint in typing.get_type_hints(Mission).items() if is_dataclass(hint)
}
"""Table name -> dataclass, in the order of :class:`Mission`'s fields."""
_TOP_LEVEL_KEYS = ("format_version", *(f.name for f in dataclasses.fields(Mission)))


def _required(cls: type) -> list[str]:
    """Names of the fields of dataclass ``cls`` that have no default."""
    return [
        f.name
        for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]


# ---------------------------------------------------------------------------------------
# Reading.
# ---------------------------------------------------------------------------------------


def load_mission(path: str | os.PathLike[str] | Traversable) -> Mission:
    """Read and check a mission file.

    Parameters
    ----------
    path : str, os.PathLike or importlib.resources.abc.Traversable
        The mission file (UTF-8 TOML), e.g. a value of :func:`shipped_missions`.

    Returns
    -------
    Mission
        The checked mission; nothing about the file travels further than this.

    Raises
    ------
    ConfigError
        If the file is missing or unreadable, is not UTF-8 or not TOML, or any field is
        missing, unknown, of the wrong type or out of range. The message starts with the
        file's name and names the dotted field path.
    """
    file = Path(path) if isinstance(path, str | os.PathLike) else path
    source = str(path)
    try:
        data = file.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{source}: mission file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{source}: is a directory, not a mission file") from None
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read mission file: {exc.strerror or exc}") from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{source}: TOML syntax error: not UTF-8 text (invalid byte at offset {exc.start})"
        ) from None
    mission = parse_mission(text, source)
    logger.debug("loaded mission %r from %s", mission.name, source)
    return mission


def parse_mission(text: str, source: str = "<string>") -> Mission:
    """Parse and check the text of a mission file.

    Parameters
    ----------
    text : str
        TOML text in the format of this module's docstring.
    source : str
        Where the text came from, put at the start of every error message.

    Returns
    -------
    Mission
        The checked mission.

    Raises
    ------
    ConfigError
        For any text that is not a valid mission of a supported ``format_version``; never
        another exception for a ``str`` input.
    """
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:  # the message carries "(at line L, column C)"
        raise ConfigError(f"{source}: TOML syntax error: {exc}") from exc
    except (ValueError, RecursionError) as exc:  # e.g. an integer of 5000 digits, deep nesting
        raise ConfigError(f"{source}: TOML syntax error: cannot read the text: {exc}") from exc
    try:
        return mission_from_document(document)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def mission_from_document(document: dict) -> Mission:
    """Build a :class:`Mission` from a parsed TOML document (a ``tomllib`` result).

    Raises
    ------
    ConfigError
        As :func:`parse_mission`, without the source prefix.
    """
    _check_version(document)
    _check_keys("", document, _TOP_LEVEL_KEYS)
    for key in _required(Mission):
        if key not in document:
            what = f"table [{key}]" if key in _SECTIONS else "field"
            raise ConfigError(f"{key}: missing required {what}")
    values = {key: document[key] for key in ("name", "description") if key in document}
    for name, cls in _SECTIONS.items():
        if name in document:
            values[name] = _section(name, cls, document[name])
    return Mission(**values)


def _check_version(document: dict) -> None:
    supported = ", ".join(str(v) for v in SUPPORTED_FORMAT_VERSIONS)
    if "format_version" not in document:
        raise ConfigError(
            f"format_version: missing required field; start the file with "
            f"format_version = {FORMAT_VERSION} (supported versions: {supported})"
        )
    version = document["format_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise ConfigError(
            f"format_version: wrong type: expected an integer, got {describe(version)}"
        )
    if version not in SUPPORTED_FORMAT_VERSIONS:
        raise ConfigError(
            f"format_version: unsupported format_version {version}; this ground station "
            f"reads versions: {supported}"
        )


def _check_keys(section: str, table: dict, valid: tuple[str, ...] | list[str]) -> None:
    """Refuse the first key of ``table`` not in ``valid``, naming the valid ones."""
    unknown = [key for key in table if key not in valid]
    if not unknown:
        return
    key = unknown[0]
    close = difflib.get_close_matches(key, valid, n=1)
    guess = f"; did you mean {close[0]!r}?" if close else ""
    scope = f"[{section}]" if section else "the top level"
    raise ConfigError(
        f"{section + '.' if section else ''}{key}: unknown key{guess}; "
        f"valid keys of {scope}: {', '.join(valid)}"
    )


def _section(name: str, cls: type, table: object) -> object:
    """Build the dataclass ``cls`` of table ``[name]`` after checking its keys."""
    if not isinstance(table, dict):
        raise ConfigError(f"{name}: wrong type: expected a table [{name}], got {describe(table)}")
    _check_keys(name, table, [f.name for f in dataclasses.fields(cls)])
    for key in _required(cls):
        if key not in table:
            raise ConfigError(f"{name}.{key}: missing required field")
    values = dict(table)
    if cls is UgvSpec and "path_points_m" in values:
        values.setdefault("path", PathKind.POINTS.value)
    spec = cls(**values)
    if isinstance(spec, TerrainSpec) and spec.kind is TerrainKind.FLAT:
        for key in TerrainSpec.ROUGH_KEYS:
            if key in table:
                raise ConfigError(
                    f'terrain.{key}: only used with kind = "rough", but kind is "flat"'
                )
    return spec


# ---------------------------------------------------------------------------------------
# Writing, and the missions shipped with the package.
# ---------------------------------------------------------------------------------------


def mission_to_toml(mission: Mission) -> str:
    """Write ``mission`` as mission-file text that :func:`parse_mission` reads back equal.

    Every field is written, defaults included, except those a file must leave out: the
    rough-terrain keys of flat terrain and ``path_points_m`` of the paperclip. Floats are
    written with :func:`repr`, which round-trips exactly.
    """
    lines = [f"format_version = {FORMAT_VERSION}", f"name = {_toml_value(mission.name)}"]
    if mission.description:
        lines.append(f"description = {_toml_value(mission.description)}")
    for name in _SECTIONS:
        spec = getattr(mission, name)
        lines += ["", f"[{name}]"]
        for f in dataclasses.fields(spec):
            value = getattr(spec, f.name)
            flat_terrain = isinstance(spec, TerrainSpec) and spec.kind is TerrainKind.FLAT
            if (flat_terrain and f.name in TerrainSpec.ROUGH_KEYS) or value == ():
                continue
            lines.append(f"{f.name} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _toml_value(value: object) -> str:
    """One TOML value for the types a :class:`Mission` holds."""
    if isinstance(value, enum.Enum):
        return _toml_value(value.value)
    if isinstance(value, str):  # JSON string escapes are TOML's, except that DEL must go too
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, bool) or not isinstance(value, int | float | tuple | list):
        raise TypeError(f"cannot write {value!r} to a mission file")
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(item) for item in value) + "]"
    return repr(value)


def _scenarios() -> Traversable:
    return resources.files("groundstation").joinpath("scenarios")


def shipped_missions() -> dict[str, Traversable]:
    """The missions shipped in ``groundstation/scenarios``, by name (the file's stem).

    Returns
    -------
    dict of str to Traversable
        Sorted by name. Found through :mod:`importlib.resources`, so this works from an
        installed package; for an ordinary (unzipped) installation each value is a
        :class:`pathlib.Path`. Pass a value to :func:`load_mission`.
    """
    entries = sorted(_scenarios().iterdir(), key=lambda entry: entry.name)
    return {
        entry.name.removesuffix(".toml"): entry
        for entry in entries
        if entry.name.endswith(".toml") and entry.is_file()
    }


def default_mission() -> Mission:
    """The shipped rough-terrain mission of paper Sec. VI-B (:data:`DEFAULT_MISSION`)."""
    missions = shipped_missions()
    if DEFAULT_MISSION not in missions:
        raise ConfigError(f"{_scenarios()}: the shipped mission {DEFAULT_MISSION!r} is missing")
    return load_mission(missions[DEFAULT_MISSION])
