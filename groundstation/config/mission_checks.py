"""Checks of a mission's values, and faults collected so that all are reported at once.

Each value check converts a value read from a mission file (or given in Python) or raises a
:class:`MissionError` naming the dotted field path and the kind of fault ("wrong type",
"out of range", ...). :class:`Checks` runs the checks of one table and gathers their faults
into one :class:`MissionError`, whose message lists them one per line. The tables themselves
are the dataclasses of :mod:`groundstation.config.mission_schema`.
"""

import enum
import itertools
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

from groundstation.errors import ConfigError

Hint = Callable[[float, float, float], str]
"""Maps (value, lo, hi) of an out-of-range number to a guess at the mistake, or ""."""


class Fault(NamedTuple):
    """One fault (or warning) of a mission: where it is and what is wrong."""

    line: int | None
    """Line of the mission file [1-based], or None when it has no place in a file (a
    missing table, a mission built in Python)."""
    path: str
    """Dotted field path, e.g. ``"ugv.speed_m_s"``; ``""`` for a fault of the TOML text."""
    message: str
    """Kind of fault and detail, e.g. ``"out of range: 5 is outside (0, 3] m/s"``."""

    def __str__(self) -> str:
        where = f"line {self.line}: " if self.line is not None else ""
        return where + (f"{self.path}: {self.message}" if self.path else self.message)


class MissionError(ConfigError):
    """A :class:`ConfigError` carrying every fault found, one per line of its message.

    Each line reads ``"<source>: line <L>: <dotted.field>: <kind of fault>: <detail>"``; the
    source and the line are left out when not known.
    """

    def __init__(self, faults: Sequence[Fault], source: str = "") -> None:
        self.faults = tuple(faults)
        """Every fault, as (line, path, message)."""
        self.source = source
        """Where the mission came from (a file name), or ``""``."""
        prefix = f"{source}: " if source else ""
        super().__init__("\n".join(prefix + str(item) for item in self.faults))

    def __reduce__(self) -> tuple:
        """Pickle by faults and source, from which the message follows."""
        return type(self), (self.faults, self.source)


def fault(path: str, message: str) -> MissionError:
    """The error of one fault of field ``path``, without a line."""
    return MissionError([Fault(None, path, message)])


class Checks:
    """Runs the checks of one table, gathering their faults instead of stopping at the first.

    Use as a context manager: leaving the block raises one :class:`MissionError` with every
    fault found in it. A check that relates several fields runs once each of those fields is
    valid: in the same block behind :meth:`valid`, so that it is reported with the faults of
    the other fields, or in a later block, which runs only once every field is valid.
    """

    def __init__(self, spec: object) -> None:
        self._spec = spec
        self._section = getattr(spec, "SECTION", "")
        self.faults: list[Fault] = []

    def __enter__(self) -> "Checks":
        return self

    def __exit__(self, kind: type | None, error: BaseException | None, trace: object) -> None:
        if kind is None and self.faults:
            raise MissionError(self.faults)

    def __call__(self, name: str, checker: Callable, *args, **kwargs) -> None:
        """Run ``checker`` on field ``name`` of a frozen spec and store the converted value.

        The error path is ``<spec.SECTION>.<name>``, e.g. ``grasp.zeta``.
        """
        path = f"{self._section}.{name}" if self._section else name
        try:
            value = checker(path, getattr(self._spec, name), *args, **kwargs)
        except MissionError as error:
            self.faults.extend(error.faults)
        else:
            object.__setattr__(self._spec, name, value)

    def valid(self, *names: str) -> bool:
        """Whether no fault was found so far in the fields ``names`` (nor in their items)."""
        paths = [f"{self._section}.{name}" if self._section else name for name in names]
        return not any(
            item.path == path or item.path.startswith((f"{path}[", f"{path}."))
            for item in self.faults
            for path in paths
        )

    def rule(self, check: Callable, *args) -> None:
        """Run ``check(*args)``, keeping the faults of a :class:`MissionError` it raises."""
        try:
            check(*args)
        except MissionError as error:
            self.faults.extend(error.faults)

    def fault(self, path: str, message: str) -> None:
        """Add the fault ``message`` of field ``path``."""
        self.faults.append(Fault(None, path, message))


# ---------------------------------------------------------------------------------------
# Value checks: each converts, or says what was wrong.
# ---------------------------------------------------------------------------------------


def describe(value: object) -> str:
    """Name a parsed TOML value's type for an error message, e.g. ``"string 'fast'"``."""
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, int | float):
        return f"number {value!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list | tuple):
        return f"an array of {len(value)}"
    return f"{type(value).__name__} {value!r}"


