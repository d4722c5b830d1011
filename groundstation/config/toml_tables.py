"""Versioned TOML files read into frozen dataclasses: what mission files and hardware profiles
share.

A :class:`DocumentSchema` describes one kind of file by its root dataclass (a
:class:`~groundstation.config.mission_schema.Mission`, a
:class:`~groundstation.config.hardware_profile.HardwareProfile`): each field of the root whose type
is a dataclass is a table of the file, every other field a top-level key, and
``format_version`` is always a top-level key. A table's keys are the field names of its
dataclass, and every ``<stem>_rad`` angle also reads as ``<stem>_deg`` in [−360, 360],
converted to radians (one of the two per table). The dataclasses check their own values
(``__post_init__`` with :class:`~groundstation.config.mission_checks.Checks`); the schema finds
what they cannot see: unknown keys (with the table a misplaced key belongs in, or the
closest valid key), missing required fields and tables, a ``format_version`` missing or not
read here. Every fault is a :class:`~groundstation.config.mission_checks.Fault`, and
:meth:`DocumentSchema.parse` gathers them all into one
:class:`~groundstation.config.mission_checks.MissionError` (or the subclass a file kind names),
each with the line of the file it concerns (:class:`~groundstation.config.mission_toml.KeyLines`).
"""

import dataclasses
import difflib
import logging
import os
import typing
from collections.abc import Callable, Iterable
from dataclasses import is_dataclass
from importlib.resources.abc import Traversable
from pathlib import Path

from groundstation.config.mission_checks import Fault, MissionError, describe, fault, yaw_degrees
from groundstation.config.mission_toml import KeyLines, read_toml
from groundstation.errors import ConfigError

__all__ = ["DocumentSchema", "Warn", "in_order", "read_text", "required_fields"]

Warn = Callable[[Fault], None]
"""Receives each plausibility warning of a file, as a :class:`Fault`."""


def required_fields(cls: type) -> list[str]:
    """Names of the fields of dataclass ``cls`` that have no default."""
    return [
        f.name
        for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]


def angle_fields(cls: type) -> dict[str, str]:
    """The angle fields ``<stem>_rad`` of dataclass ``cls``, each mapped to ``<stem>_deg``."""
    return {
        f.name: f.name.removesuffix("_rad") + "_deg"
        for f in dataclasses.fields(cls)
        if f.name.endswith("_rad")
    }


def table_keys(cls: type) -> list[str]:
    """The keys a table of dataclass ``cls`` may hold: its fields and their ``_deg`` forms."""
    return [f.name for f in dataclasses.fields(cls)] + list(angle_fields(cls).values())


def in_order(faults: Iterable[Fault]) -> list[Fault]:
    """``faults`` by line, those without one last."""
    return sorted(faults, key=lambda item: (item.line is None, item.line or 0))


def read_text(path: str | os.PathLike[str] | Traversable, kind: str) -> tuple[str, str]:
    """The text of the file at ``path`` and the source its faults are named by.

    ``kind`` names the file in messages ("mission file", "hardware profile").

    Raises
    ------
    ConfigError
        If the file is missing, a directory or unreadable. A :class:`MissionError` if it is
        not UTF-8, with the line of the first bad byte.
    """
    file = Path(path) if isinstance(path, str | os.PathLike) else path
    source = str(path)
    try:
        data = file.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{source}: {kind} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{source}: is a directory, not a {kind}") from None
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read {kind}: {exc.strerror or exc}") from exc
    try:
        return data.decode("utf-8"), source
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        message = f"TOML syntax error: not UTF-8 text (invalid byte at offset {exc.start})"
        raise MissionError([Fault(line, "", message)], source) from None


