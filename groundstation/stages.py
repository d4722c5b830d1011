"""The pipeline's stages as functions: the twin's forecast on the plan's grid, a plan's
reference and LTV-LQR gains, and the offline chain of a mission's own scenario.

The station's worker (:class:`groundstation.pipeline.PipelineWorker`) runs them on its jobs;
``groundstation plan``, ``analyze`` and the benches run :func:`plan_scenario`, the same
stages on the mission's simulated scenario.
"""

from dataclasses import dataclass

import numpy as np

from groundstation.config.mission_file import Mission
from groundstation.control.lqr import GainSchedule, Linearization, LqrWeights, solve_lqr
from groundstation.control.reference import Reference, reference_from_plan
from groundstation.errors import HookgraspError
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan.forecast import PayloadForecast
from groundstation.plan.planner import GraspPlanner
from groundstation.plan.solve import Plan
from groundstation.plan.transcription import EPSILON, KAPPA
from groundstation.scenario import Scenario
from groundstation.twin.predictor import PayloadPredictor, UgvMeasurement


class PipelineError(HookgraspError, RuntimeError):
    """A planning job could not be run (bad request; solver failures are outcomes, not errors)."""


def forecast_payload(
    predictor: PayloadPredictor,
    measurement: UgvMeasurement,
    lead_s: float,
    duration_s: float,
    step_s: float,
    needed_s: float | None = None,
) -> PayloadForecast:
    """The payload's forecast from ``lead_s`` after the measurement, for ``duration_s``.

    The twin runs from the measurement for lead + duration (or only lead + ``needed_s``,
    the last point then held to the end), and its forecast is resampled (linearly, between
    its grid points) onto the plan's grid lead + k·h, k = 0 … N.
    """
    if lead_s < 0:
        raise PipelineError(f"the plan starts {-lead_s:.3f} s before its measurement")
    steps = round(duration_s / step_s)
    predicted = duration_s if needed_s is None else min(duration_s, needed_s)
    raw = predictor.predict(measurement, lead_s + predicted + 2 * step_s)
    times = lead_s + step_s * np.arange(steps + 1)

    def at(values: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(times, raw.times, v) for v in values.T])

    return PayloadForecast(
        times - lead_s,
        at(raw.position),
        at(raw.velocity),
        np.interp(times, raw.times, raw.yaw),
        held_from=None if raw.held_from is None else max(raw.held_from - lead_s, 0.0),
    )


def load_masses(plan: Plan, model: HookedQuadrotor, payload_mass_kg: float) -> np.ndarray:
    """m_L per stage from κ at the stage's start (eq. 15f), (N,) [kg]."""
    kappa = np.clip(plan.states[:-1, KAPPA], 0.0, 1.0).round()
    return model.params.load_mass(kappa, payload_mass_kg)


def plan_reference(model: HookedQuadrotor, plan: Plan, payload_mass_kg: float) -> Reference:
    """The reference ξ*(t), u*(t) of ``plan`` (Sec. IV), m_L from ``payload_mass_kg`` [kg]
    after the grasp."""
    return reference_from_plan(
        model,
        plan.times,
        plan.states[:, :KAPPA],
        plan.inputs[:, :EPSILON],
        load_masses(plan, model, payload_mass_kg),
    )


def control_stage(
    model: HookedQuadrotor,
    linearization: Linearization,
    weights: LqrWeights,
    plan: Plan,
    payload_mass_kg: float,
    rate_hz: float,
    implementation: str = "casadi",
) -> tuple[Reference, GainSchedule]:
    """The reference ξ*(t), u*(t) and the LTV-LQR gain schedule K(t) of ``plan`` (Sec. IV).

    ``payload_mass_kg`` [kg] sets m_L after the grasp, ``rate_hz`` [Hz] the controller's
    ticks the problem is discretized on; ``implementation`` is :func:`solve_lqr`'s route
    (the same gains to rounding; ``"numpy"`` is the slower reference).
    """
    reference = plan_reference(model, plan, payload_mass_kg)
    solution = solve_lqr(
        reference, linearization, weights, period=1.0 / rate_hz, implementation=implementation
    )
    return reference, solution.schedule


@dataclass(frozen=True)
class ScenarioPlan:
    """A plan of a mission's own simulated scenario (:func:`plan_scenario`)."""

    scenario: Scenario
    """The world the plan was made in, driven up to the plan's start."""
    forecast: PayloadForecast
    plan: Plan
    reference: Reference | None = None
    """ξ*(t), u*(t) of a successful plan, with ``schedule`` its LTV-LQR gains; else None."""
    schedule: GainSchedule | None = None


def plan_scenario(
    mission: Mission, planner: GraspPlanner, settle_s: float = 2.0, gains: bool = True
) -> ScenarioPlan:
    """Predict, plan and (``gains``) compute the reference and gains of ``mission`` from its
    own scenario, the UGV driven ``settle_s`` [s] up to speed first: the offline chain of
    ``groundstation plan``, ``analyze`` and ``bench``, with the station's stages
    (:func:`control_stage`)."""
    scenario = Scenario.from_mission(mission)
    scenario.drive(settle_s)
    forecast = scenario.forecast(mission.grasp.duration_s)
    model = HookedQuadrotor(planner.params)
    plan = planner.plan(forecast, scenario.drone_start_hook_state(model))
    if not (gains and plan.success):
        return ScenarioPlan(scenario, forecast, plan)
    weights = LqrWeights.from_controller_spec(mission.controller)
    reference, schedule = control_stage(
        model, Linearization(model), weights, plan, mission.payload.mass_kg,
        mission.controller.rate_hz,
    )  # fmt: skip
    return ScenarioPlan(scenario, forecast, plan, reference, schedule)
