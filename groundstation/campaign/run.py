"""``groundstation campaign``: expand a campaign, fly it, and write what it found.

The directory gets ``runs.jsonl`` (each run's row as soon as it is done, so an interrupted
campaign keeps what it flew), ``runs.csv`` (one line per run, in run order), ``summary.json``
(the figures of :class:`CampaignResult`), ``success.png`` (success against each varied scalar
value; not written when none varied, which the report says), and each run's mission file and
flight log under ``missions/`` and ``logs/``.
"""

import json
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from groundstation.campaign.report import plot_success, report_text, wilson_interval, write_csv
from groundstation.campaign.runner import RunRow, execute
from groundstation.campaign.spec import CampaignSpec


@dataclass(frozen=True)
class CampaignResult:
    """A finished campaign's rows and figures."""

    name: str
    rows: list[RunRow]
    wall_s: float
    executor: str
    directory: Path
    grid_keys: list[str]
    sample_keys: list[str]
    plotted: list[str]
    """The keys ``success.png`` shows (none: it was not written)."""

    def as_dict(self) -> dict:
        """The figures ``--json`` prints."""
        runs = len(self.rows)
        succeeded = sum(r.success for r in self.rows)
        lo, hi = wilson_interval(succeeded, runs)
        return {
            "name": self.name,
            "runs": runs,
            "succeeded": succeeded,
            "handled": sum(r.handled for r in self.rows),
            "success_rate": succeeded / runs if runs else None,
            "success_ci95": [lo, hi],
            "causes": dict(Counter(r.cause for r in self.rows if not r.success)),
            "wall_s": self.wall_s,
            "runs_per_hour": 3600 * runs / self.wall_s if self.wall_s > 0 else None,
            "executor": self.executor,
            "directory": str(self.directory),
        }

    def report(self) -> str:
        """The table for people (:func:`~groundstation.campaign.report.report_text`)."""
        return report_text(
            self.name, self.rows, self.grid_keys, self.wall_s, self.executor,
            self.sample_keys, self.plotted,
        )  # fmt: skip


def _progress_bar(stream) -> Callable[[int, int, RunRow], None]:
    started = time.perf_counter()

    def show(done: int, total: int, row: RunRow) -> None:
        elapsed = time.perf_counter() - started
        eta = elapsed / done * (total - done)
        width = 30
        bar = "#" * round(width * done / total) + "." * (width - round(width * done / total))
        print(f"\r[{bar}] {done}/{total} runs, last: {row.cause:<18.18s} ETA {eta:5.0f} s",
              end="" if done < total else "\n", file=stream, flush=True)  # fmt: skip

    return show


def run_campaign(
    spec: CampaignSpec,
    directory: Path,
    *,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress_stream=None,
) -> CampaignResult:
    """Fly ``spec`` (module docstring); a progress bar on ``progress_stream`` if given."""
    runs = spec.expand()
    directory.mkdir(parents=True, exist_ok=True)
    bar = None if progress_stream is None else _progress_bar(progress_stream)
    journal = (directory / "runs.jsonl").open("w")

    def progress(done: int, total: int, row: RunRow) -> None:
        journal.write(json.dumps(asdict(row)) + "\n")
        journal.flush()
        if bar is not None:
            bar(done, total, row)

    try:
        rows, wall = execute(
            runs, directory, executor=executor, workers=workers, address=address,
            progress=progress,
        )  # fmt: skip
    finally:
        journal.close()
    write_csv(rows, directory / "runs.csv")
    plotted = plot_success(rows, directory / "success.png")
    result = CampaignResult(
        spec.name, rows, wall, executor, directory, list(spec.grid), list(spec.sample), plotted
    )
    (directory / "summary.json").write_text(json.dumps(result.as_dict(), indent=2))
    return result
