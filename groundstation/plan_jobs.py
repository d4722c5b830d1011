"""The planning worker's requests and answers: a :class:`PlanJob` in, a :class:`PlanOutcome`
out and, after a replan whose head flies borrowed gains, a :class:`TailOutcome` with the rest.

:class:`groundstation.pipeline.PipelineWorker` runs the jobs; times are on the station clock
[s] unless said otherwise.
"""

import math
from dataclasses import dataclass, field, replace

import numpy as np

from groundstation.control.shift_response import ShiftResponse
from groundstation.estimate.tracks import BodyTrack
from groundstation.plan.forecast import PayloadForecast
from groundstation.plan.options import PlannerOptions


@dataclass(frozen=True)
class PlanJob:
    """One request to the worker (station clock [s] throughout).

    ``hook_state`` is the measured ξ̃ (16,) at ``measured_at``; ``previous_plan_id`` and
    ``from_flight`` as in :class:`groundstation.mission.state_machine.RequestPlan`.
    """

    plan_id: int
    start_time: float
    measured_at: float
    car: BodyTrack
    trailer: BodyTrack
    payload: BodyTrack
    hook_state: np.ndarray
    previous_plan_id: int | None = None
    from_flight: bool = False
    revealed_parts: tuple[int, ...] = ()
    iterations: int = PlannerOptions.replan_iterations
    """SQP iterations of a replan (the planner's real-time iterations unless the station
    gives it more time: :mod:`groundstation.mission.commands`)."""
    dolly: BodyTrack | None = None
    """Tracked dolly, if the mocap has one; else estimated
    (:func:`~groundstation.estimate.tracks.dolly_from_drawbar`)."""
    start_window_s: float = 0.0
    """A cold plan may start up to this long after ``start_time`` [s]: see
    :meth:`~groundstation.pipeline.PipelineWorker.best_start`."""
    requested_at: float = -math.inf
    """When the station asked [s]; a failed replan is planned again cold only with time left
    (:data:`~groundstation.pipeline.COLD_FALLBACK_LEAD_S`) between this and its start."""
    carried_shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """With ``from_flight``: the reference shift the station has asked of the previous
    plan (terminal guidance) [m, world]. The replan starts from the previous plan's state
    moved by it, where the drone's shifted reference is, and its bundle carries it, so that
    the drone takes it off its shift at the switch (:class:`~drivers.protocol.bundle.Bundle`)."""
    steer: float | None = None
    """The UGV's steering command [rad] (:class:`~groundstation.mission.ugv_shadow.UgvShadow`),
    or None: read off the yaw rate."""
    new_attempt: bool = False
    """A new attempt at the grasp after a miss (with ``previous_plan_id`` and
    ``from_flight``): a cold plan from the previous plan's state at the start, its grasp
    window moved to open ``window_lead_s`` after the start
    (:func:`~groundstation.pipeline.attempt_steps`)."""
    window_lead_s: float = 0.0
    grasp_by: float = math.inf
    """A new attempt grasps by then [s, station clock]: its window is cut there."""


@dataclass(frozen=True)
class PlanOutcome:
    """What the worker hands back: the plan's verdict, its bundle and what to log."""

    plan_id: int
    success: bool
    reason: str
    start_time: float
    timings: dict[str, float]
    """Wall-clock time of each stage [s]: predict, plan, lqr (the reference, the gains and
    their shift response; only the reference for a head on borrowed gains), encode."""
    duration_s: float = math.nan
    grasp_time_s: float | None = None
    bundle: bytes = b""
    """The plan's bundle, or its head when it flies in two parts
    (:mod:`groundstation.bundling`)."""
    tail: bytes = b""
    """The rest of the plan from ``tail_offset_s`` on, once its :class:`TailOutcome` came
    (:meth:`with_tail`); empty before and for a plan in one part."""
    tail_offset_s: float | None = None
    """Where the tail starts [s, plan time], or None (one part)."""
    tail_pending: bool = False
    """The head flies borrowed gains (:func:`groundstation.bundling.borrowed_gains`) and the
    tail, with the plan's own gains and shift response, comes from
    :meth:`~groundstation.pipeline.PipelineWorker.run_tail`."""
    solver: dict = field(default_factory=dict)
    """iterations, solve_time_s, objective, max_gap, grasp position error [m]."""
    times: np.ndarray | None = None
    states: np.ndarray | None = None
    inputs: np.ndarray | None = None
    hook_path: np.ndarray | None = None
    """Planned hook positions (N + 1, 3) [m]."""
    forecast: PayloadForecast | None = None
    predicted_s: float = math.nan
    """How far past its measurement the twin ran for ``forecast`` [s] (the rest is held)."""
    gain_times: np.ndarray | None = None
    gains: np.ndarray | None = None
    shift_response: ShiftResponse | None = None
    """How the hook at the grasp answers a reference shift (terminal guidance), or None
    for a plan without a grasp (or whose tail is pending)."""

    def with_tail(self, tail: "TailOutcome") -> "PlanOutcome":
        """This plan with its tail's bundle, own gains and shift response (``tail`` made by
        :meth:`~groundstation.pipeline.PipelineWorker.run_tail` for this plan, successfully)."""
        return replace(
            self, tail=tail.tail, tail_pending=False, gain_times=tail.gain_times,
            gains=tail.gains, shift_response=tail.shift_response,
        )  # fmt: skip


@dataclass(frozen=True)
class TailOutcome:
    """The second half of a replan whose head flies borrowed gains: its own gains, their
    shift response and the tail bundle
    (:meth:`~groundstation.pipeline.PipelineWorker.run_tail`)."""

    plan_id: int
    success: bool
    reason: str
    timings: dict[str, float]
    """Wall-clock time [s] of ``tail_lqr`` (gains and shift response) and ``tail_encode``."""
    tail: bytes = b""
    gain_times: np.ndarray | None = None
    gains: np.ndarray | None = None
    shift_response: ShiftResponse | None = None
