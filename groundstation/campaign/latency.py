"""How long the station's worker jobs take, charged to the lockstep mission's clock.

The lockstep loop runs a worker job on the spot and delivers its result after the simulated
time this module charges (:mod:`groundstation.campaign.simulated_loop`), so a plan switches
in when it would have on the machine the model describes. Two ways, said in the summary:

- ``model`` (the default, deterministic): :class:`LatencyModel`, linear in what the job did
  (forecast horizon, SQP iterations, plan nodes), its coefficients calibrated on this
  project's 2-core machine against ``groundstation bench`` (:meth:`LatencyModel.fit` refits
  them from measured runs);
- ``measured``: the wall-clock time each stage took here and now; realistic for this
  machine, but two runs differ by its noise.

The outcome's per-stage ``timings`` and its solver's ``solve_time_s`` become the charged ones
(the measured ones are kept by the :class:`Charger`), so the summary and the log report the
simulated machine throughout.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from groundstation.errors import ConfigError
from groundstation.loop_forecast import run_loop_job
from groundstation.plan_jobs import PlanJob, PlanOutcome, TailOutcome
from groundstation.worker import check_job, run_job, run_tail_job

CHARGES = ("model", "measured")


def _twin_seconds(job: PlanJob, outcome: PlanOutcome) -> float:
    """How far the twin ran for ``outcome``'s forecast [s]."""
    if math.isfinite(outcome.predicted_s):
        return outcome.predicted_s
    return float(outcome.forecast.times[-1]) + job.start_time - job.measured_at


def _node_step(outcome: PlanOutcome) -> float:
    """The plan's node spacing [s]."""
    return float(outcome.times[1] - outcome.times[0])


@dataclass(frozen=True)
class LatencyModel:
    """Seconds per stage of a worker job, linear in what the job did.

    Attributes
    ----------
    twin_real_time_factor
        Forecast seconds per second of computation (``bench twin``, rough terrain).
    short_twin_real_time_factor
        The same of the loop forecasts' twin
        (:data:`~groundstation.twin.predictor.SHORT_HORIZON_TWIN`): about 38 on a quiet
        machine here, 30 charged for a campaign beside it.
    predict_fixed_s
        Set-up of a forecast (state restore, resampling) [s].
    plan_fixed_s, plan_per_iteration_s
        A plan's set-up and each SQP iteration's cost (``bench plan``) [s].
    lqr_per_node_s, encode_per_node_s
        Gains (linearization, Riccati) and the bundle (spline fits, packing) per plan node [s].
    shift_response_s
        The shift response of a plan with a grasp (:mod:`groundstation.control.shift_response`,
        2.5 s at 5 ms), part of the ``lqr`` stage [s]: 18 ms on a quiet machine here, 40 ms
        with a campaign beside it; the larger is charged.
    reference_per_node_s
        The reference of a plan per node, the ``lqr`` stage of a replan whose head flies
        borrowed gains (its gains are made with the tail) [s].
    check_s
        The preflight's feasibility check (one cold plan) [s].
    """

    twin_real_time_factor: float = 100.0
    short_twin_real_time_factor: float = 30.0
    predict_fixed_s: float = 0.01
    plan_fixed_s: float = 0.01
    plan_per_iteration_s: float = 0.022
    lqr_per_node_s: float = 4.0e-4
    encode_per_node_s: float = 3.6e-4
    shift_response_s: float = 0.04
    reference_per_node_s: float = 3.0e-5
    check_s: float = 0.3

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not 0 <= value < math.inf or (name.endswith("real_time_factor") and value == 0):
                raise ConfigError(f"LatencyModel.{name}: expected finite ≥ 0, got {value!r}")

    def stages(self, job: PlanJob, outcome: PlanOutcome) -> dict[str, float]:
        """The charged seconds of each stage ``outcome`` went through."""
        charged: dict[str, float] = {}
        if outcome.forecast is not None:
            horizon = _twin_seconds(job, outcome)
            charged["predict"] = self.predict_fixed_s + horizon / self.twin_real_time_factor
        if "plan" in outcome.timings:
            iterations = outcome.solver.get("iterations", job.iterations)
            charged["plan"] = self.plan_fixed_s + self.plan_per_iteration_s * iterations
        if outcome.success and outcome.times is not None:
            nodes = len(outcome.times) - 1
            if outcome.tail_pending:  # the reference alone, and the head's nodes encoded
                head = min(nodes, math.ceil(outcome.tail_offset_s / _node_step(outcome)))
                charged["lqr"] = self.reference_per_node_s * nodes
                charged["encode"] = self.encode_per_node_s * head
                return charged
            charged["lqr"] = self.lqr_per_node_s * nodes
            if outcome.shift_response is not None:
                charged["lqr"] += self.shift_response_s
            charged["encode"] = self.encode_per_node_s * nodes
        return charged

    def tail_stages(self, tail: TailOutcome, nodes: int) -> dict[str, float]:
        """The charged seconds of a replan's tail: its gains, shift response and bundle,
        over its plan's ``nodes``."""
        if not tail.success:
            return {}
        lqr = self.lqr_per_node_s * nodes
        if tail.shift_response is not None:
            lqr += self.shift_response_s
        return {"tail_lqr": lqr, "tail_encode": self.encode_per_node_s * nodes}

    @classmethod
    def fit(cls, samples: list[tuple[PlanJob, PlanOutcome]]) -> "LatencyModel":
        """The model whose per-unit costs best fit the measured ``timings`` of ``samples``
        (per stage, least squares through the origin of its time on its unit: forecast
        seconds, SQP iterations, plan nodes; the fixed parts of plan and predict, and the
        shift response's share of the ``lqr`` stage, kept)."""
        base = cls()

        def ratio(stage: str, unit: Callable, fixed: Callable = lambda j, o: 0.0) -> float | None:
            pairs = [
                (unit(j, o), o.timings[stage] - fixed(j, o))
                for j, o in samples
                if stage in o.timings
            ]
            pairs = [(u, t) for u, t in pairs if u > 0]
            if not pairs:
                return None
            units, times = np.array(pairs).T
            return float(units @ times / (units @ units))

        def horizon(job, outcome):
            return 0.0 if outcome.forecast is None else _twin_seconds(job, outcome)

        def nodes(job, outcome):
            return 0.0 if outcome.times is None else len(outcome.times) - 1.0

        per_second = ratio("predict", horizon)
        per_iteration = ratio("plan", lambda j, o: o.solver.get("iterations", j.iterations))
        lqr = ratio(
            "lqr", nodes, lambda j, o: base.shift_response_s if o.shift_response is not None else 0
        )
        encode = ratio("encode", nodes)
        return replace(
            base,
            twin_real_time_factor=base.twin_real_time_factor if not per_second else 1 / per_second,
            plan_per_iteration_s=per_iteration or base.plan_per_iteration_s,
            lqr_per_node_s=lqr or base.lqr_per_node_s,
            encode_per_node_s=encode or base.encode_per_node_s,
        )