def number(path: str, value: object) -> float:
    """``value`` as a finite float; booleans, strings and tables are refused."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise fault(path, f"wrong type: expected a number, got {describe(value)}")
    try:
        converted = float(value)
    except OverflowError:
        raise fault(path, "out of range: the number is too large") from None
    if not math.isfinite(converted):
        raise fault(path, f"out of range: must be finite, got {converted}")
    return converted


def real(
    path: str,
    value: object,
    lo: float,
    hi: float,
    unit: str,
    *,
    lo_open: bool = False,
    hint: Hint | None = None,
) -> float:
    """A finite number in [lo, hi] (in (lo, hi] with ``lo_open``); ``hint`` guesses why not."""
    converted = number(path, value)
    if lo <= converted <= hi and not (lo_open and converted == lo):
        return converted
    guess = hint(converted, lo, hi) if hint is not None else ""
    interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
    raise fault(
        path,
        f"out of range: {converted:g} is outside {interval} {unit}"
        + (f"; {guess}" if guess else ""),
    )


def unit_hint(unit: str, per_base: float, base: str, *, always: bool = False) -> Hint:
    """Hint "<unit>?" for a value too large, when value/per_base fits (or ``always``)."""

    def hint(value: float, lo: float, hi: float) -> str:
        if value > hi and (always or lo < value / per_base <= hi):
            return f"{unit}? {value:g} {unit} is {value / per_base:.4g} {base}"
        return ""

    return hint


KMH = unit_hint("km/h", 3.6, "m/s", always=True)
GRAMS = unit_hint("g", 1000.0, "kg")
CM = unit_hint("cm", 100.0, "m")
MS = unit_hint("ms", 1000.0, "s")


def degrees_hint(value: float, lo: float, hi: float) -> str:
    """Hint that an angle out of range in radians was written in degrees."""
    return f"degrees? {value:g}° is {math.radians(value):.6g} rad"


def integer(path: str, value: object, lo: int, hi: int) -> int:
    """An integer in [lo, hi]; floats such as ``6.0`` are refused as the wrong type."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise fault(path, f"wrong type: expected an integer, got {describe(value)}")
    if not lo <= value <= hi:
        raise fault(path, f"out of range: {value} is outside [{lo}, {hi}]")
    return value


def string(path: str, value: object, *, allow_empty: bool = False) -> str:
    """A string, not blank unless ``allow_empty``."""
    if not isinstance(value, str):
        raise fault(path, f"wrong type: expected a string, got {describe(value)}")
    if not allow_empty and not value.strip():
        raise fault(path, "out of range: must not be empty")
    return value


def vector(path: str, value: object, length: int) -> tuple[float, ...]:
    """``length`` finite numbers as a tuple; the message says what came instead."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise fault(
            path, f"wrong type: expected an array of {length} numbers, got {describe(value)}"
        )
    if len(value) != length:
        raise fault(path, f"wrong length: expected {length} numbers, got {len(value)}")
    return tuple(number(f"{path}[{i}]", item) for i, item in enumerate(value))


def speed_schedule(path: str, value: object) -> float | tuple[tuple[float, float], ...]:
    """A positive number, or rows ``[speed_m_s, value]`` read piecewise linearly in speed.

    The rows' speeds are non-negative and rising, their values positive; at least two rows.
    """
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        return real(path, value, 0.0, math.inf, "", lo_open=True)
    rows = tuple(vector(f"{path}[{i}]", row, 2) for i, row in enumerate(value))
    if len(rows) < 2:
        raise fault(
            path,
            f"wrong length: expected a number or 2+ rows [speed_m_s, value], got {len(rows)} row",
        )
    speeds = [speed for speed, _ in rows]
    if speeds[0] < 0 or any(b <= a for a, b in itertools.pairwise(speeds)):
        raise fault(path, f"out of order: row speeds must be ≥ 0 and rising, got {speeds}")
    for i, (_, factor) in enumerate(rows):
        real(f"{path}[{i}][1]", factor, 0.0, math.inf, "", lo_open=True)
    return rows


def weights(path: str, value: object, length: int, *, positive: bool = False) -> tuple:
    """Diagonal entries of a weight matrix: ``length`` non-negative (or positive) numbers."""
    entries = vector(path, value, length)
    for i, weight in enumerate(entries):
        if weight < 0 or (positive and weight == 0):
            need = "positive" if positive else "non-negative"
            raise fault(f"{path}[{i}]", f"out of range: weight must be {need}, got {weight:g}")
    return entries


YAW_LIMIT_RAD = 2 * math.pi
"""Largest accepted |yaw| [rad]; beyond it a yaw was most likely written in degrees."""


def yaw(path: str, value: object) -> float:
    """A yaw angle in [−2π, 2π] rad; beyond that it was most likely written in degrees."""
    return real(path, value, -YAW_LIMIT_RAD, YAW_LIMIT_RAD, "rad (±2π)", hint=degrees_hint)


def yaw_degrees(path: str, value: object) -> float:
    """A yaw angle given in degrees, in [−360, 360]°, converted to radians."""
    return math.radians(real(path, value, -360.0, 360.0, "°"))


def choice(path: str, value: object, kind: type[enum.Enum]) -> enum.Enum:
    """An enum member from itself or its string value; the error lists the valid ones."""
    if isinstance(value, kind):
        return value
    valid = ", ".join(f'"{member.value}"' for member in kind)
    if not isinstance(value, str):
        raise fault(path, f"wrong type: expected one of {valid}, got {describe(value)}")
    try:
        return kind(value)
    except ValueError:
        raise fault(path, f"unknown value {value!r}; valid values: {valid}") from None
