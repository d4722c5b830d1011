"""``groundstation bench plan``: cold SQP, warm replan, one real-time iteration and IPOPT on the
same transcription of a mission, measured in the same process one after another.

Timings are wall-clock on whatever machine runs them; every figure is printed with its
spread (min/median/max over the runs), and no test asserts on any of them.
"""

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from groundstation.bench.report import spread
from groundstation.config.mission_file import Mission, default_mission
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan.planner import GraspPlanner
from groundstation.plan.problem import GraspTask
from groundstation.scenario import Scenario

REPLAN_AFTER_STEPS = 20
"""Steps flown before the benchmark's replan (1 s at h = 0.05 s)."""


@dataclass
class _Runs:
    """``runs`` calls of one solve: wall-clock and processor times of this process [s], and
    every call's result."""

    times: list[float] = field(default_factory=list)
    cpu_times: list[float] = field(default_factory=list)
    results: list = field(default_factory=list)

    @property
    def last(self):
        """The last call's result (``None`` after no calls)."""
        return self.results[-1] if self.results else None


def _timed(
    function: Callable,
    runs: int,
    progress: Callable[[str], None],
    label: str,
    phases: tuple[str, ...] = (),
) -> _Runs:
    """``runs`` calls of ``function``, each timed and reported to ``progress``."""
    measured = _Runs()
    for run in range(runs):
        started, cpu_started = time.perf_counter(), time.process_time()
        result = function()
        measured.times.append(time.perf_counter() - started)
        measured.cpu_times.append(time.process_time() - cpu_started)
        measured.results.append(result)
        detail = f" ({_phase_line(result, phases)})" if phases else ""
        progress(
            f"{label}: run {run + 1}/{runs} took {measured.times[-1]:.3f} s "
            f"(cpu {measured.cpu_times[-1]:.3f} s){detail}"
        )
    return measured


PLAN_TARGETS = {"sqp_cold_s": 0.3, "sqp_warm_s": 0.05, "ratio_ipopt_over_sqp": 30.0}
"""What a plan should take here: cold SQP, warm replan [s], and IPOPT's time over the SQP's
(shown beside the measured figures; benchmarks, not tests)."""


def _phases(plans: list, names: tuple[str, ...]) -> dict[str, float]:
    """Median over runs of each named timing of the plans [s]."""
    return {
        name: statistics.median(p.timings.get(name, 0.0) for p in plans)
        for name in names
        if any(name in p.timings for p in plans)
    }


def _phase_line(plan, names: tuple[str, ...]) -> str:
    return ", ".join(f"{n} {plan.timings[n]:.3f}" for n in names if n in plan.timings)


COLD_PHASES = ("first", "search", "final", "qp", "evaluation")
"""The cold plan's timings: the first solve, the search over grasp nodes, the final solve;
and, across them, the QPs (assembly and HPIPM) and the stage functions' evaluation."""
REPLAN_PHASES = ("preparation", "sqp", "qp", "evaluation", "judge")


def bench_plan(
    mission: Mission | None = None,
    runs: int = 3,
    progress: Callable[[str], None] = print,
    ipopt_runs: int | None = None,
) -> dict:
    """Cold SQP, warm replans and IPOPT on the mission's task (default: rough terrain).

    The forecast comes from the twin, with the UGV driven up to speed first. The replans
    start 1 s later from the plan's own state there, perturbed by 3 cm and 5 cm/s: the warm
    replan (real-time iterations until solved, at most ``replan_iterations``) and a single
    real-time iteration (one QP, the paper's RTI, whose residuals say how far it is from
    solved). Every time is the median of ``runs`` runs (IPOPT: ``ipopt_runs``, default the
    same), measured in the same process one after another; the ratio is of the medians.
    """
    mission = mission or default_mission()
    ipopt_runs = runs if ipopt_runs is None else ipopt_runs
    scenario = Scenario.from_mission(mission)
    scenario.drive(2.0)
    forecast = scenario.forecast(mission.grasp.duration_s)
    start = scenario.drone_start_hook_state(HookedQuadrotor())
    progress("building the planner (compiles the stage functions on the first run)")
    started = time.perf_counter()
    planner = GraspPlanner(GraspTask.from_mission(mission))
    build_s = time.perf_counter() - started
    cold = _timed(lambda: planner.plan(forecast, start), runs, progress, "sqp cold", COLD_PHASES)
    plan = cold.last
    if not plan.success:
        return {"mission": mission.name, "status": plan.status.value, "message": plan.message}
    warm, rti = _time_replans(planner, plan, forecast, runs, progress)
    ipopt = _timed(
        lambda: planner.reference_plan(forecast, start, plan.grasp_index),
        ipopt_runs,
        progress,
        "ipopt",
    )
    return {
        "mission": mission.name,
        "horizon_nodes": planner.transcription.horizon,
        "runs": runs,
        "ipopt_runs": ipopt_runs,
        "build_s": build_s,
        **_plan_report(cold, warm, rti, ipopt),
    }