@dataclass
class Charger:
    """The lockstep loop's ``charge``: simulated seconds of each worker call, and the result
    with the charged stage timings (module docstring).

    Attributes
    ----------
    charge
        ``model`` or ``measured``.
    samples
        Every (job, outcome as measured) of the run, for :meth:`LatencyModel.fit` (the
        measured timings of a run, to calibrate the model on another machine).
    """

    model: LatencyModel = field(default_factory=LatencyModel)
    charge: str = "model"
    samples: list[tuple[PlanJob, PlanOutcome]] = field(default_factory=list)
    _nodes: dict[int, int] = field(default_factory=dict)
    """Plan nodes of each replan whose tail is still to be charged, by plan id."""

    def __post_init__(self) -> None:
        if self.charge not in CHARGES:
            raise ConfigError(f"charge: expected one of {CHARGES}, got {self.charge!r}")

    def __call__(self, function: Callable, args: tuple, result: object) -> tuple[float, object]:
        if function is run_job:
            job, outcome = args[0], result
            self.samples.append((job, outcome))
            if outcome.tail_pending:
                self._nodes[outcome.plan_id] = len(outcome.times) - 1
            if self.charge == "measured":
                return sum(outcome.timings.values()), outcome
            charged = self.model.stages(job, outcome)
            solver = dict(outcome.solver)
            if "solve_time_s" in solver:
                solver["solve_time_s"] = charged["plan"]
            return sum(charged.values()), replace(outcome, timings=charged, solver=solver)
        if function is run_tail_job:
            nodes = self._nodes.pop(args[0], 0)
            charged = self.model.tail_stages(result, nodes)
            if self.charge == "measured":
                return sum(result.timings.values()), result
            return sum(charged.values()), replace(result, timings=charged)
        if function is check_job:
            return self.model.check_s, result
        if function is run_loop_job:
            horizon = args[0].until - args[0].measured_at
            charged = self.model.predict_fixed_s + horizon / self.model.short_twin_real_time_factor
            return charged, result
        return 0.0, result
