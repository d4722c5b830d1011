"""Benchmarks: figures and ratios against a reference measured in the same run.

Timings are wall-clock on whatever machine runs them; every figure is printed with its
spread (min/median/max over the runs), and no test asserts on any of them.
"""

import statistics
import time
from collections.abc import Callable

import numpy as np

from groundstation.mission_file import Mission, default_mission
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan.planner import GraspPlanner
from groundstation.plan.problem import GraspTask
from groundstation.scenario import Scenario
from groundstation.twin.predictor import (
    SHORT_HORIZON_TWIN,
    PredictionModel,
    PredictorConfig,
    benchmark_twin,
    forecast_errors,
)

REPLAN_AFTER_STEPS = 20
"""Steps flown before the benchmark's replan (1 s at h = 0.05 s)."""


def _spread(values: list[float]) -> dict[str, float]:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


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
"""The planner issue's targets (benchmarks, not tests)."""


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
        "sqp_cold_spread_s": _spread(cold_times),
        "sqp_cold_cpu_spread_s": _spread(cold_cpu),
        "sqp_cold_phases_s": _phases(cold, COLD_PHASES),
        "sqp_warm_s": sqp_warm,
        "sqp_warm_spread_s": _spread(warm_times),
        "sqp_warm_cpu_spread_s": _spread(warm_cpu),
        "sqp_warm_phases_s": _phases(warm, REPLAN_PHASES),
        "sqp_warm_iterations": replan.iterations,
        "sqp_rti_s": statistics.median(rti_times),
        "sqp_rti_spread_s": _spread(rti_times),
        "sqp_rti_cpu_spread_s": _spread(rti_cpu),
        "sqp_rti_max_gap": single.max_gap,
        "sqp_rti_status": single.status.value,
        "ipopt_s": ipopt,
        "ipopt_spread_s": _spread(ipopt_times),
        "ipopt_cpu_spread_s": _spread(ipopt_cpu),
        "ratio_ipopt_over_sqp": ratio,
        "ratio_ipopt_over_sqp_spread": _spread([t / sqp_cold for t in ipopt_times]),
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


TWIN_MODELS = {
    "twin": PredictorConfig(),
    "full 5ms": PredictorConfig(timestep=0.005, model=PredictionModel.full()),
}
"""The twins ``bench twin`` compares: the default one (the lighter model at 25/3 ms) and the
world's own model at 5 ms (the twin before the lighter model)."""
TWIN_ERROR_CASES = (("flat", None, 0.8), ("rough", 2, 0.5), ("rough", 5, 0.5), ("rough", 2, 1.0))
"""(ground, terrain seed, UGV speed [m/s]) of the forecast-error cases."""


