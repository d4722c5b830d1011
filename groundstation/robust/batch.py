"""The paper's robustness batch (Sec. VI-B): 16 start positions × 3 UGV speeds = 48 cases.

Each case is a mission (the paperclip flight, by default ``flight_1``) with the UGV speed and
the drone's start position replaced; it is planned from scratch (the UGV driven up to speed
for 2 s, its payload forecast, :class:`~groundstation.plan.planner.GraspPlanner`), the LQR
is solved along the plan, and :func:`~.analysis.analyze_reference` gives ρ* and the
Monte-Carlo worst. Cases run in worker processes; a callback reports each finished case.

Within a process the planner (its transcription and compiled functions) is built once per
task, which all 48 cases share (speed and start enter only the forecast and the initial
state), and each case's multiplier search starts where the previous case's ended. BLAS
runs single-threaded in the cases: the analysis makes many small matrix products, which a
multi-threaded BLAS on a shared two-core machine made 3 to 7 times slower.

The paper's figure of the 16 start positions is not reproducible here; we put them evenly
on an ellipse round the paperclip (semi-axes 1.6 m along x and 2.2 m along y, centred on
it, 1.1 m above the floor), which keeps every start 0.7–0.8 m outside the track.
"""

import ctypes
import functools
import json
import logging
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from groundstation.config.mission_file import Mission
from groundstation.errors import HookgraspError
from groundstation.executors import check_executor, run_tasks
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan.planner import GraspPlanner
from groundstation.plan.problem import GraspTask
from groundstation.robust.analysis import AnalysisSettings, analyze_reference
from groundstation.stages import plan_scenario

log = logging.getLogger(__name__)

PAPER_SPEEDS = (0.6, 0.8, 1.0)
"""UGV speeds of the batch [m/s] (paper Sec. VI-B)."""
HOOK_RADIUS = 0.023
"""Radius of the authors' hook [m] (paper Sec. VI-B)."""


def paper_start_positions(
    count: int = 16, semi_axes: tuple[float, float] = (1.6, 2.2), height: float = 1.1
) -> tuple[tuple[float, float, float], ...]:
    """``count`` drone start positions [m] evenly on an ellipse round the paperclip."""
    angles = 2 * np.pi * np.arange(count) / count
    return tuple(
        (float(semi_axes[0] * np.cos(a)), float(semi_axes[1] * np.sin(a)), height) for a in angles
    )


@dataclass(frozen=True)
class BatchCase:
    """One case of the batch."""

    index: int
    speed_m_s: float
    """UGV reference speed [m/s]."""
    start_position_m: tuple[float, float, float]
    """Drone start position [m, inertial]."""

    def mission(self, base: Mission) -> Mission:
        """``base`` with this case's UGV speed and drone start."""
        return replace(
            base,
            name=f"{base.name}_case{self.index:02d}",
            ugv=replace(base.ugv, speed_m_s=self.speed_m_s),
            drone_start=replace(base.drone_start, position_m=self.start_position_m),
        )


def paper_cases(
    speeds: Sequence[float] = PAPER_SPEEDS,
    positions: Sequence[tuple[float, float, float]] | None = None,
) -> tuple[BatchCase, ...]:
    """The 48 cases (speed-major order)."""
    positions = positions or paper_start_positions()
    return tuple(
        BatchCase(i * len(positions) + j, float(v), tuple(p))
        for i, v in enumerate(speeds)
        for j, p in enumerate(positions)
    )


@dataclass(frozen=True)
class CaseResult:
    """What one case gave; ``error`` says why a case has no bound."""

    case: BatchCase
    radius_m: float | None
    """ρ* [m]."""
    monte_carlo_m: float | None
    """Worst Monte-Carlo hook error at the grasp [m]."""
    grasp_time_s: float | None
    plan_time_s: float
    """Planning and LQR wall time [s]."""
    bound_time_s: float
    """Wall time of the bound (LFT + route) [s]."""
    case_time_s: float
    """Wall time of the whole case [s]."""
    error: str | None = None
    monte_carlo_time_s: float = 0.0
    """Wall time of the Monte-Carlo flights [s]."""

    @property
    def ratio(self) -> float | None:
        if self.radius_m is None or self.monte_carlo_m is None:
            return None
        return self.monte_carlo_m / self.radius_m