def _time_replans(
    planner: GraspPlanner, plan, forecast, runs: int, progress: Callable[[str], None]
) -> tuple[_Runs, _Runs]:
    """The warm replan and the single real-time iteration, both from the plan's state
    ``REPLAN_AFTER_STEPS`` in, perturbed by 3 cm and 5 cm/s, ``runs`` times each."""
    state = plan.states[REPLAN_AFTER_STEPS, :16].copy()
    state[0:3] += [0.03, -0.02, 0.01]
    state[3:6] += [0.05, 0.0, 0.0]
    later = forecast.shifted(REPLAN_AFTER_STEPS)

    def warm_replan():
        return planner.replan(plan, REPLAN_AFTER_STEPS, later, state)

    def one_iteration():
        return planner.replan(
            plan, REPLAN_AFTER_STEPS, later, state, iterations=1, globalized_iterations=0
        )

    warm = _timed(warm_replan, runs, progress, "sqp warm replan", REPLAN_PHASES)
    rti = _timed(one_iteration, runs, progress, "one rti", REPLAN_PHASES)
    return warm, rti


def _plan_report(cold: _Runs, warm: _Runs, rti: _Runs, ipopt: _Runs) -> dict:
    """The figures of the timed solves: their times, the cold plan against IPOPT's, the
    replan, and which targets the medians meet."""
    timing = _timing_figures(cold, warm, rti, ipopt)
    return {
        **timing,
        **_solution_figures(cold.last, warm.last, ipopt.last),
        "targets": PLAN_TARGETS,
        "targets_met": {
            "sqp_cold_s": timing["sqp_cold_s"] < PLAN_TARGETS["sqp_cold_s"],
            "sqp_warm_s": timing["sqp_warm_s"] < PLAN_TARGETS["sqp_warm_s"],
            "ratio_ipopt_over_sqp": timing["ratio_ipopt_over_sqp"]
            >= PLAN_TARGETS["ratio_ipopt_over_sqp"],
        },
    }


def _timing_figures(cold: _Runs, warm: _Runs, rti: _Runs, ipopt: _Runs) -> dict:
    """Median, spread and phases of each solve's times, and IPOPT's over the cold SQP's."""
    sqp_cold = statistics.median(cold.times)
    ipopt_s = statistics.median(ipopt.times)
    single = rti.last
    return {
        "sqp_cold_s": sqp_cold,
        "sqp_cold_spread_s": spread(cold.times),
        "sqp_cold_cpu_spread_s": spread(cold.cpu_times),
        "sqp_cold_phases_s": _phases(cold.results, COLD_PHASES),
        "sqp_warm_s": statistics.median(warm.times),
        "sqp_warm_spread_s": spread(warm.times),
        "sqp_warm_cpu_spread_s": spread(warm.cpu_times),
        "sqp_warm_phases_s": _phases(warm.results, REPLAN_PHASES),
        "sqp_warm_iterations": warm.last.iterations,
        "sqp_rti_s": statistics.median(rti.times),
        "sqp_rti_spread_s": spread(rti.times),
        "sqp_rti_cpu_spread_s": spread(rti.cpu_times),
        "sqp_rti_max_gap": single.max_gap,
        "sqp_rti_status": single.status.value,
        "ipopt_s": ipopt_s,
        "ipopt_spread_s": spread(ipopt.times),
        "ipopt_cpu_spread_s": spread(ipopt.cpu_times),
        "ratio_ipopt_over_sqp": ipopt_s / sqp_cold,
        "ratio_ipopt_over_sqp_spread": spread([t / sqp_cold for t in ipopt.times]),
        "ratio_ipopt_over_sqp_cpu": statistics.median(ipopt.cpu_times)
        / statistics.median(cold.cpu_times),
    }


def _solution_figures(plan, replan, reference) -> dict:
    """The cold plan's solver counts and grasp against IPOPT's reference, and the replan's."""
    position, velocity, yaw = plan.grasp_errors()
    timings = plan.timings
    return {
        "sqp_iterations": plan.iterations,
        "sqp_node_solves": int(timings.get("node_solves", 0)),
        "sqp_node_predictions": int(timings.get("predictions", 0)),
        "sqp_qp_interior_iterations": int(timings.get("qp_interior_iterations", 0)),
        "sqp_qp_share": timings.get("qp", 0.0) / plan.solve_time_s,
        "ipopt_iterations": reference.iterations,
        "grasp_time_s": plan.grasp_time_s,
        "grasp_time_ipopt_s": reference.grasp_time_s,
        "grasp_position_error_m": position,
        "grasp_velocity_error_mps": velocity,
        "grasp_yaw_error_rad": yaw,
        "max_gap": plan.max_gap,
        "max_complementarity": plan.max_complementarity,
        "objective_sqp": plan.objective,
        "objective_ipopt": reference.objective,
        "objective_gap_relative": abs(plan.objective - reference.objective)
        / abs(reference.objective),
        "replan_status": replan.status.value,
        "replan_max_gap": replan.max_gap,
        "replan_grasp_time_s": None
        if replan.grasp_time_s is None
        else replan.grasp_time_s + REPLAN_AFTER_STEPS * plan.step,
        "ipopt_status": reference.status.value,
    }
