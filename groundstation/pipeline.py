"""The station's pure core: forecast, plan, gains and bundle; data in, data out.

Estimation (on the loop, cheap: body and rod trackers, the state ξ, the twin's input, the
grasp test) is :mod:`groundstation.estimate.tracks`; the worker's process is
:mod:`groundstation.worker`.

Planning (in a worker, heavy), with the stages of :mod:`groundstation.stages`:
:func:`~groundstation.stages.forecast_payload` (the twin, Sec. III-A, its forecast resampled
to start exactly at the plan's start time), the cold plan or the shrinking-horizon replan
(Sec. III-C) of :class:`~groundstation.plan.planner.GraspPlanner`, the reference and LTV-LQR
gains (Sec. IV) and :mod:`groundstation.bundling` (the bytes that go up: a replan in two
parts, its head on the flown plan's gains when they serve, its own gains with the tail).
:class:`PipelineWorker` holds the objects that are expensive to build (planner, twin,
linearization) and the plans made so far; :func:`groundstation.worker.run_job` runs one
:class:`PlanJob` on it in the worker process, each stage timed. The job and what comes
back (:class:`PlanOutcome`, :class:`TailOutcome`) are :mod:`groundstation.plan_jobs`'s.
"""

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from groundstation.bundling import (
    borrowed_gains,
    bundle_stage,
    head_bundle,
    plan_split,
    tail_bundle,
)
from groundstation.config.mission_file import Mission
from groundstation.control.lqr import GainSchedule, Linearization, LqrWeights, solve_lqr
from groundstation.control.reference import Reference
from groundstation.control.shift_response import ShiftResponse, shift_response
from groundstation.errors import ConfigError
from groundstation.estimate.tracks import dolly_from_drawbar, ugv_measurement
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan.forecast import PayloadForecast
from groundstation.plan.options import RECHOOSE_LEAD_S
from groundstation.plan.planner import GraspPlanner, unreachable
from groundstation.plan.problem import GraspTask
from groundstation.plan.solve import Plan
from groundstation.plan.transcription import KAPPA
from groundstation.plan_jobs import PlanJob, PlanOutcome, TailOutcome
from groundstation.scenario import mission_path, mission_payload, mission_terrain
from groundstation.stages import PipelineError, forecast_payload, plan_reference
from groundstation.twin.predictor import (
    SHORT_HORIZON_TWIN,
    PayloadPredictor,
    PredictorConfig,
    UgvMeasurement,
)
from groundstation.twin.world import UGV, WorldConfig

# -- planning -----------------------------------------------------------------------------


FORECAST_PAST_WINDOW_S = 0.5
"""A plan's forecast runs this long past its grasp window's end [s] and holds its last point
after that: the problem reads the payload's motion only up to the window's end (phase 3 flies
to the target), and the twin's time is the largest part of a replan's reaction."""
COLD_FALLBACK_LEAD_S = 8.0
"""A replan of a plan that has not started yet, failed with this much time left before its
start, is planned again cold (a cold plan takes a few seconds here)."""


def attempt_steps(task: GraspTask, window_lead_s: float) -> int:
    """The steps N_rp by which a new attempt's problem is shrunk (as a replan's, Sec. III-C)
    so that its grasp window, of the task's width, opens ``window_lead_s`` [s] after its
    start: a cold plan on the first plan's structure, so one compiled solver serves it."""
    lo, _, _ = task.grid()
    return max(0, lo - round(window_lead_s / task.step_s))


@dataclass(frozen=True)
class _PendingTail:
    """What :meth:`PipelineWorker.run_tail` needs of a replan flown on borrowed gains."""

    reference: Reference
    grasp_time_s: float | None
    start_time: float
    offset_s: float


