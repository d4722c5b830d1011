"""``groundstation campaign``: expand a campaign, fly it, and write what it found.

The directory gets ``runs.jsonl`` (each run's row as soon as it is done, so an interrupted
campaign keeps what it flew), ``runs.csv`` (one line per run, in run order), ``summary.json``
(the figures of :class:`CampaignResult`), ``success.png`` (success against each varied scalar
value; not written when none varied, which the report says), and each run's mission file and
flight log under ``missions/`` and ``logs/``. A directory that holds an earlier campaign's
results is refused (:class:`CampaignExistsError`) unless told to replace them, which removes
them before the first run flies.
"""

import json
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from groundstation.campaign.report import plot_success, report_text, wilson_interval, write_csv
from groundstation.campaign.runner import RunRow, execute, run_files
from groundstation.campaign.spec import CampaignSpec
from groundstation.errors import HookgraspError

RESULT_FILES = ("runs.jsonl", "runs.csv", "summary.json", "success.png")
"""What a campaign writes at the top of its directory."""


class CampaignExistsError(HookgraspError, FileExistsError):
    """The directory a campaign was told to write holds an earlier campaign's results."""


def earlier_results(directory: Path) -> list[Path]:
    """The files an earlier campaign wrote in ``directory``: :data:`RESULT_FILES`, then each
    run's (:func:`~groundstation.campaign.runner.run_files`)."""
    found = [directory / name for name in RESULT_FILES if (directory / name).is_file()]
    return found + run_files(directory)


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
    overwrite: bool = False,
) -> CampaignResult:
    """Fly ``spec`` (module docstring); a progress bar on ``progress_stream`` if given.

    Raises
    ------
    CampaignExistsError
        If ``directory`` holds an earlier campaign's results (:func:`earlier_results`) and
        not ``overwrite``; nothing is then written. With ``overwrite`` they are removed.
    """
    runs = spec.expand()
    earlier = earlier_results(directory)
    if earlier and not overwrite:
        raise CampaignExistsError(
            f"--out {directory}: {earlier[0]} exists (an earlier campaign's results); give "
            "another directory, or --overwrite to replace them"
        )
    for path in earlier:
        path.unlink()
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
