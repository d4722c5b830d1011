"""Run a campaign's lockstep missions on this machine's cores or on a Ray cluster.

Each run (:class:`~groundstation.campaign.spec.RunSpec`) is one
:func:`~groundstation.campaign.lockstep.run_lockstep` in a worker process: its mission file
and log go to the campaign's directory, and it comes back as one :class:`RunRow`, with the
exact commands that replay it (in lockstep, and in real time with ``--rerun``). Lockstep
runs are deterministic, so the executor (:mod:`groundstation.executors`: ``local``, a
process pool of ``workers``, the default, or ``ray``) changes nothing but the wall-clock
time.
"""

import functools
import json
import math
import re
import resource
import shlex
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from groundstation.campaign.lockstep import LockstepRun
from groundstation.campaign.spans import span_text
from groundstation.campaign.spec import RunSpec
from groundstation.config.mission_file import mission_to_toml
from groundstation.executors import run_tasks

CAUSES = (
    ("refused", r"refused before take-off|ended before take-off"),
    ("release failed", r"release failed|release not done"),
    ("landing not confirmed", r"landing not confirmed"),
    ("no plan", r"no plan to fly|plan \d+ failed|no grasp node"),
    ("missed the grasp", r"ended without a grasp"),
    ("payload dropped", r"fell off the hook"),
    ("payload off the UGV", r"fell off the trailer"),
    ("tracking alarm", r"tracking error"),
    ("link lost", r"link lost|link is closed|connection lost"),
    ("mocap lost", r"without a drone pose|mocap"),
    ("geofence", r"geofence"),
    ("hold timeout", r"held for longer"),
    ("take-off", r"not at the start pose"),
)
"""Cause of a run that did not succeed, by the first pattern its outcome matches."""


@dataclass(frozen=True)
class RunRow:
    """One run's result: its parameters, what happened and how to replay it."""

    run: int
    seed: int
    values: str
    """The varied campaign values, as JSON."""
    success: bool
    """Grasped, delivered, released (set down, the hook backed out) and the landing
    confirmed."""
    handled: bool
    """Not a success, but handled: refused before take-off with a reason, or the payload
    fell off the UGV before the grasp without the drone touching it, and the mission
    landed (:func:`handled_by_station`)."""
    grasped: bool
    delivered: bool
    released: bool
    landed: bool
    cause: str
    """``success``, or the cause of :data:`CAUSES` (``other`` if none matches)."""
    outcome: str
    hook_error_at_grasp_m: float | None
    delivery_error_m: float | None
    reaction_p50_s: float | None
    reaction_p95_s: float | None
    """None: nothing measured (no grasp, no delivery, no replan flown)."""
    replans: int
    simulated_s: float | None
    wall_s: float | None
    speedup_over_real_time: float | None
    max_rss_mb: float
    """Peak resident memory of the worker process so far [MB]."""
    log: str
    replay: str
    """The command that flies this run again, in lockstep (:func:`replay_command`)."""
    replay_real_time: str
    """The command that flies it in real time against ``sim_bridge``, shown in Rerun, with
    the knobs that path cannot take named in a trailing comment
    (:func:`real_time_replay_command`)."""
    miss_along_m: float | None = None
    miss_across_m: float | None = None
    miss_up_m: float | None = None
    """The cup against the loop at the planned grasp, in the loop's frame [m]
    (:class:`groundstation.mission.miss.LoopMiss`)."""
    payload_touched_before_grasp_s: float | None = None
    """How long before the planned grasp the drone first touched the payload in the world [s]
    (negative: after it; None: never, or no grasp planned)."""
    shift_reaction_p95_s: float | None = None
    """Terminal guidance's shifts: measurement to the drone, p95 [s]
    (:class:`groundstation.mission.report.MissionSummary`); None: no shift sent."""
    grasp_attempts: int = 1
    """Attempts at the grasp flown (a miss tried again)."""


EARLY_TOUCH_S = 0.15
"""A miss whose hook or rod touched the payload this long or longer before the planned grasp
is counted as a strike [s]: at the planned approach speeds the hook is then still 3–15 cm
short of the loop, on the ring's rim or the payload's post rather than in the loop."""