def bench_twin(runs: int = 3, progress: Callable[[str], None] = print) -> dict:
    """Real-time factor of the twin's 17 s forecast on flat and rough ground, and its 10 s
    forecast error against the world at 1 ms, for the default twin and the world's own model
    at 5 ms, measured back to back.

    Every run times the default twin and then the world's own model at 5 ms (the in-run
    reference) on the same start; the real-time factors are given as min/median/max over the
    runs, by the wall clock (``real_time_factor_*``) and by processor time
    (``cpu_real_time_factor_*``, less disturbed on a shared machine), and
    ``ratio_twin_over_full_*`` is the reference's processor time over the twin's in each run
    (min/median/max), from which machine load cancels. The headline ``real_time_factor`` is the
    flat median, ``target_met_*`` whether a median reaches DESIGN.md's 100x. Errors: the
    largest distance of the forecast ring centre from the world's over 10 s, from up to three
    starts 13 s apart (one per run), started from the world's true state with all terrain
    known [cm]."""
    target = 100.0
    results: dict = {"horizon_s": 17.0, "twin_step_s": TWIN_MODELS["twin"].timestep, "runs": runs}
    for ground, seed in (("flat", None), ("rough", 2)):
        timed: dict[str, list] = {name: [] for name in TWIN_MODELS}
        for run in range(runs):
            for name, config in TWIN_MODELS.items():
                result = benchmark_twin(17.0, config=config, terrain_seed=seed)
                timed[name].append(result)
                progress(
                    f"{name} on {ground} ground: run {run + 1}/{runs}: "
                    f"{result.real_time_factor:.1f}x wall, {result.cpu_real_time_factor:.1f}x cpu"
                )
        for name, results_of in timed.items():
            key = "" if name == "twin" else "_full_5ms"
            wall = [r.real_time_factor for r in results_of]
            cpu = [r.cpu_real_time_factor for r in results_of]
            results[f"real_time_factor_{ground}{key}"] = _spread(wall)
            results[f"cpu_real_time_factor_{ground}{key}"] = _spread(cpu)
        results[f"ratio_twin_over_full_{ground}"] = _spread(
            [
                full.cpu_time / twin.cpu_time
                for twin, full in zip(timed["twin"], timed["full 5ms"], strict=True)
            ]
        )
        results[f"target_met_{ground}"] = results[f"real_time_factor_{ground}"]["median"] >= target
    world = benchmark_twin(
        17.0, config=PredictorConfig(timestep=0.001, model=PredictionModel.full())
    )
    progress(f"world at the 1 ms step: {world.real_time_factor:.1f}x")
    results["real_time_factor"] = results["real_time_factor_flat"]["median"]
    results["world_1ms_real_time_factor"] = world.real_time_factor
    results["ratio_twin_over_world"] = results["real_time_factor"] / world.real_time_factor
    results["target_real_time_factor"] = target
    results.update(_bench_short_horizon(progress))
    for ground, seed, speed in TWIN_ERROR_CASES:
        progress(f"forecast errors on {ground} ground at {speed} m/s (world at 1 ms) ...")
        errors = forecast_errors(TWIN_MODELS, speed, seed, starts=max(1, min(3, runs)))
        terrain = ground if seed is None else f"{ground}{seed}"
        for name, values in errors.items():
            key = "twin" if name == "twin" else "full_5ms"
            results[f"error_10s_cm_{terrain}_{speed}_{key}"] = " ".join(
                f"{100 * v:.2f}" for v in values
            )
    return results


def _bench_short_horizon(progress: Callable[[str], None]) -> dict:
    """The loop forecasts' twin (:data:`SHORT_HORIZON_TWIN`) against the plan's on the
    horizon terminal guidance uses: the largest error of a 1 s forecast from the world's
    true state (world at 1 ms, rough terrain 2 at 0.85 m/s, eight starts 1.5 s apart; min /
    median / max [cm]) and the processor real-time factor of a 1 s forecast there."""
    twins = {"twin": TWIN_MODELS["twin"], "short_horizon": SHORT_HORIZON_TWIN}
    progress("one-second forecasts on rough ground at 0.85 m/s (world at 1 ms) ...")
    errors = forecast_errors(twins, 0.85, 2, starts=8, horizon=1.0, spacing=1.5)
    results: dict = {}
    for name, config in twins.items():
        results[f"error_1s_cm_rough2_0.85_{name}"] = _spread([100 * e for e in errors[name]])
        timing = benchmark_twin(1.0, speed=0.85, config=config, terrain_seed=2)
        results[f"cpu_real_time_factor_1s_rough_{name}"] = timing.cpu_real_time_factor
    return results


def format_table(results: dict, indent: str = "") -> str:
    """Aligned ``name  value`` lines; a spread as its values joined by "/" with their names
    (min/median/max, or min/median/p95/max); a table of spreads indented under its name."""
    lines = []
    for name, value in results.items():
        if isinstance(value, dict) and any(isinstance(v, dict) for v in value.values()):
            lines.append(f"{indent}{name}")
            lines.append(format_table(value, indent + "  "))
            continue
        if isinstance(value, dict):
            numbers = all(isinstance(v, (int, float)) for v in value.values())
            if numbers and value:
                value = " / ".join(f"{v:.4g}" for v in value.values()) + (f"  ({'/'.join(value)})")
        elif isinstance(value, float):
            value = f"{value:.4g}"
        elif isinstance(value, list) and all(isinstance(v, float) for v in value):
            value = " ".join(f"{v:.3g}" for v in value)
        lines.append(f"{indent}{name:{28 - len(indent)}s} {value}")
    return "\n".join(lines)


def jsonable(results: dict) -> dict:
    """``results`` with numpy scalars turned into plain numbers for ``json.dumps``."""

    def plain(value):
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, np.generic):
            return value.item()
        return value

    return plain(results)