class DocumentSchema:
    """The tables and keys of one kind of versioned TOML file (module docstring).

    Parameters
    ----------
    root
        The dataclass the whole document becomes.
    format_version, supported_versions
        The version files are written with, and those read.
    error
        The :class:`MissionError` subclass the faults of this kind of file are raised as.
    """

    def __init__(
        self,
        root: type,
        format_version: int,
        supported_versions: tuple[int, ...],
        error: type[MissionError] = MissionError,
    ) -> None:
        self.root = root
        self.format_version = format_version
        self.supported_versions = supported_versions
        self.error = error
        self.sections: dict[str, type] = {
            name: hint for name, hint in typing.get_type_hints(root).items() if is_dataclass(hint)
        }
        """Table name -> dataclass, in the order of the root's fields."""
        self.top_level_keys = ("format_version", *(f.name for f in dataclasses.fields(root)))
        self.homes: dict[str, list[str]] = {
            key: [""] for key in self.top_level_keys if key not in self.sections
        }
        """Key -> the tables it belongs in ("" for the top level), for misplaced keys."""
        for name, cls in self.sections.items():
            for key in table_keys(cls):
                self.homes.setdefault(key, []).append(name)

    def parse(
        self,
        text: str,
        source: str,
        build: Callable[[dict], tuple[object, list[Fault]]],
        warn: Warn | None,
        logger: logging.Logger,
    ) -> object:
        """The document of ``text`` built by ``build`` (document -> the object and its
        warnings, or :class:`MissionError` with every fault), its warnings logged after
        ``source`` and passed to ``warn``.

        Raises
        ------
        MissionError
            Of :attr:`error`'s class, listing every fault with its line; never another
            exception for a ``str`` input.
        """
        places = KeyLines(text)
        document, faults = read_toml(text, places)
        if document is not None:
            try:
                result, warnings = build(document)
            except MissionError as error:
                faults += error.faults
            else:
                if not faults:
                    emit(in_order(map(places.locate, warnings)), source, warn, logger)
                    return result
        raise self.error(in_order(map(places.locate, faults)), source)

    def version_faults(self, document: dict) -> list[Fault]:
        """The fault of a missing or mistyped ``format_version``, if any.

        Raises
        ------
        MissionError
            For an unsupported version, whose other keys may mean something else.
        """
        supported = ", ".join(str(v) for v in self.supported_versions)
        if "format_version" not in document:
            message = (
                f"missing required field; start the file with format_version = "
                f"{self.format_version} (supported versions: {supported})"
            )
            return [Fault(None, "format_version", message)]
        version = document["format_version"]
        if isinstance(version, bool) or not isinstance(version, int):
            message = f"wrong type: expected an integer, got {describe(version)}"
            return [Fault(None, "format_version", message)]
        if version not in self.supported_versions:
            raise fault(
                "format_version",
                f"unsupported format_version {version}; this ground station reads versions: "
                f"{supported}",
            )
        return []

    def top_level_faults(self, document: dict) -> list[Fault]:
        """Faults of the top level: the version, unknown keys, missing fields and tables."""
        faults = self.version_faults(document)
        faults += self.unknown_keys("", document, self.top_level_keys)
        for key in required_fields(self.root):
            if key not in document:
                what = f"table [{key}]" if key in self.sections else "field"
                faults.append(Fault(None, key, f"missing required {what}"))
        return faults

    def unknown_keys(
        self, section: str, table: dict, valid: tuple[str, ...] | list[str]
    ) -> list[Fault]:
        """A fault for each key of ``table`` not in ``valid``: where it belongs if it is
        another table's key, else the closest valid key and the valid ones."""
        faults = []
        scope = f"[{section}]" if section else "the top level"
        for key in table:
            if key in valid:
                continue
            homes = [home for home in self.homes.get(key, ()) if home != section]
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

    def table_values(self, name: str, cls: type, table: object) -> tuple[dict, list[Fault]]:
        """The given fields of table ``[name]`` of dataclass ``cls`` (angles in degrees
        converted) and the faults of its keys: unknown, missing, both forms of an angle.

        Raises
        ------
        MissionError
            If ``table`` is not a table.
        """
        if not isinstance(table, dict):
            raise fault(name, f"wrong type: expected a table [{name}], got {describe(table)}")
        faults = self.unknown_keys(name, table, table_keys(cls))
        values = {f.name: table[f.name] for f in dataclasses.fields(cls) if f.name in table}
        for rad, deg in angle_fields(cls).items():
            if deg in table and rad in table:
                faults.append(Fault(None, f"{name}.{deg}", f"give {rad} or {deg}, not both"))
            elif deg in table:
                try:
                    values[rad] = yaw_degrees(f"{name}.{deg}", table[deg])
                except MissionError as error:
                    faults += error.faults
        for key in required_fields(cls):
            if key not in table and angle_fields(cls).get(key) not in table:
                faults.append(Fault(None, f"{name}.{key}", "missing required field"))
        return values, faults

    @staticmethod
    def build(cls: type, values: dict, faults: list[Fault]) -> object:
        """``cls(**values)`` when every required field is there, its faults added to
        ``faults`` (in place); None if it could not be built."""
        if not all(key in values for key in required_fields(cls)):
            return None
        try:
            return cls(**values)
        except MissionError as error:
            faults += error.faults
            return None

    def section(self, name: str, table: object) -> object:
        """The dataclass of table ``[name]``, built from ``table``.

        Raises
        ------
        MissionError
            Listing every fault of the table: its keys, and the values of the known keys.
        """
        cls = self.sections[name]
        values, faults = self.table_values(name, cls, table)
        spec = self.build(cls, values, faults)
        if faults:
            raise MissionError(faults)
        return spec


def emit(warnings: list[Fault], source: str, warn: Warn | None, logger: logging.Logger) -> None:
    """Log each warning on ``logger``, after ``source``, and pass it to ``warn``."""
    for warning in warnings:
        logger.warning("%s%s", f"{source}: " if source else "", warning)
        if warn is not None:
            warn(warning)