def handled_by_station(summary) -> bool:
    """A mission nobody could have flown, and the station said so and landed: refused before
    take-off, or the payload off the UGV's trailer before the grasp with no touch of the
    drone's before it (the world's contacts; without them, not handled)."""
    if summary.outcome.startswith("refused before take-off"):
        return True
    lost = summary.payload_left_trailer_s
    if lost is None or summary.contacts is None or not summary.landed:
        return False
    return not any(c["on_payload"] and c["first_s"] <= lost for c in summary.contacts)


def cause_of(
    outcome: str, success: bool, grasped: bool, touched_before_s: float | None = None
) -> str:
    """The cause of a run that was not a success (:data:`CAUSES`); ``touched_before_s``:
    how long before the planned grasp the drone first touched the payload [s]."""
    if success:
        return "success"
    for cause, pattern in CAUSES:
        if re.search(pattern, outcome):
            if cause == "missed the grasp" and (touched_before_s or 0.0) >= EARLY_TOUCH_S:
                return "missed: struck the payload before the grasp"
            return cause
    if grasped and "delivered" not in outcome:
        return "not delivered"
    return "other"


def _fault_options(faults: LockstepRun) -> list[str]:
    """The options of the faults both the lockstep and the real-time ``--sim`` fly."""
    words = ["--radio-loss", repr(faults.radio_loss)]  # repr: the exact float again
    words += ["--radio-latency", repr(faults.radio_latency_s)]
    if faults.radio_bit_errors:
        words += ["--radio-bit-errors", repr(faults.radio_bit_errors)]
    for span in faults.mocap_dropouts:
        words += ["--mocap-dropout", span_text(span)]
    for span in faults.radio_blackouts:
        words += ["--radio-blackout", span_text(span)]
    return [*words, "--guidance-window", repr(faults.guidance_window_s)]


def _lockstep_only(faults: LockstepRun) -> list[tuple[str, float]]:
    """The options of ``faults`` only the lockstep flies (``--sim`` in real time refuses
    them): the NatNet rate and the model mismatch, where they differ from the default."""
    nominal = LockstepRun()
    knobs = (
        ("--mocap-rate", "natnet_rate_hz"),
        ("--truth-inertia-scale", "inertia_scale"),
        ("--truth-friction-scale", "friction_scale"),
        ("--truth-ugv-speed-scale", "ugv_speed_scale"),
    )
    return [
        (flag, getattr(faults, name))
        for flag, name in knobs
        if getattr(faults, name) != getattr(nominal, name)
    ]


def replay_command(run: RunSpec, mission_file: Path, log: Path) -> str:
    """The ``groundstation mission --sim --lockstep`` command of ``run``."""
    faults = run.run
    words = ["groundstation", "mission", str(mission_file), "--sim", "--lockstep"]
    words += ["--seed", str(run.seed), "--log", str(log), "--overwrite"]
    words += _fault_options(faults)
    for flag, value in _lockstep_only(faults):
        words += [flag, repr(value)]
    return shlex.join(words)


def real_time_replay_command(run: RunSpec, mission_file: Path, log: Path) -> str:
    """The ``groundstation mission --sim --rerun`` command of ``run``: the same mission file,
    seed and faults in real time against ``sim_bridge``, logged beside ``log`` (``_realtime``
    after its stem) and shown in Rerun. The knobs only the lockstep flies (the NatNet rate,
    the model mismatch) are left out and named in a trailing shell comment; the clock is
    real, so the run is not the lockstep's to the bit."""
    words = ["groundstation", "mission", str(mission_file), "--sim", "--seed", str(run.seed)]
    words += ["--log", str(log.with_name(f"{log.stem}_realtime{log.suffix}")), "--overwrite"]
    words += [*_fault_options(run.run), "--rerun"]
    command = shlex.join(words)
    left_out = _lockstep_only(run.run)
    if left_out:
        knobs = ", ".join(f"{flag} {value!r}" for flag, value in left_out)
        command += f"  # left out, lockstep only: {knobs}"
    return command


RUN_FILES = ("missions/run_*", "logs/run_*")
"""What runs leave in a campaign's directory (patterns): each run's mission file and logs,
with what lies beside a log (the world log; a replay's log and figure)."""


def run_files(directory: Path) -> list[Path]:
    """The files of :data:`RUN_FILES` in ``directory``, sorted."""
    found = (path for pattern in RUN_FILES for path in directory.glob(pattern))
    return sorted(path for path in found if path.is_file())


