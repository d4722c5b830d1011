"""What a campaign found: success rates with confidence intervals, causes, replay commands,
a CSV of every run and plots of success against the varied values."""

import csv
import json
import math
from collections import Counter, defaultdict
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


def report_text(
    name: str, rows: list[RunRow], grid_keys: list[str], wall_s: float, executor: str
) -> str:
    """The campaign's table for people."""
    lines = [f"campaign {name}: {len(rows)} lockstep runs in {wall_s:.0f} s ({executor})"]
    lines.append(rate_line("success (grasped, delivered, released, landed)", rows))
    for key, by_value in groups(rows, grid_keys).items():
        for value, members in by_value.items():
            lines.append("  " + rate_line(f"{key} = {value}", members))
    causes = Counter(r.cause for r in rows if not r.success)
    if causes:
        lines.append("causes of the runs that did not succeed")
        lines += [f"  {count:5d}  {cause}" for cause, count in causes.most_common()]
        lines.append("failures (replay with the command)")
        for row in [r for r in rows if not r.success][:20]:
            lines.append(f"  run {row.run} ({row.cause}): {row.outcome}")
            lines.append(f"    {row.replay}")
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
    """Success rate with its 95 % interval against each varied scalar value (binned for a
    sample); returns the keys plotted (none: no figure written)."""
    scalars: dict[str, list[tuple[float, bool]]] = defaultdict(list)
    for row in rows:
        for key, value in json.loads(row.values).items():
            if isinstance(value, int | float) and not isinstance(value, bool):
                scalars[key].append((float(value), row.success))
    keys = [k for k, pairs in scalars.items() if len({v for v, _ in pairs}) > 1]
    if not keys:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3.2), squeeze=False)
    for axis, key in zip(axes[0], keys, strict=True):
        values = np.array([v for v, _ in scalars[key]])
        ok = np.array([s for _, s in scalars[key]])
        distinct = np.unique(values)
        edges = distinct if len(distinct) <= 8 else np.quantile(values, np.linspace(0, 1, 7))
        centres, rates, errors = [], [], []
        for i, lo in enumerate(edges if len(distinct) <= 8 else edges[:-1]):
            if len(distinct) <= 8:
                members = values == lo
                centre = lo
            else:
                hi = edges[i + 1]
                members = (values >= lo) & ((values < hi) | (i == len(edges) - 2))
                centre = 0.5 * (lo + hi)
            n, k = int(members.sum()), int(ok[members].sum())
            if n == 0:
                continue
            low, high = wilson_interval(k, n)
            centres.append(centre)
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
