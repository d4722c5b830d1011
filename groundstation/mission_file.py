"""Mission files: one grasping task as versioned TOML, parsed at the edge into a :class:`Mission`.

A mission file is UTF-8 TOML read with :mod:`tomllib` (nothing is ever evaluated), with a
``format_version`` (:data:`SUPPORTED_FORMAT_VERSIONS`), a ``name`` and the tables ``[ugv]``,
``[terrain]``, ``[grasp]``, ``[target]``, ``[payload]``, ``[drone_start]``, ``[arena]``,
``[planner]`` and ``[controller]``. Its keys carry their unit in the name, and each table
becomes one frozen dataclass of :mod:`groundstation.mission_schema`, whose field names are
the keys. ``docs/mission_file.md`` is the reference of every table and key; the shipped
missions in ``groundstation/scenarios`` are examples. Every ``<stem>_rad`` angle also reads
as ``<stem>_deg`` in [−360, 360], converted to radians on load (one of the two per table).

A refusal is one :class:`~groundstation.mission_checks.MissionError` (a
:class:`~groundstation.errors.ConfigError`) listing every fault found, one per line, each
with the line of the file it concerns::

    flight_1.toml: line 12: ugv.speed_m_s: out of range: 5 is outside (0, 3] m/s; km/h? ...
    flight_1.toml: line 21: grasp.window_s: reversed: start 8.5 s is after end 5.5 s; ...

The kinds are: missing required field, unknown key (with the table a misplaced key belongs
in, or the valid keys of that table), duplicate key, wrong type, wrong length, out of range
(with a hint when the number looks like the wrong unit), reversed, out of order, unsupported
format_version, TOML syntax error, mission file not found. Its ``faults`` attribute holds
them as (line, path, message). A fault that relates several fields of a table (a reversed
window) is looked for once each of those fields is valid.

Legal but unlikely values are warnings, not refusals: a ``*_rad`` angle that looks like
degrees, a UGV faster than the twin is validated for
(:data:`~groundstation.mission_schema.VALIDATED_UGV_SPEED_M_S`), a payload mass outside
:data:`~groundstation.mission_schema.PLAUSIBLE_PAYLOAD_MASS_KG`. Each is logged on this
module's logger at WARNING level and passed to the ``warn`` callback of the reading
functions, as a :class:`~groundstation.mission_checks.Fault`.
"""

import dataclasses
import difflib
import enum
import json
import logging
import math
import os
import typing
from collections.abc import Callable, Iterable
from dataclasses import is_dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from groundstation.errors import ConfigError
from groundstation.mission_checks import Fault, MissionError, describe, fault, string, yaw_degrees
from groundstation.mission_schema import (
    PLAUSIBLE_PAYLOAD_MASS_KG,
    VALIDATED_UGV_SPEED_M_S,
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
)
from groundstation.mission_toml import KeyLines, read_toml