_PLANNERS: dict[str, GraspPlanner] = {}
"""Planners built in this process, by task (one serves every case of a batch)."""
_WARM_START: dict[str, np.ndarray] = {}
"""The last multiplier search point of this process."""


def single_threaded_blas() -> bool:
    """Limit the OpenBLAS libraries loaded in this process to one thread (best effort;
    True if one was found). See the module docstring."""
    found = False
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line.lower()}
    except OSError:
        return False
    for path in sorted(paths):
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for name in (
            "scipy_openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads",
            "openblas_set_num_threads64_",
            "openblas_set_num_threads",
        ):
            setter = getattr(library, name, None)
            if setter is not None:
                setter(1)
                found = True
                break
    return found


def _planner(task: GraspTask, model: HookedQuadrotor) -> GraspPlanner:
    key = repr((task, model.params))
    planner = _PLANNERS.get(key)
    if planner is None:
        planner = _PLANNERS[key] = GraspPlanner(task, model.params)
    return planner


def analyze_case(base: Mission, case: BatchCase, settings: AnalysisSettings) -> CaseResult:
    """Plan, solve the LQR and analyze one case; planner or analysis failures become
    ``error`` (the batch goes on)."""
    single_threaded_blas()
    started = time.perf_counter()
    mission = case.mission(base)
    model = HookedQuadrotor()
    try:
        made = plan_scenario(mission, _planner(GraspTask.from_mission(mission), model))
        if not made.plan.success:
            raise HookgraspError(f"planner: {made.plan.status.name}: {made.plan.message}")
        reference, schedule = made.reference, made.schedule
        plan_time = time.perf_counter() - started
        result = analyze_reference(
            model, reference, schedule, settings, start=_WARM_START.get("last")
        )
    except HookgraspError as error:
        elapsed = time.perf_counter() - started
        log.warning("case %d failed: %s", case.index, error)
        return CaseResult(case, None, None, None, elapsed, 0.0, elapsed, str(error))
    if result.search_point is not None:
        _WARM_START["last"] = result.search_point
    return CaseResult(
        case=case,
        radius_m=result.radius,
        monte_carlo_m=result.monte_carlo_worst,
        grasp_time_s=result.grasp_time,
        plan_time_s=plan_time,
        bound_time_s=result.bound_time,
        case_time_s=time.perf_counter() - started,
        monte_carlo_time_s=0.0 if result.monte_carlo is None else result.monte_carlo.solve_time,
    )


