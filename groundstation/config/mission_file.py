"""Mission files: one grasping task as versioned TOML, parsed at the edge into a :class:`Mission`.

A mission file is UTF-8 TOML read with :mod:`tomllib` (nothing is ever evaluated), with a
``format_version`` (:data:`SUPPORTED_FORMAT_VERSIONS`), a ``name`` and the tables ``[ugv]``,
``[terrain]``, ``[grasp]``, ``[target]``, ``[payload]``, ``[drone_start]``, ``[arena]``,
``[planner]`` and ``[controller]``. Its keys carry their unit in the name, and each table
becomes one frozen dataclass of :mod:`groundstation.config.mission_schema`, whose field names are
the keys. ``docs/mission_file.md`` is the reference of every table and key; the shipped
missions in ``groundstation/scenarios`` are examples. Every ``<stem>_rad`` angle also reads
as ``<stem>_deg`` in [−360, 360], converted to radians on load (one of the two per table).

A refusal is one :class:`~groundstation.config.mission_checks.MissionError` (a
:class:`~groundstation.errors.ConfigError`) listing every fault found, one per line, each
with the line of the file it concerns::

    flight_1.toml: line 12: ugv.speed_m_s: out of range: 5 is outside (0, 3] m/s; km/h? ...
    flight_1.toml: line 21: grasp.window_s: reversed: start 8.5 s is after end 5.5 s; ...

The kinds are: missing required field, unknown key (with the table a misplaced key belongs
in, or the valid keys of that table), duplicate key, wrong type, wrong length, out of range
(with a hint when the number looks like the wrong unit), reversed, out of order, unsupported
format_version, TOML syntax error, mission file not found. Its ``faults`` attribute holds
them as (line, path, message). A fault that relates several fields of a table (a reversed
window) is looked for once each of those fields is valid, and one that relates tables (a
target outside the arena) once each of those tables is; either comes with the file's other
faults.

Legal but unlikely values are warnings, not refusals: a ``*_rad`` angle that looks like
degrees, a UGV faster than the twin is validated for
(:data:`~groundstation.config.mission_schema.VALIDATED_UGV_SPEED_M_S`), a payload mass outside
:data:`~groundstation.config.mission_schema.PLAUSIBLE_PAYLOAD_MASS_KG`. Each is logged on this
module's logger at WARNING level and passed to the ``warn`` callback of the reading
functions, as a :class:`~groundstation.config.mission_checks.Fault`.
"""

import dataclasses
import enum
import json
import logging
import math
import os
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from groundstation.config.mission_checks import Fault, MissionError, string
from groundstation.config.mission_schema import (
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
    fit_faults,
)
from groundstation.config.toml_tables import DocumentSchema, Warn, angle_fields, emit, read_text
from groundstation.errors import ConfigError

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

SCHEMA = DocumentSchema(Mission, FORMAT_VERSION, SUPPORTED_FORMAT_VERSIONS)
"""The tables and keys of a mission file (:mod:`groundstation.config.toml_tables`)."""
_SECTIONS = SCHEMA.sections
"""Table name -> dataclass, in the order of :class:`Mission`'s fields."""
_DEFAULT_TABLES = {
    f.name: f.default_factory
    for f in dataclasses.fields(Mission)
    if f.name in _SECTIONS and f.default_factory is not dataclasses.MISSING
}
"""Table name -> what makes the table a file may leave out."""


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
    text, source = read_text(path, "mission file")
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
    return SCHEMA.parse(text, source, _build, warn, logger)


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
    emit(warnings, "", warn, logger)
    return mission


def _build(document: dict) -> tuple[Mission, list[Fault]]:
    """The checked mission of ``document`` and its plausibility warnings.

    Raises
    ------
    MissionError
        Listing every fault found (without lines): those of every table, and those of how
        the tables that are valid fit together (a table the file leaves out at its default).
    """
    faults = SCHEMA.top_level_faults(document)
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
        tables = {name: spec() for name, spec in _DEFAULT_TABLES.items() if name not in document}
        raise MissionError(faults + fit_faults({**tables, **values}))
    mission = Mission(**values)
    return mission, _plausibility(document, mission)


def _section(name: str, cls: type, table: object) -> object:
    """Build the dataclass ``cls`` of table ``[name]``, angles in degrees converted.

    Raises
    ------
    MissionError
        Listing every fault of the table: its keys, and the values of the known keys.
    """
    values, faults = SCHEMA.table_values(name, cls, table)
    if cls is UgvSpec and "path_points_m" in values:
        values.setdefault("path", PathKind.POINTS.value)
    spec = SCHEMA.build(cls, values, faults)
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
        for rad, deg in angle_fields(cls).items():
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