__all__ = [
    "DEFAULT_MISSION",
    "FORMAT_VERSION",
    "SUPPORTED_FORMAT_VERSIONS",
    "ArenaSpec",
    "ControllerSpec",
    "DroneStartSpec",
    "Fault",
    "GraspApproach",
    "GraspSpec",
    "Mission",
    "MissionError",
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
    "mission_source",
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

Warn = Callable[[Fault], None]
"""Receives each plausibility warning of a mission, as a :class:`Fault`."""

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


def _angles(cls: type) -> dict[str, str]:
    """The angle fields ``<stem>_rad`` of dataclass ``cls``, each mapped to ``<stem>_deg``."""
    return {
        f.name: f.name.removesuffix("_rad") + "_deg"
        for f in dataclasses.fields(cls)
        if f.name.endswith("_rad")
    }


def _keys(cls: type) -> list[str]:
    """The keys a table of dataclass ``cls`` may hold: its fields and their ``_deg`` forms."""
    return [f.name for f in dataclasses.fields(cls)] + list(_angles(cls).values())


def _homes() -> dict[str, list[str]]:
    """Key -> the tables it belongs in ("" for the top level)."""
    homes: dict[str, list[str]] = {key: [""] for key in _TOP_LEVEL_KEYS if key not in _SECTIONS}
    for name, cls in _SECTIONS.items():
        for key in _keys(cls):
            homes.setdefault(key, []).append(name)
    return homes


_HOMES = _homes()
"""Where each key belongs, for the hint on a misplaced key."""


# ---------------------------------------------------------------------------------------
# Reading.
# ---------------------------------------------------------------------------------------


def load_mission(path: str | os.PathLike[str] | Traversable, warn: Warn | None = None) -> Mission:
    """Read and check a mission file.

    Parameters
    ----------
    path : str, os.PathLike or importlib.resources.abc.Traversable
        The mission file (UTF-8 TOML), e.g. a value of :func:`shipped_missions`.
    warn : callable, optional
        Called with each plausibility warning (a :class:`Fault` with its line); every
        warning is also logged on this module's logger.

    Returns
    -------
    Mission
        The checked mission; nothing about the file travels further than this.

    Raises
    ------
    ConfigError
        If the file is missing or unreadable. A :class:`MissionError` (a ConfigError) if it
        is not UTF-8 or not TOML, or fields are missing, unknown, of the wrong type or out of
        range: its message lists every fault, one per line, each starting with the file's
        name and the line, and naming the dotted field path.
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
        line = data.count(b"\n", 0, exc.start) + 1
        message = f"TOML syntax error: not UTF-8 text (invalid byte at offset {exc.start})"
        raise MissionError([Fault(line, "", message)], source) from None
    mission = parse_mission(text, source, warn)
    logger.debug("loaded mission %r from %s", mission.name, source)
    return mission


def parse_mission(text: str, source: str = "<string>", warn: Warn | None = None) -> Mission:
    """Parse and check the text of a mission file.

    Parameters
    ----------
    text : str
        TOML text in the format of this module's docstring.
    source : str
        Where the text came from, put at the start of every line of an error message.
    warn : callable, optional
        As for :func:`load_mission`.

    Returns
    -------
    Mission
        The checked mission.

    Raises
    ------
    MissionError
        A :class:`ConfigError` listing every fault of a text that is not a valid mission of
        a supported ``format_version``, each with its line; never another exception for a
        ``str`` input.
    """
    places = KeyLines(text)
    document, faults = read_toml(text, places)
    if document is not None:
        try:
            mission, warnings = _build(document)
        except MissionError as error:
            faults += error.faults
        else:
            if not faults:
                _emit(_in_order(map(places.locate, warnings)), source, warn)
                return mission
    raise MissionError(_in_order(map(places.locate, faults)), source)


def mission_from_document(document: dict, warn: Warn | None = None) -> Mission:
    """Build a :class:`Mission` from a parsed TOML document (a ``tomllib`` result).

    The document may give angles in degrees, as a file may; ``warn`` is as for
    :func:`load_mission`, its faults without a line.

    Raises
    ------
    MissionError
        As :func:`parse_mission`, without the source and the lines.
    """
    mission, warnings = _build(document)
    _emit(warnings, "", warn)
    return mission


def _in_order(faults: Iterable[Fault]) -> list[Fault]:
    """``faults`` by line, those without one last."""
    return sorted(faults, key=lambda item: (item.line is None, item.line or 0))


def _emit(warnings: list[Fault], source: str, warn: Warn | None) -> None:
    """Log each warning on this module's logger, after ``source``, and pass it to ``warn``."""
    for warning in warnings:
        logger.warning("%s%s", f"{source}: " if source else "", warning)
        if warn is not None:
            warn(warning)


def _build(document: dict) -> tuple[Mission, list[Fault]]:
    """The checked mission of ``document`` and its plausibility warnings.

    Raises
    ------
    MissionError
        Listing every fault found (without lines): those of every table, and, once every
        table is valid, those of how the tables fit together.
    """
    faults = _version_faults(document)
    faults += _unknown_keys("", document, _TOP_LEVEL_KEYS)
    for key in _required(Mission):
        if key not in document:
            what = f"table [{key}]" if key in _SECTIONS else "field"
            faults.append(Fault(None, key, f"missing required {what}"))
    values = {key: document[key] for key in ("name", "description") if key in document}
    for key, value in values.items():
        try:
            string(key, value, allow_empty=key == "description")
        except MissionError as error:
            faults += error.faults
    for name, cls in _SECTIONS.items():
        if name in document:
            try:
                values[name] = _section(name, cls, document[name])
            except MissionError as error:
                faults += error.faults
    if faults:
        raise MissionError(faults)
    mission = Mission(**values)
    return mission, _plausibility(document, mission)


def _version_faults(document: dict) -> list[Fault]:
    """The fault of a missing or mistyped ``format_version``, if any.

    Raises
    ------
    MissionError
        For an unsupported version, whose other keys may mean something else.
    """
    supported = ", ".join(str(v) for v in SUPPORTED_FORMAT_VERSIONS)
    if "format_version" not in document:
        message = (
            f"missing required field; start the file with format_version = {FORMAT_VERSION} "
            f"(supported versions: {supported})"
        )
        return [Fault(None, "format_version", message)]
    version = document["format_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        message = f"wrong type: expected an integer, got {describe(version)}"
        return [Fault(None, "format_version", message)]
    if version not in SUPPORTED_FORMAT_VERSIONS:
        raise fault(
            "format_version",
            f"unsupported format_version {version}; this ground station reads versions: "
            f"{supported}",
        )
    return []


def _unknown_keys(section: str, table: dict, valid: tuple[str, ...] | list[str]) -> list[Fault]:
    """A fault for each key of ``table`` not in ``valid``: where it belongs if it is another
    table's key, else the closest valid key and the valid ones."""
    faults = []
    scope = f"[{section}]" if section else "the top level"
    for key in table:
        if key in valid:
            continue
        homes = [home for home in _HOMES.get(key, ()) if home != section]
        if homes:
            tables = " or ".join(f"[{home}]" for home in homes if home)
            where = f"in {tables}" if tables else "at the top level, above the first table"
            message = f"unknown key; {key} belongs {where}"
        else:
            close = difflib.get_close_matches(key, valid, n=1)
            guess = f"did you mean {close[0]!r}?; " if close else ""
            message = f"unknown key; {guess}valid keys of {scope}: {', '.join(valid)}"
        faults.append(Fault(None, f"{section}.{key}" if section else key, message))
    return faults


def _section(name: str, cls: type, table: object) -> object:
    """Build the dataclass ``cls`` of table ``[name]``, angles in degrees converted.

    Raises
    ------
    MissionError
        Listing every fault of the table: its keys, and the values of the known keys.
    """
    if not isinstance(table, dict):
        raise fault(name, f"wrong type: expected a table [{name}], got {describe(table)}")
    faults = _unknown_keys(name, table, _keys(cls))
    values = {f.name: table[f.name] for f in dataclasses.fields(cls) if f.name in table}
    for rad, deg in _angles(cls).items():
        if deg in table and rad in table:
            faults.append(Fault(None, f"{name}.{deg}", f"give {rad} or {deg}, not both"))
        elif deg in table:
            try:
                values[rad] = yaw_degrees(f"{name}.{deg}", table[deg])
            except MissionError as error:
                faults += error.faults
    for key in _required(cls):
        if key not in table and _angles(cls).get(key) not in table:
            faults.append(Fault(None, f"{name}.{key}", "missing required field"))
    if cls is UgvSpec and "path_points_m" in values:
        values.setdefault("path", PathKind.POINTS.value)
    spec = None
    if all(key in values for key in _required(cls)):
        try:
            spec = cls(**values)
        except MissionError as error:
            faults += error.faults
    if isinstance(spec, TerrainSpec) and spec.kind is TerrainKind.FLAT:
        message = 'only used with kind = "rough", but kind is "flat"'
        faults += [Fault(None, f"terrain.{k}", message) for k in spec.ROUGH_KEYS if k in table]
    if faults:
        raise MissionError(faults)
    return spec


def _plausibility(document: dict, mission: Mission) -> list[Fault]:
    """Warnings for legal but unlikely values of a checked mission read from ``document``."""
    warnings = []
    for name, cls in _SECTIONS.items():
        for rad, deg in _angles(cls).items():
            value = document.get(name, {}).get(rad)
            if _looks_like_degrees(value):
                warnings.append(
                    Fault(
                        None,
                        f"{name}.{rad}",
                        f"looks like degrees: {value:g} rad is {math.degrees(value):.4g}°; "
                        f"for {value:g}° write {deg} = {value:g}",
                    )
                )
    speed = mission.ugv.speed_m_s
    if speed > VALIDATED_UGV_SPEED_M_S:
        message = (
            f"faster than the twin is validated for: {speed:g} m/s is above "
            f"{VALIDATED_UGV_SPEED_M_S:g} m/s"
        )
        warnings.append(Fault(None, "ugv.speed_m_s", message))
    mass, (lo, hi) = mission.payload.mass_kg, PLAUSIBLE_PAYLOAD_MASS_KG
    if not lo <= mass <= hi:
        message = f"unlikely payload mass: {mass:g} kg is outside {lo:g}–{hi:g} kg"
        warnings.append(Fault(None, "payload.mass_kg", message))
    return warnings


def _looks_like_degrees(value: object) -> bool:
    """Whether an angle given in radians was likely meant in degrees: a non-zero TOML
    integer, or a whole number beyond ±π."""
    if isinstance(value, bool) or not isinstance(value, int | float) or value == 0:
        return False
    return isinstance(value, int) or (value.is_integer() and abs(value) > math.pi)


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


def mission_source(name: str | None = None, relative_to: Path | None = None) -> Path | Traversable:
    """The file a mission argument names: a shipped mission by name, else a path.

    ``None`` is :data:`DEFAULT_MISSION`; a relative path is taken from ``relative_to`` if
    given. A name that is neither raises :class:`ConfigError` listing the shipped ones.
    """
    shipped = shipped_missions()
    name = DEFAULT_MISSION if name is None else name
    if name in shipped:
        return shipped[name]
    path = Path(name) if relative_to is None else relative_to / Path(name)
    if not path.exists():
        raise ConfigError(
            f"{name}: no such mission file, nor a shipped mission ({', '.join(shipped)}; "
            "`groundstation missions` lists them)"
        )
    return path


def default_mission() -> Mission:
    """The shipped rough-terrain mission of paper Sec. VI-B (:data:`DEFAULT_MISSION`)."""
    missions = shipped_missions()
    if DEFAULT_MISSION not in missions:
        raise ConfigError(f"{_scenarios()}: the shipped mission {DEFAULT_MISSION!r} is missing")
    return load_mission(missions[DEFAULT_MISSION])