class PipelineWorker:
    """The heavy objects of one mission, and the plans made so far, in one process."""

    def __init__(self, mission: Mission, compile_functions: bool = True) -> None:
        self.mission = mission
        self.task = GraspTask.from_mission(mission)
        self.planner = GraspPlanner(self.task, compile_functions=compile_functions)
        self.model = HookedQuadrotor(self.planner.params)
        self.linearization = Linearization(self.model)
        self.weights = LqrWeights.from_controller_spec(mission.controller)
        world = WorldConfig(
            payload_yaw=mission.ugv.payload_yaw_on_trailer_rad,
            payload=mission_payload(mission),
            timestep=0.005,
        )
        self.terrain = mission_terrain(mission)
        path = mission_path(mission)
        self.lap_s = path.length / mission.ugv.speed_m_s
        """One lap of the UGV's path at its speed [s]."""
        self.predictor = PayloadPredictor(
            path,
            mission.ugv.speed_m_s,
            PredictorConfig(world=world),
            self.terrain,
        )
        self.loop_predictor = PayloadPredictor(
            path, mission.ugv.speed_m_s, replace(SHORT_HORIZON_TWIN, world=world), self.terrain
        )
        """The twin of the loop forecasts (:data:`SHORT_HORIZON_TWIN`), on the same terrain."""
        self.hitch_local_m = self.predictor.world.model.body(UGV + "drawbar").pos.copy()
        """Where the drawbar hangs on the car [m, car frame]."""
        self.plans: dict[int, tuple[Plan, float]] = {}
        """Plans by id, with their start time [s, station clock]."""
        self.schedules: dict[int, tuple[GainSchedule, float, float]] = {}
        """The gains each plan's first bundle flies, by id, with the station time [s] of the
        plan's first node and that node's time in the schedule [s]: its own (a whole plan's
        bundle, which covers the plan to its end), or borrowed (its head's)."""
        self.tail_schedules: dict[int, tuple[GainSchedule, float, float, float]] = {}
        """The own gains of a replan's tail, by id, as :attr:`schedules` has them, and the
        station time [s] from which the tail flies."""
        self._pending_tails: dict[int, _PendingTail] = {}

    def reveal(self, parts: tuple[int, ...]) -> None:
        """Tell the twin's terrain the parts revealed so far (indices)."""
        for part in parts:
            if part not in self.terrain.revealed:
                self.terrain.reveal(part)

    def measurement(self, job) -> UgvMeasurement:
        """The twin's initial state from a job's car, dolly (or drawbar), trailer and payload."""
        dolly = job.dolly or dolly_from_drawbar(job.car, job.trailer, self.hitch_local_m)
        return ugv_measurement(job.car, dolly, job.trailer, job.payload, job.steer)

    def best_start(self, job: PlanJob) -> float:
        """When in [start, start + window] to start ``job``'s cold plan [s, station clock];
        the window is at most one lap (every point of the path comes by in one).

        Phase 1 follows the payload's path T_d steps behind it (paper Sec. III-B), so at the
        start its reference is where the payload was T_d steps earlier. Starting when that
        point is nearest the drone (horizontally) makes the approach a gentle follow instead
        of a dash across the arena after a payload that happens to be on the far side: the
        paper's method leaves the start time to the mission, and a sprint of 2.5 m in the
        first second is more than a tracking controller on a radio link should be asked.
        """
        lead = job.start_time - job.measured_at
        delay = self.task.delay_steps * self.task.step_s
        window = min(job.start_window_s, self.lap_s)
        raw = self.predictor.predict(self.measurement(job), lead + window)
        offsets = np.arange(0.0, window + 1e-9, self.task.step_s)
        at = np.clip(lead + offsets - delay, 0.0, None)
        points = np.column_stack([np.interp(at, raw.times, raw.position[:, j]) for j in (0, 1)])
        distance = np.linalg.norm(points - np.asarray(job.hook_state)[0:2], axis=1)
        return job.start_time + float(offsets[int(np.argmin(distance))])

    def feasibility(self, job: PlanJob) -> str | None:
        """Why ``job``'s cold plan cannot succeed, else None.

        Forecasts the payload and checks the task against it (flying space, reach in the
        grasp window: :func:`groundstation.plan.planner.unreachable`), then solves it once
        (a few seconds): a window too early for the dynamics passes the reach test but has
        no plan, and the drone should not take off for it.
        """
        step = self.task.step_s
        forecast = forecast_payload(
            self.predictor,
            self.measurement(job),
            job.start_time - job.measured_at,
            self.task.duration_s,
            step,
        )
        initial = np.asarray(job.hook_state, dtype=float)
        try:
            problem = self.planner.problem(forecast, initial)
        except ConfigError as error:
            return str(error)
        reason = unreachable(problem)
        if reason is None:
            plan = self.planner.plan(forecast, initial)
            reason = None if plan.success else f"no plan: {plan.message}"
        return reason

    def run(self, job: PlanJob) -> PlanOutcome:
        """Predict, plan, compute gains and encode ``job``; solver failures are outcomes."""
        self.reveal(job.revealed_parts)
        timings: dict[str, float] = {}
        replaced, initial, elapsed = self._start_state(job)
        started = time.perf_counter()
        if replaced is None and job.start_window_s > 0:
            job = replace(job, start_time=self.best_start(job), start_window_s=0.0)
        forecast, predicted_s = self._forecast(job, elapsed)
        timings["predict"] = time.perf_counter() - started
        started = time.perf_counter()
        if replaced is None or job.new_attempt:
            plan = self._cold_plan(job, forecast, initial, elapsed)
        else:
            plan = self._replan(job, forecast, initial, elapsed, *replaced)
        timings["plan"] = time.perf_counter() - started
        base = dict(
            plan_id=job.plan_id, start_time=job.start_time, forecast=forecast,
            predicted_s=predicted_s,
        )  # fmt: skip
        if not plan.success:
            return PlanOutcome(success=False, reason=plan.message, timings=timings, **base)
        reference, encoded = self._gains_and_bundle(job, plan, timings)
        self.plans[job.plan_id] = (plan, job.start_time)
        position_error, _, _ = plan.grasp_errors()
        reason = plan.message
        if forecast.held_from is not None:
            reason += (f"; the twin's payload slipped off the trailer {forecast.held_from:.1f} s "
                       "after the plan's start and is held on it from there")  # fmt: skip
        return PlanOutcome(
            success=True,
            reason=reason,
            timings=timings,
            duration_s=reference.duration,
            grasp_time_s=plan.grasp_time_s,
            solver=dict(
                iterations=plan.iterations,
                solve_time_s=plan.solve_time_s,
                objective=float(plan.objective),
                max_gap=float(plan.max_gap),
                grasp_position_error_m=position_error,
                grasp_index=plan.grasp_index,
            ),
            times=plan.times,
            states=plan.states,
            inputs=plan.inputs,
            hook_path=plan.states[:, 0:3],
            **encoded,
            **base,
        )

    def _start_state(self, job: PlanJob) -> tuple[tuple[Plan, float] | None, np.ndarray, int]:
        """Where ``job``'s plan starts from.

        Returns
        -------
        replaced
            The plan ``job`` replans and that plan's start [s, station clock], from
            :attr:`plans`; None for a plan without a previous one.
        initial
            ξ̃(0) (16,): the measured ``hook_state``, or from flight the previous plan's state
            at the start moved by ``carried_shift`` [m].
        elapsed
            N_rp, the steps the problem is shrunk by: those flown since the first plan's
            start, or for a new attempt :func:`attempt_steps`.
        """
        step = self.task.step_s
        replaced = None
        initial = np.asarray(job.hook_state, dtype=float)
        elapsed = 0
        if job.previous_plan_id is not None:
            if job.previous_plan_id not in self.plans:
                raise PipelineError(f"plan {job.previous_plan_id} is not known to the worker")
            replaced = self.plans[job.previous_plan_id]
            previous, previous_start = replaced
            shift = round((job.start_time - previous_start) / step)
            if shift < 0 or shift >= len(previous.states) - 1:
                raise PipelineError(f"start {shift} steps into plan {job.previous_plan_id}")
            elapsed = previous.problem.elapsed_steps + shift
            if job.from_flight:
                initial = previous.states[shift, :KAPPA].copy()
                initial[0:3] += job.carried_shift
        if job.new_attempt:
            if replaced is None or not job.from_flight:
                raise PipelineError("a new attempt is planned from the flying plan's state")
            elapsed = attempt_steps(self.task, job.window_lead_s)
        return replaced, initial, elapsed

    def _forecast(self, job: PlanJob, elapsed: int) -> tuple[PayloadForecast, float]:
        """The payload's forecast for ``job`` on the plan's grid over the duration left after
        ``elapsed`` steps, and how far past the measurement the twin ran for it [s]: to
        :data:`FORECAST_PAST_WINDOW_S` past the grasp window's end, held after that."""
        step = self.task.step_s
        duration = self.task.duration_s - elapsed * step
        lead = job.start_time - job.measured_at
        needed = min(duration, (self.task.grid()[1] - elapsed) * step + FORECAST_PAST_WINDOW_S)
        forecast = forecast_payload(
            self.predictor, self.measurement(job), lead, duration, step, needed
        )
        return forecast, lead + needed

    def _cold_plan(
        self, job: PlanJob, forecast: PayloadForecast, initial: np.ndarray, elapsed: int
    ) -> Plan:
        """The plan of ``job`` with a fresh choice of the grasp node, on a problem shrunk by
        ``elapsed`` steps; a new attempt's window is cut at its ``grasp_by``."""
        latest = None  # the node a new attempt grasps by
        if job.new_attempt and math.isfinite(job.grasp_by):
            latest = math.floor((job.grasp_by - job.start_time) / self.task.step_s + 1e-9)
        return self.planner.plan(forecast, initial, elapsed, latest)

    def _replan(
        self,
        job: PlanJob,
        forecast: PayloadForecast,
        initial: np.ndarray,
        elapsed: int,
        previous: Plan,
        previous_start: float,
    ) -> Plan:
        """The shrinking-horizon replan (Sec. III-C) of ``previous``, started at
        ``previous_start`` [s, station clock], ``elapsed`` steps on.

        Starting :data:`~groundstation.plan.options.RECHOOSE_LEAD_S` or more before the
        previous grasp it may choose the grasp node again. A failed replan of a plan not flown
        yet is planned again cold with more than :data:`COLD_FALLBACK_LEAD_S` between the
        request and the start.
        """
        grasp = previous.grasp_time_s
        rechoose = grasp is not None and previous_start + grasp - job.start_time >= (
            RECHOOSE_LEAD_S
        )
        plan = self.planner.replan(
            previous, elapsed, forecast, initial, job.iterations, rechoose=rechoose
        )
        if (
            not plan.success
            and elapsed == 0
            and job.start_time - job.requested_at > COLD_FALLBACK_LEAD_S
        ):  # not flown yet and time for a cold plan: the forecast moved too far to follow
            plan = self.planner.plan(forecast, initial)
        return plan

    def _gains_and_bundle(
        self, job: PlanJob, plan: Plan, timings: dict[str, float]
    ) -> tuple[Reference, dict]:
        """The reference of ``plan`` and the :class:`PlanOutcome` fields of its bundle.

        A plan whose head can fly the flown plan's gains (:meth:`_borrowed`) goes up as that
        head, its own gains left to :meth:`run_tail`; any other goes up whole with its own
        LTV-LQR gains and shift response. Records the gains the bundle flies in
        :attr:`schedules` (and the pending tail) and the wall-clock times ``lqr`` and
        ``encode`` [s] in ``timings``.
        """
        started = time.perf_counter()
        reference = plan_reference(self.model, plan, self.task.payload_mass_kg)
        carried = job.carried_shift if job.from_flight else (0.0, 0.0, 0.0)
        borrowed = None if job.new_attempt else self._borrowed(job, reference)
        gains_out: dict = {}
        if borrowed is None:
            schedule, response = self._own_gains(reference, plan.grasp_time_s)
            timings["lqr"] = time.perf_counter() - started
            started = time.perf_counter()
            bundle = bundle_stage(reference, schedule, job.plan_id, job.start_time, None, carried)[
                1
            ]  # whole: a head's own gains would end with it, and no replan could borrow them
            tail_offset = None
            self.schedules[job.plan_id] = (schedule, job.start_time, reference.start_time)
            gains_out = dict(
                gain_times=schedule.times, gains=schedule.gains, shift_response=response
            )
        else:
            tail_offset, schedule = borrowed
            timings["lqr"] = time.perf_counter() - started
            started = time.perf_counter()
            bundle = head_bundle(
                reference, None, job.plan_id, job.start_time, tail_offset, carried
            )  # fmt: skip
            self.schedules[job.plan_id] = (schedule, job.start_time, reference.start_time)
            self._pending_tails[job.plan_id] = _PendingTail(
                reference, plan.grasp_time_s, job.start_time, tail_offset
            )
        timings["encode"] = time.perf_counter() - started
        encoded = dict(
            bundle=bundle, tail_offset_s=tail_offset, tail_pending=borrowed is not None,
            **gains_out,
        )  # fmt: skip
        return reference, encoded

    def _own_gains(
        self, reference: Reference, grasp_time_s: float | None
    ) -> tuple[GainSchedule, ShiftResponse | None]:
        """The LTV-LQR gains along ``reference`` and, with a grasp, their shift response."""
        period = 1.0 / self.mission.controller.rate_hz
        schedule = solve_lqr(reference, self.linearization, self.weights, period=period).schedule
        response = None
        if reference.grasp_time is not None:
            response = shift_response(
                reference, schedule, self.linearization, grasp_time=grasp_time_s,
                cup_along_rod_m=-self.task.hook_cup_m[2],
            )  # fmt: skip
        return schedule, response

    def _borrowed(self, job: PlanJob, reference: Reference):
        """(head length [s], the flown plan's gains for the head) for a replan whose head can
        fly them (:func:`groundstation.bundling.borrowed_gains`), else None. The plan it
        replaces must be flying already when it is asked for: the drone lends the gains of
        the plan flying at the head's START and switch."""
        if job.previous_plan_id not in self.schedules:
            return None
        if job.requested_at < self.plans[job.previous_plan_id][1]:
            return None  # a refresh before the flown plan's start: nothing flies to lend
        offset = plan_split(reference)
        if offset is None:
            return None
        flown, flown_start, flown_origin = self.schedules[job.previous_plan_id]
        tail = self.tail_schedules.get(job.previous_plan_id)
        if tail is not None and job.start_time >= tail[3] - 1e-9:  # the tail lends then
            flown, flown_start, flown_origin, _ = tail
        gains = borrowed_gains(reference, job.start_time, flown, flown_start, flown_origin, offset)
        return None if gains is None else (offset, gains)

    def run_tail(self, plan_id: int) -> TailOutcome:
        """The own gains, shift response and tail bundle of replan ``plan_id`` whose head
        was made on borrowed gains; a replan of it switching in once the tail flies borrows
        these (one switching in before takes the tail's slot and borrows the head's)."""
        pending = self._pending_tails.pop(plan_id, None)
        if pending is None:
            raise PipelineError(f"plan {plan_id} has no tail waiting for its gains")
        started = time.perf_counter()
        schedule, response = self._own_gains(pending.reference, pending.grasp_time_s)
        lqr = time.perf_counter() - started
        started = time.perf_counter()
        tail = tail_bundle(
            pending.reference, schedule, plan_id, pending.start_time, pending.offset_s
        )
        encode = time.perf_counter() - started
        origin = pending.reference.start_time
        tail_at = pending.start_time + pending.offset_s
        self.tail_schedules[plan_id] = (schedule, pending.start_time, origin, tail_at)
        return TailOutcome(
            plan_id, True, "gains and tail", {"tail_lqr": lqr, "tail_encode": encode}, tail,
            schedule.times, schedule.gains, response,
        )  # fmt: skip
