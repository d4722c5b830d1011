"""``groundstation bench campaign``: what a campaign costs here, and how it scales.

The same lockstep runs (the default mission, seeds 0 … n − 1, with n the runs asked for
rounded up to a multiple of the wide pass's workers, so that no worker idles there) fly on
one worker and then on as many workers as the machine has cores (at least two): runs per
hour of each, their ratio, each run's simulated over wall-clock time and the peak resident
memory of a worker process (``ru_maxrss`` at the end of each run: a worker's high-water
mark over every run it flew so far, not a figure per run). Lockstep runs are deterministic,
so both passes fly exactly the same missions and only the wall-clock time differs (the
check ``same_results`` says so).
"""

import math
import os
import statistics
import tempfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from groundstation.campaign.runner import RunRow, execute
from groundstation.campaign.spec import seeds_campaign
from groundstation.config.mission_file import DEFAULT_MISSION

WALL_CLOCK_FIELDS = (
    "wall_s", "speedup_over_real_time", "max_rss_mb", "log", "replay", "replay_real_time",
)  # fmt: skip
"""Fields of a :class:`RunRow` that differ between two passes of the same run."""


def same_run(row: RunRow) -> dict:
    """``row`` without its wall-clock and file fields: equal for the same lockstep run."""
    fields = asdict(row)
    for name in WALL_CLOCK_FIELDS:
        fields.pop(name)
    return fields


def bench_campaign(runs: int = 2, progress: Callable[[str], None] | None = None) -> dict:
    """Fly the same lockstep missions on 1 and on N workers; the figures of the module."""
    wide = max(2, os.cpu_count() or 1)
    count = wide * math.ceil(max(1, runs) / wide)
    missions = seeds_campaign(DEFAULT_MISSION, count).expand()
    passes = {}
    with tempfile.TemporaryDirectory() as scratch:
        for workers in (1, wide):
            if progress is not None:
                progress(f"{count} lockstep runs on {workers} worker(s)")
            passes[workers] = execute(missions, Path(scratch) / f"w{workers}", workers=workers)
    one_rows, one_wall = passes[1]
    wide_rows, wide_wall = passes[wide]
    one_rate = 3600 * count / one_wall
    wide_rate = 3600 * count / wide_wall
    rows = one_rows + wide_rows
    speedups = [r.speedup_over_real_time for r in rows if r.speedup_over_real_time]
    memory = [r.max_rss_mb for r in rows if not math.isnan(r.max_rss_mb)]
    return {
        "mission": DEFAULT_MISSION,
        "runs_per_pass": count,
        "seeds": [r.seed for r in one_rows],
        "runs_per_hour_1_worker": one_rate,
        f"runs_per_hour_{wide}_workers": wide_rate,
        "ratio": wide_rate / one_rate,
        "speedup_over_real_time": {
            "min": min(speedups), "median": statistics.median(speedups), "max": max(speedups),
        } if speedups else None,
        "worker_peak_rss_mb": max(memory, default=None),
        "same_results": [same_run(r) for r in one_rows] == [same_run(r) for r in wide_rows],
        "succeeded": sum(r.success for r in wide_rows),
    }  # fmt: skip
