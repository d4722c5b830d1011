"""Spans of a simulated fault, (start, duration) [s]: mocap dropouts and radio blackouts.

The command line gives one span as ``START_S:DURATION_S`` (:func:`span_argument`, repeated
for more); a campaign file as ``[start, duration]`` or a list of them (:func:`spans_of`).
A span starts at or after 0 s and lasts longer than 0 s.
"""

import argparse
import math
from collections.abc import Sequence

from groundstation.errors import ConfigError

Span = tuple[float, float]
"""(start, duration) [s]."""


def check_spans(name: str, spans: Sequence[Sequence[float]]) -> tuple[Span, ...]:
    """``spans`` as (start, duration) pairs of floats.

    Raises
    ------
    ConfigError
        Naming ``name``, if a span is not two finite numbers, starts before 0 s or does not
        last longer than 0 s.
    """
    checked = []
    for span in spans:
        try:
            if isinstance(span, str | bytes) or any(isinstance(v, bool) for v in span):
                raise TypeError
            start, duration = (float(v) for v in span)
        except (TypeError, ValueError):
            raise ConfigError(f"{name}: expected [start, duration] in s, got {span!r}") from None
        if not (math.isfinite(start) and math.isfinite(duration)):
            raise ConfigError(f"{name}: expected finite [start, duration], got {span!r}")
        if start < 0 or duration <= 0:
            raise ConfigError(f"{name}: expected start ≥ 0 s and duration > 0 s, got {span!r}")
        checked.append((start, duration))
    return tuple(checked)


def spans_of(name: str, value: object) -> tuple[Span, ...]:
    """A campaign value, ``[start, duration]``, a list of them or ``[]`` (none), as spans
    (:func:`check_spans`, whose :class:`ConfigError` it raises)."""
    if not isinstance(value, list | tuple):
        raise ConfigError(f"{name}: expected [start, duration] or a list of them, got {value!r}")
    if value and not isinstance(value[0], list | tuple):
        value = [value]
    return check_spans(name, value)


def span_argument(text: str) -> Span:
    """``START_S:DURATION_S`` as a span: the ``type`` of a command-line option (argparse's
    error for a malformed one)."""
    start, separator, duration = text.partition(":")
    try:
        if not separator:
            raise ValueError
        return check_spans(text, [(float(start), float(duration))])[0]
    except ValueError:  # a ConfigError too
        raise argparse.ArgumentTypeError(
            f"expected START_S:DURATION_S, start ≥ 0 s and duration > 0 s, got {text!r}"
        ) from None


def span_text(span: Span) -> str:
    """The span as ``START_S:DURATION_S``, each number exactly (``repr``)."""
    start, duration = span
    return f"{start!r}:{duration!r}"


__all__ = ["Span", "check_spans", "span_argument", "span_text", "spans_of"]
