"""The loop's fresh forecast for terminal guidance: the twin from the latest measurement.

The flying plan's forecast was measured a second or more before its grasp, and the twin's
error grows with the horizon (a few centimetres over two seconds of rough ground: the
trailer's rocking, its drift on the path). In the guidance window the station asks the
worker, every ``forecast_period_s`` of :class:`groundstation.mission.guidance.GuidanceSettings`,
for the twin run again from the UGV's latest measured state up to the planned grasp: where
the loop will be then (:func:`groundstation.mission.guidance.predicted_displacement`). These
short forecasts run the world's own model
(:data:`groundstation.twin.predictor.SHORT_HORIZON_TWIN`), three times closer to the world
one second ahead than the plan's lighter twin, for about 26 ms of processor time per
forecast second.
"""

import math
from dataclasses import dataclass

from groundstation.errors import HookgraspError
from groundstation.estimate.tracks import BodyTrack
from groundstation.plan.forecast import PayloadForecast
from groundstation.worker import this_worker


@dataclass(frozen=True)
class LoopJob:
    """One request for the loop's forecast (station clock [s])."""

    plan_id: int
    """The flying plan whose grasp it forecasts to."""
    measured_at: float
    car: BodyTrack
    trailer: BodyTrack
    payload: BodyTrack
    dolly: BodyTrack | None
    revealed_parts: tuple[int, ...]
    steer: float | None
    until: float
    """Forecast up to this station time [s] (the planned grasp, and a little beyond)."""


@dataclass(frozen=True)
class LoopForecast:
    """The twin's answer: the loop's motion from the measurement on (times [s] since it)."""

    plan_id: int
    measured_at: float
    forecast: PayloadForecast | None
    """None if the twin could not run from this measurement."""
    reason: str = ""


def run_loop_job(job: LoopJob) -> LoopForecast:
    """Forecast the loop of ``job`` on this process's worker (:func:`.worker.init_worker`)."""
    worker = this_worker()
    horizon = job.until - job.measured_at
    try:
        if not 0 < horizon < math.inf:
            raise ValueError(f"the forecast would end {-horizon:.3f} s before its measurement")
        worker.reveal(job.revealed_parts)
        forecast = worker.loop_predictor.predict(worker.measurement(job), horizon)
    except (HookgraspError, ValueError, ArithmeticError) as error:
        return LoopForecast(job.plan_id, job.measured_at, None, f"{type(error).__name__}: {error}")
    return LoopForecast(job.plan_id, job.measured_at, forecast)
