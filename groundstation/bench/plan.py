"""``groundstation bench plan``: cold SQP, warm replan, one real-time iteration and IPOPT on the
same transcription of a mission, measured in the same process one after another.

Timings are wall-clock on whatever machine runs them; every figure is printed with its
spread (min/median/max over the runs), and no test asserts on any of them.
"""

import statistics
import time
from collections.abc import Callable

from groundstation.bench.report import spread
from groundstation.config.mission_file import Mission, default_mission
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan.planner import GraspPlanner
from groundstation.plan.problem import GraspTask
from groundstation.scenario import Scenario

REPLAN_AFTER_STEPS = 20
"""Steps flown before the benchmark's replan (1 s at h = 0.05 s)."""


def _timed(
    function: Callable,
    runs: int,
    progress: Callable[[str], None],
    label: str,
    phases: tuple[str, ...] = (),
):
    """(wall-clock times, processor times of this process, the last result) of ``runs`` calls."""
    times, cpu_times, result = [], [], None
    for run in range(runs):
        started, cpu_started = time.perf_counter(), time.process_time()
        result = function()
        times.append(time.perf_counter() - started)
        cpu_times.append(time.process_time() - cpu_started)
        detail = f" ({_phase_line(result, phases)})" if phases else ""
        progress(
            f"{label}: run {run + 1}/{runs} took {times[-1]:.3f} s "
            f"(cpu {cpu_times[-1]:.3f} s){detail}"
        )
    return times, cpu_times, result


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
    cold = []

    def cold_plan():
        cold.append(planner.plan(forecast, start))
        return cold[-1]

    cold_times, cold_cpu, plan = _timed(cold_plan, runs, progress, "sqp cold", COLD_PHASES)
    if not plan.success:
        return {"mission": mission.name, "status": plan.status.value, "message": plan.message}
    state = plan.states[REPLAN_AFTER_STEPS, :16].copy()
    state[0:3] += [0.03, -0.02, 0.01]
    state[3:6] += [0.05, 0.0, 0.0]
    later = forecast.shifted(REPLAN_AFTER_STEPS)
    warm, rti = [], []

    def warm_replan():
        warm.append(planner.replan(plan, REPLAN_AFTER_STEPS, later, state))
        return warm[-1]

    def one_iteration():
        rti.append(
            planner.replan(
                plan, REPLAN_AFTER_STEPS, later, state, iterations=1, globalized_iterations=0
            )
        )
        return rti[-1]

    warm_times, warm_cpu, replan = _timed(
        warm_replan, runs, progress, "sqp warm replan", REPLAN_PHASES
    )
    rti_times, rti_cpu, single = _timed(one_iteration, runs, progress, "one rti", REPLAN_PHASES)
    ipopt_times, ipopt_cpu, reference = _timed(
        lambda: planner.reference_plan(forecast, start, plan.grasp_index),
        ipopt_runs,
        progress,
        "ipopt",
    )
    position, velocity, yaw = plan.grasp_errors()
    sqp_cold, sqp_warm = statistics.median(cold_times), statistics.median(warm_times)
    ipopt = statistics.median(ipopt_times)
    ratio = ipopt / sqp_cold
    timings = plan.timings
    return {
        "mission": mission.name,
        "horizon_nodes": planner.transcription.horizon,
        "runs": runs,
        "ipopt_runs": ipopt_runs,
        "build_s": build_s,
        "sqp_cold_s": sqp_cold,
        "sqp_cold_spread_s": spread(cold_times),
        "sqp_cold_cpu_spread_s": spread(cold_cpu),
        "sqp_cold_phases_s": _phases(cold, COLD_PHASES),
        "sqp_warm_s": sqp_warm,
        "sqp_warm_spread_s": spread(warm_times),
        "sqp_warm_cpu_spread_s": spread(warm_cpu),
        "sqp_warm_phases_s": _phases(warm, REPLAN_PHASES),
        "sqp_warm_iterations": replan.iterations,
        "sqp_rti_s": statistics.median(rti_times),
        "sqp_rti_spread_s": spread(rti_times),
        "sqp_rti_cpu_spread_s": spread(rti_cpu),
        "sqp_rti_max_gap": single.max_gap,
        "sqp_rti_status": single.status.value,
        "ipopt_s": ipopt,
        "ipopt_spread_s": spread(ipopt_times),
        "ipopt_cpu_spread_s": spread(ipopt_cpu),
        "ratio_ipopt_over_sqp": ratio,
        "ratio_ipopt_over_sqp_spread": spread([t / sqp_cold for t in ipopt_times]),
        "ratio_ipopt_over_sqp_cpu": statistics.median(ipopt_cpu) / statistics.median(cold_cpu),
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
        "targets": PLAN_TARGETS,
        "targets_met": {
            "sqp_cold_s": sqp_cold < PLAN_TARGETS["sqp_cold_s"],
            "sqp_warm_s": sqp_warm < PLAN_TARGETS["sqp_warm_s"],
            "ratio_ipopt_over_sqp": ratio >= PLAN_TARGETS["ratio_ipopt_over_sqp"],
        },
    }
