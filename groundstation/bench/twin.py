"""``groundstation bench twin``: the twin's forecast, its real-time factor and its error against
the world at 1 ms, with the world's own model at 5 ms as the reference measured in the same run.

Timings are wall-clock on whatever machine runs them; every figure is printed with its
spread (min/median/max over the runs), and no test asserts on any of them.
"""

from collections.abc import Callable

from groundstation.bench.report import spread
from groundstation.twin.predictor import (
    SHORT_HORIZON_TWIN,
    PredictionModel,
    PredictorConfig,
    benchmark_twin,
    forecast_errors,
)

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
            results[f"real_time_factor_{ground}{key}"] = spread(wall)
            results[f"cpu_real_time_factor_{ground}{key}"] = spread(cpu)
        results[f"ratio_twin_over_full_{ground}"] = spread(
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
        results[f"error_1s_cm_rough2_0.85_{name}"] = spread([100 * e for e in errors[name]])
        timing = benchmark_twin(1.0, speed=0.85, config=config, terrain_seed=2)
        results[f"cpu_real_time_factor_1s_rough_{name}"] = timing.cpu_real_time_factor
    return results
