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
from groundstation.twin.predictor import PredictorConfig, benchmark_twin

REPLAN_AFTER_STEPS = 20
"""Steps flown before the benchmark's replan (1 s at h = 0.05 s)."""


def _spread(values: list[float]) -> dict[str, float]:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def _timed(function: Callable, runs: int, progress: Callable[[str], None], label: str):
    times, result = [], None
    for run in range(runs):
        started = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - started)
        progress(f"{label}: run {run + 1}/{runs} took {times[-1]:.3f} s")
    return times, result


def bench_plan(
    mission: Mission | None = None, runs: int = 3, progress: Callable[[str], None] = print
) -> dict:
    """Cold SQP, warm replan and IPOPT on the mission's task (default: rough terrain).

    The forecast comes from the twin, with the UGV driven up to speed first. The replan
    starts 1 s later from the plan's own state there, perturbed by 3 cm and 5 cm/s.
    """
    mission = mission or default_mission()
    scenario = Scenario.from_mission(mission)
    scenario.drive(2.0)
    forecast = scenario.forecast(mission.grasp.duration_s)
    start = scenario.drone_start_hook_state(HookedQuadrotor())
    progress("building the planner (compiles the stage functions on the first run)")
    planner = GraspPlanner(GraspTask.from_mission(mission))
    cold_times, plan = _timed(lambda: planner.plan(forecast, start), runs, progress, "sqp cold")
    if not plan.success:
        return {"mission": mission.name, "status": plan.status.value, "message": plan.message}
    state = plan.states[REPLAN_AFTER_STEPS, :16].copy()
    state[0:3] += [0.03, -0.02, 0.01]
    state[3:6] += [0.05, 0.0, 0.0]
    later = forecast.shifted(REPLAN_AFTER_STEPS)
    warm_times, replan = _timed(
        lambda: planner.replan(plan, REPLAN_AFTER_STEPS, later, state),
        runs,
        progress,
        "sqp warm replan",
    )
    ipopt_runs = max(1, runs // 2)
    ipopt_times, reference = _timed(
        lambda: planner.reference_plan(forecast, start, plan.grasp_index),
        ipopt_runs,
        progress,
        "ipopt",
    )
    position, velocity, yaw = plan.grasp_errors()
    sqp_cold = statistics.median(cold_times)
    return {
        "mission": mission.name,
        "horizon_nodes": planner.transcription.horizon,
        "sqp_cold_s": sqp_cold,
        "sqp_cold_spread_s": _spread(cold_times),
        "sqp_warm_s": statistics.median(warm_times),
        "sqp_warm_spread_s": _spread(warm_times),
        "ipopt_s": statistics.median(ipopt_times),
        "ipopt_spread_s": _spread(ipopt_times),
        "ratio_ipopt_over_sqp": statistics.median(ipopt_times) / sqp_cold,
        "sqp_iterations": plan.iterations,
        "sqp_qp_share": plan.timings.get("qp", 0.0) / plan.solve_time_s,
        "grasp_time_s": plan.grasp_time_s,
        "grasp_position_error_m": position,
        "grasp_velocity_error_mps": velocity,
        "grasp_yaw_error_rad": yaw,
        "objective_sqp": plan.objective,
        "objective_ipopt": reference.objective,
        "objective_gap_relative": abs(plan.objective - reference.objective)
        / abs(reference.objective),
        "replan_status": replan.status.value,
        "replan_grasp_time_s": None
        if replan.grasp_time_s is None
        else replan.grasp_time_s + REPLAN_AFTER_STEPS * plan.step,
        "ipopt_status": reference.status.value,
    }


def bench_twin(runs: int = 3, progress: Callable[[str], None] = print) -> dict:
    """Real-time factor of the twin's 17 s forecast, against the 1 ms world it predicts."""
    twin = [benchmark_twin(17.0) for _ in range(runs)]
    for run, result in enumerate(twin):
        progress(f"twin (5 ms step): run {run + 1}/{runs}: {result.real_time_factor:.1f}x")
    fine = benchmark_twin(17.0, config=PredictorConfig(timestep=0.001))
    progress(f"world at the 1 ms step: {fine.real_time_factor:.1f}x")
    factors = [r.real_time_factor for r in twin]
    return {
        "horizon_s": 17.0,
        "twin_step_s": twin[0].timestep,
        "real_time_factor": statistics.median(factors),
        "real_time_factor_spread": _spread(factors),
        "forecast_wall_s": statistics.median(r.wall_time for r in twin),
        "world_1ms_real_time_factor": fine.real_time_factor,
        "ratio_twin_over_world": statistics.median(factors) / fine.real_time_factor,
        "target_real_time_factor": 100.0,
    }


def format_table(results: dict) -> str:
    """Aligned ``name  value`` lines, spreads as min/median/max."""
    lines = []
    for name, value in results.items():
        if isinstance(value, dict):
            value = " / ".join(f"{v:.4g}" for v in value.values()) + "  (min/median/max)"
        elif isinstance(value, float):
            value = f"{value:.4g}"
        lines.append(f"{name:28s} {value}")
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
