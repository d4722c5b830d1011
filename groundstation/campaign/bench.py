"""``groundstation bench campaign``: what a campaign costs here, and how it scales.

The same lockstep runs (the default mission, seeds 0 … runs − 1) on one worker and then on
as many workers as the machine has cores (at least two): runs per hour of each, their
ratio, each run's simulated over wall-clock time and the peak memory of a worker process.
Lockstep runs are deterministic, so both passes fly exactly the same missions and only the
wall-clock time differs (the check ``same_results`` says so).
"""

import os
import statistics
import tempfile
from collections.abc import Callable
from pathlib import Path

from groundstation.campaign.runner import execute
from groundstation.campaign.spec import seeds_campaign


def bench_campaign(runs: int = 2, progress: Callable[[str], None] | None = None) -> dict:
    """Fly ``runs`` lockstep missions on 1 and on N workers; the figures of the module."""
    runs = max(1, runs)
    spec = seeds_campaign("rough_terrain", runs * 2)
    missions = spec.expand()
    wide = max(2, os.cpu_count() or 1)
    passes = {}
    with tempfile.TemporaryDirectory() as scratch:
        for workers, chosen in ((1, missions[:runs]), (wide, missions)):
            if progress is not None:
                progress(f"{len(chosen)} lockstep runs on {workers} worker(s)")
            rows, wall = execute(chosen, Path(scratch) / f"w{workers}", workers=workers)
            passes[workers] = (rows, wall)
    one_rows, one_wall = passes[1]
    wide_rows, wide_wall = passes[wide]
    one_rate = 3600 * len(one_rows) / one_wall
    wide_rate = 3600 * len(wide_rows) / wide_wall
    speedups = [r.speedup_over_real_time for r in one_rows + wide_rows if r.speedup_over_real_time]
    memory = [r.max_rss_mb for r in one_rows + wide_rows]
    same = [r.outcome for r in one_rows] == [r.outcome for r in wide_rows[: len(one_rows)]]
    return {
        "mission": "rough_terrain",
        "runs_per_pass": {"1": len(one_rows), str(wide): len(wide_rows)},
        "runs_per_hour_1_worker": one_rate,
        f"runs_per_hour_{wide}_workers": wide_rate,
        "ratio": wide_rate / one_rate,
        "speedup_over_real_time": {
            "min": min(speedups), "median": statistics.median(speedups), "max": max(speedups),
        },
        "max_rss_mb_per_worker": max(memory),
        "same_results": same,
        "succeeded": sum(r.success for r in wide_rows),
    }  # fmt: skip