def run_one(run: RunSpec, directory: str) -> RunRow:
    """Fly ``run`` in lockstep with its files under ``directory`` (a worker's task)."""
    import logging

    from groundstation.campaign.lockstep import run_lockstep

    logging.getLogger().setLevel(logging.ERROR)  # a worker's log lines would bury the bar
    folder = Path(directory)
    (folder / "missions").mkdir(parents=True, exist_ok=True)
    (folder / "logs").mkdir(parents=True, exist_ok=True)
    mission_file = folder / "missions" / f"run_{run.index:05d}.toml"
    mission_file.write_text(mission_to_toml(run.mission))
    log = folder / "logs" / f"run_{run.index:05d}.mcap"
    summary = run_lockstep(run.mission, log, run.run)
    success = summary.grasped and summary.delivered and summary.released and summary.landed
    handled = handled_by_station(summary)
    touched = summary.payload_touched_before_grasp_s()
    cause = cause_of(summary.outcome, success, summary.grasped, touched)
    if cause == "payload off the UGV" and not handled:
        cause = "payload knocked off the UGV"
    return RunRow(
        run=run.index,
        seed=run.seed,
        values=json.dumps(run.values),
        success=success,
        handled=handled,
        grasped=summary.grasped,
        delivered=summary.delivered,
        released=summary.released,
        landed=summary.landed,
        cause=cause,
        outcome=summary.outcome,
        hook_error_at_grasp_m=summary.hook_error_at_grasp_m,
        delivery_error_m=summary.delivery_error_m,
        reaction_p50_s=summary.reaction_p50_s,
        reaction_p95_s=summary.reaction_p95_s,
        replans=summary.replans,
        simulated_s=summary.simulated_s,
        wall_s=summary.wall_s,
        speedup_over_real_time=summary.speedup_over_real_time,
        max_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        log=str(log),
        replay=replay_command(run, mission_file, log),
        replay_real_time=real_time_replay_command(run, mission_file, log),
        **{f"miss_{k}_m": v for k, v in (summary.miss_at_grasp_m or {}).items()},
        payload_touched_before_grasp_s=touched,
        shift_reaction_p95_s=summary.shift_reaction_p95_s,
        grasp_attempts=summary.grasp_attempts,
    )


def _failed_row(run: RunSpec, error: BaseException, directory: str) -> RunRow:
    """A run whose worker raised: counted, with its error as the outcome."""
    folder = Path(directory)
    mission_file = folder / "missions" / f"run_{run.index:05d}.toml"
    log = folder / "logs" / f"run_{run.index:05d}.mcap"
    return RunRow(
        run.index, run.seed, json.dumps(run.values), False, False, False, False, False, False,
        "error", f"{type(error).__name__}: {error}", None, None, None, None, 0,
        None, None, None, math.nan, "", replay_command(run, mission_file, log),
        real_time_replay_command(run, mission_file, log),
    )  # fmt: skip


def execute(
    runs: list[RunSpec],
    directory: Path,
    *,
    executor: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: Callable[[int, int, RunRow], None] | None = None,
) -> tuple[list[RunRow], float]:
    """Fly every run; return the rows in run order and the wall-clock time [s].

    Parameters
    ----------
    executor
        ``local`` (a process pool) or ``ray``.
    workers
        Processes (local) or CPUs of a local Ray instance; this machine's cores if None.
    address
        A Ray cluster's ``HOST:PORT``; a local instance if None.
    progress
        Called with (done, total, row) after each run.
    """
    stream = run_tasks(  # checks the options; the jobs start at the first row asked for
        functools.partial(run_one, directory=str(directory)),
        runs,
        executor=executor,
        workers=workers,
        address=address,
        on_error=functools.partial(_failed_row, directory=str(directory)),
    )
    directory.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    rows = []
    for _, row in stream:
        rows.append(row)
        if progress is not None:
            progress(len(rows), len(runs), row)
    return sorted(rows, key=lambda row: row.run), time.perf_counter() - started


def rows_as_dicts(rows: list[RunRow]) -> list[dict]:
    """The rows as plain dicts (for CSV and JSON)."""
    return [asdict(row) for row in rows]