@dataclass(frozen=True)
class BatchResult:
    """All cases of a batch and the figures the paper reports."""

    cases: tuple[CaseResult, ...]
    wall_time_s: float

    @property
    def solved(self) -> tuple[CaseResult, ...]:
        return tuple(c for c in self.cases if c.radius_m is not None)

    @property
    def rho_max_m(self) -> float | None:
        """The largest ρ* over the cases [m] (the paper: 0.968 cm)."""
        return max((c.radius_m for c in self.solved), default=None)

    @property
    def mc_max_m(self) -> float | None:
        """The largest Monte-Carlo hook error over the cases [m]."""
        values = [c.monte_carlo_m for c in self.solved if c.monte_carlo_m is not None]
        return max(values, default=None)

    @property
    def median_case_s(self) -> float | None:
        """Median wall time of a case [s]."""
        return statistics.median(c.case_time_s for c in self.cases) if self.cases else None

    def table(self, hook_radius: float = HOOK_RADIUS) -> str:
        """A text table, one row per case, and the summary against the hook radius."""
        head = (
            f"{'case':>4} {'v [m/s]':>7} {'start [m]':>20} {'t_g [s]':>7} {'rho* [cm]':>9} "
            f"{'MC [cm]':>8} {'MC/rho':>6} {'plan [s]':>8} {'bound [s]':>9} {'MC [s]':>6} "
            f"{'case [s]':>8}"
        )
        lines = [head, "-" * len(head)]
        for c in self.cases:
            start = "({:+.2f}, {:+.2f}, {:.2f})".format(*c.case.start_position_m)
            if c.radius_m is None:
                lines.append(
                    f"{c.case.index:>4} {c.case.speed_m_s:>7.2f} {start:>20} failed: {c.error}"
                )
                continue
            mc = "" if c.monte_carlo_m is None else f"{100 * c.monte_carlo_m:8.3f}"
            ratio = "" if c.ratio is None else f"{c.ratio:6.3f}"
            lines.append(
                f"{c.case.index:>4} {c.case.speed_m_s:>7.2f} {start:>20} {c.grasp_time_s:>7.2f} "
                f"{100 * c.radius_m:>9.3f} {mc:>8} {ratio:>6} {c.plan_time_s:>8.1f} "
                f"{c.bound_time_s:>9.1f} {c.monte_carlo_time_s:>6.1f} {c.case_time_s:>8.1f}"
            )
        rho = self.rho_max_m
        if rho is not None:
            verdict = "inside" if rho < hook_radius else "NOT inside"
            lines.append(
                f"max rho* = {100 * rho:.3f} cm, {verdict} the hook radius "
                f"{100 * hook_radius:.1f} cm (paper: 0.968 cm); "
                f"{len(self.solved)}/{len(self.cases)} cases solved"
            )
        if self.mc_max_m is not None:
            lines.append(f"max Monte-Carlo hook error = {100 * self.mc_max_m:.3f} cm")
        ratios = [c.ratio for c in self.solved if c.ratio is not None]
        if ratios:
            lines.append(
                f"MC/rho*: max {max(ratios):.3f}, median {statistics.median(ratios):.3f}; "
                f"median case {self.median_case_s:.1f} s, wall {self.wall_time_s:.0f} s"
            )
        return "\n".join(lines)

    def to_json(self) -> str:
        """The batch as JSON: ``cases``, ``rho_max_m``, ``mc_max_m``, ``median_case_s``."""
        return json.dumps(
            {
                "cases": [
                    {
                        "index": c.case.index,
                        "speed_m_s": c.case.speed_m_s,
                        "start_position_m": list(c.case.start_position_m),
                        "grasp_time_s": c.grasp_time_s,
                        "rho_m": c.radius_m,
                        "mc_m": c.monte_carlo_m,
                        "ratio": c.ratio,
                        "plan_time_s": c.plan_time_s,
                        "bound_time_s": c.bound_time_s,
                        "monte_carlo_time_s": c.monte_carlo_time_s,
                        "case_time_s": c.case_time_s,
                        "error": c.error,
                    }
                    for c in self.cases
                ],
                "rho_max_m": self.rho_max_m,
                "mc_max_m": self.mc_max_m,
                "median_case_s": self.median_case_s,
            }
        )


def run_batch(
    base: Mission,
    cases: Sequence[BatchCase],
    settings: AnalysisSettings | None = None,
    progress: Callable[[int, int, CaseResult], None] | None = None,
    workers: int | None = None,
    executor: str = "local",
    address: str | None = None,
) -> BatchResult:
    """Analyze ``cases`` of ``base``: in this process (``workers`` 1, local), else on
    ``workers`` processes (this machine's cores if None) or a Ray cluster at ``address``
    (:mod:`groundstation.executors`).

    ``progress(done, total, result)`` is called in this process as each case finishes; the
    results come back in case order.
    """
    settings = settings or AnalysisSettings()
    started = time.perf_counter()
    results: dict[int, CaseResult] = {}
    workers = check_executor(executor, workers, address)
    if executor == "local" and workers == 1:
        finished = ((case, analyze_case(base, case, settings)) for case in cases)
    else:
        job = functools.partial(analyze_case, base, settings=settings)
        finished = run_tasks(job, cases, executor=executor, workers=workers, address=address)
    for case, result in finished:
        results[case.index] = result
        if progress is not None:
            progress(len(results), len(cases), result)
    ordered = tuple(results[c.index] for c in cases)
    return BatchResult(ordered, time.perf_counter() - started)
