"""What a campaign found: success rates with confidence intervals (overall, per grid value,
per bin of each sampled scalar), causes, replay commands, a CSV of every run and plots of
success against the varied values."""

import csv
import itertools
import json
import math
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.campaign.runner import RunRow, rows_as_dicts

Z95 = 1.959964
"""Two-sided 95 % normal quantile."""


def wilson_interval(successes: int, runs: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success probability (95 % by default); (0, 1) for no runs."""
    if runs == 0:
        return 0.0, 1.0
    p = successes / runs
    scale = 1 + z * z / runs
    centre = (p + z * z / (2 * runs)) / scale
    half = z / scale * math.sqrt(p * (1 - p) / runs + z * z / (4 * runs * runs))
    return max(0.0, centre - half), min(1.0, centre + half)


def rate_line(label: str, rows: list[RunRow]) -> str:
    """``label: k/n = p % [lo, hi]``, and with m handled runs (refused before take-off, or
    the payload lost by the UGV) also k of the n − m others, for ``rows``."""
    n, k = len(rows), sum(r.success for r in rows)
    lo, hi = wilson_interval(k, n)
    handled = sum(r.handled for r in rows)
    extra = ""
    if handled:
        extra = (f"; {handled} handled (refused before take-off, or the payload lost by the "
                 f"UGV), {k}/{n - handled} of the others")  # fmt: skip
    interval = f"[95 % CI {100 * lo:.0f}–{100 * hi:.0f} %]"
    return f"{label}: {k}/{n} = {100 * k / max(n, 1):.0f} % {interval}{extra}"


def groups(rows: list[RunRow], keys: list[str]) -> dict[str, dict[str, list[RunRow]]]:
    """key → value → rows, for the grid keys (each value a group)."""
    grouped: dict[str, dict[str, list[RunRow]]] = {}
    for key in keys:
        by_value: dict[str, list[RunRow]] = defaultdict(list)
        for row in rows:
            by_value[json.dumps(json.loads(row.values).get(key))].append(row)
        grouped[key] = dict(by_value)
    return grouped


MAX_DISTINCT = 8
"""A varied scalar with at most this many distinct values gets one bin per value."""
QUANTILE_BINS = 6
"""Otherwise it is cut at its quantiles into this many bins of about equal counts."""


@dataclass(frozen=True)
class Bin:
    """Runs whose value of one key fell in [lo, hi] (``lo == hi``: that one value)."""

    lo: float
    hi: float
    last: bool
    """The key's last bin, closed above ([lo, hi]); the others are half-open ([lo, hi))."""
    members: np.ndarray
    """Boolean mask over the runs."""

    @property
    def centre(self) -> float:
        return 0.5 * (self.lo + self.hi)

    def label(self, key: str) -> str:
        if self.lo == self.hi:
            return f"{key} = {self.lo:g}"
        return f"{key} in [{self.lo:.4g}, {self.hi:.4g}{']' if self.last else ')'}"


def scalar_values(rows: list[RunRow]) -> dict[str, np.ndarray]:
    """key → its value in every run, for each key that is a number in every run and takes
    more than one value (the varied scalars; vectors and other values are left out)."""
    found: dict[str, list[float]] = defaultdict(list)
    for row in rows:
        for key, value in json.loads(row.values).items():
            if isinstance(value, int | float) and not isinstance(value, bool):
                found[key].append(float(value))
    return {
        key: np.array(values)
        for key, values in found.items()
        if len(values) == len(rows) and len(set(values)) > 1
    }


def bins(values: np.ndarray) -> list[Bin]:
    """The bins of one varied scalar: one per value up to :data:`MAX_DISTINCT` distinct
    values, else :data:`QUANTILE_BINS` between its quantiles (empty ones left out)."""
    distinct = np.unique(values)
    if len(distinct) <= MAX_DISTINCT:
        last = len(distinct) - 1
        return [Bin(float(v), float(v), i == last, values == v) for i, v in enumerate(distinct)]
    edges = np.quantile(values, np.linspace(0, 1, QUANTILE_BINS + 1))
    found = []
    for i, (lo, hi) in enumerate(itertools.pairwise(edges)):
        last = i == len(edges) - 2
        members = (values >= lo) & ((values < hi) | last)
        if members.any():
            found.append(Bin(float(lo), float(hi), last, members))
    return found


def binned_lines(rows: list[RunRow], keys: list[str]) -> list[str]:
    """A :func:`rate_line` per bin (:func:`bins`) of each varied scalar in ``keys``."""
    values = scalar_values(rows)
    lines = []
    for key in keys:
        if key in values:
            for found in bins(values[key]):
                members = [row for row, inside in zip(rows, found.members, strict=True) if inside]
                lines.append("  " + rate_line(found.label(key), members))
    return lines


def report_text(
    name: str,
    rows: list[RunRow],
    grid_keys: list[str],
    wall_s: float,
    executor: str,
    sample_keys: Sequence[str],
    plotted: Sequence[str],
) -> str:
    """The campaign's table for people: the overall rate, a rate per value of each grid key
    and per bin (:func:`bins`) of each sampled scalar in ``sample_keys``, the causes, each
    failure with its replay commands, and what ``success.png`` shows: ``plotted``, the keys
    :func:`plot_success` drew (none: the figure was not written, and the table says so)."""
    lines = [f"campaign {name}: {len(rows)} lockstep runs in {wall_s:.0f} s ({executor})"]
    lines.append(rate_line("success (grasped, delivered, released, landed)", rows))
    for key, by_value in groups(rows, grid_keys).items():
        for value, members in by_value.items():
            lines.append("  " + rate_line(f"{key} = {value}", members))
    lines += binned_lines(rows, [k for k in sample_keys if k not in grid_keys])
    causes = Counter(r.cause for r in rows if not r.success)
    if causes:
        lines.append("causes of the runs that did not succeed")
        lines += [f"  {count:5d}  {cause}" for cause, count in causes.most_common()]
        lines.append("failures (replay in lockstep, or in real time with Rerun)")
        for row in [r for r in rows if not r.success][:20]:
            lines.append(f"  run {row.run} ({row.cause}): {row.outcome}")
            lines.append(f"    lockstep:  {row.replay}")
            lines.append(f"    real time: {row.replay_real_time}")
        more = len(causes) and sum(causes.values()) - 20
        if more > 0:
            lines.append(f"  … {more} more in runs.csv")
    reactions = [r.reaction_p95_s for r in rows if r.reaction_p95_s is not None]
    if reactions:
        lines.append(f"reaction p95 over runs: median {np.median(reactions):.2f} s, "
                     f"max {max(reactions):.2f} s")  # fmt: skip
    shifts = [r.shift_reaction_p95_s for r in rows if r.shift_reaction_p95_s is not None]
    if shifts:
        lines.append(f"guidance shift reaction p95 over runs: median {np.median(shifts):.2f} s, "
                     f"max {max(shifts):.2f} s")  # fmt: skip
    if plotted:
        lines.append(f"success.png: success rate against {', '.join(plotted)}")
    else:
        lines.append("no success.png: no scalar value varied across the runs")
    return "\n".join(lines)


def write_csv(rows: list[RunRow], path: Path) -> None:
    """One line per run, every field of :class:`RunRow` and each varied value in a column."""
    dicts = rows_as_dicts(rows)
    keys = sorted({k for r in rows for k in json.loads(r.values)})
    for d in dicts:
        values = json.loads(d["values"])
        d.update({k: json.dumps(values.get(k)) for k in keys})
    fields = list(dicts[0]) if dicts else ["run"]
    with path.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=fields)
        writer.writeheader()
        writer.writerows(dicts)


def plot_success(rows: list[RunRow], path: Path) -> list[str]:
    """Success rate with its 95 % interval against each varied scalar value, in the bins of
    :func:`bins`; returns the keys plotted (none: nothing varied, no figure written, and one
    an earlier campaign left at ``path`` removed)."""
    values = scalar_values(rows)
    if not values:
        path.unlink(missing_ok=True)
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = np.array([row.success for row in rows])
    keys = list(values)
    figure, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3.2), squeeze=False)
    for axis, key in zip(axes[0], keys, strict=True):
        centres, rates, errors = [], [], []
        for found in bins(values[key]):
            n, k = int(found.members.sum()), int(ok[found.members].sum())
            low, high = wilson_interval(k, n)
            centres.append(found.centre)
            rates.append(k / n)
            errors.append((max(0.0, k / n - low), max(0.0, high - k / n)))
        axis.errorbar(centres, rates, yerr=np.array(errors).T, fmt="o-", capsize=3)
        axis.set_ylim(-0.05, 1.05)
        axis.set_xlabel(key)
        axis.set_ylabel("success rate")
        axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return keys
