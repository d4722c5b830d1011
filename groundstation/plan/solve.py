"""What a solve returns, how a solution is judged, the initial guess, and the IPOPT reference.

A solve never raises in the flight path: it returns a :class:`Plan` whose ``status`` says
what happened and whose ``message`` says why.
"""

import enum
import logging
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from groundstation.plan.problem import GraspProblem, cup_position
from groundstation.plan.transcription import EPSILON, KAPPA, NU, NX, Transcription

log = logging.getLogger(__name__)

FEASIBILITY_TOLERANCE = 1e-6
"""Largest shooting gap or complementarity-bound violation of a solution that counts."""


class PlanStatus(enum.Enum):
    SOLVED = "solved"
    NOT_CONVERGED = "not_converged"
    INFEASIBLE = "infeasible"


@dataclass(frozen=True)
class Plan:
    """A solution of the OCP (15) and how it was obtained.

    Attributes
    ----------
    states
        (N + 1, 17) [ξ̃, κ] at the nodes.
    inputs
        (N, 5) [F, τ, ε] on the stages.
    grasp_index
        The node k where ε is largest (κ drops from 1 to 0 across it), or None.
    objective
        Cost J of eq. (15a).
    max_gap, max_complementarity
        Largest |shooting gap| and largest violation of the complementarity bounds.
    timings
        Named wall-clock times of the solve's parts [s].
    """

    status: PlanStatus
    message: str
    problem: GraspProblem | None
    states: np.ndarray
    inputs: np.ndarray
    grasp_index: int | None
    objective: float
    iterations: int
    solve_time_s: float
    max_gap: float
    max_complementarity: float
    timings: dict[str, float] = field(default_factory=dict)
    lam_g: np.ndarray | None = None
    """Constraint multipliers, to warm-start the next solve."""
    hessian: np.ndarray | None = None
    """The SQP's last Hessian blocks (per stage), to warm-start the next solve."""

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SOLVED

    @property
    def step(self) -> float:
        return float("nan") if self.problem is None else self.problem.step

    @property
    def grasp_time_s(self) -> float | None:
        return None if self.grasp_index is None else self.grasp_index * self.step

    @property
    def times(self) -> np.ndarray:
        return np.arange(len(self.states)) * self.step

    def grasp_errors(self) -> tuple[float, float, float]:
        """(cup position [m], velocity [m/s], yaw [rad]) errors at the grasp node (eq. 9, 12)."""
        k, p = self.grasp_index, self.problem
        if k is None:
            return (np.inf, np.inf, np.inf)
        x = self.states[k]
        yaw = float(np.angle(np.exp(1j * (x[8] - p.grasp_yaw[k]))))
        cup = np.asarray(cup_position(ca.DM(x[:16]), p.task.hook_cup_m)).ravel()
        return (
            float(np.linalg.norm(cup - p.grasp_position[k])),
            float(np.linalg.norm(x[3:6] - p.grasp_velocity[k])),
            abs(yaw),
        )


def failed_plan(problem: GraspProblem | None, status: PlanStatus, message: str) -> Plan:
    """A plan that says why there is none (``problem`` is None if none could be built)."""
    n = 0 if problem is None else problem.horizon
    return Plan(
        status=status,
        message=message,
        problem=problem,
        states=np.full((n + 1, NX), np.nan),
        inputs=np.full((n, NU), np.nan),
        grasp_index=None,
        objective=np.inf,
        iterations=0,
        solve_time_s=0.0,
        max_gap=np.inf,
        max_complementarity=np.inf,
    )


def initial_guess(
    problem: GraspProblem, transcription: Transcription, grasp_node: int
) -> np.ndarray:
    """A guess that already meets the payload at ``grasp_node``.

    The hook goes in straight lines from its start to the forecast's grasp point, where it
    has the grasp velocity and yaw, then to the target; the drone hovers level with the rod
    hanging; κ drops to 0 across the grasp node and ε = 1 there, so that node's
    complementarity rows hold from the start (an SQP can only keep a grasp where its guess
    has one, see the transcription's notes).
    """
    n, end = problem.horizon, problem.active_horizon
    t = np.arange(n + 1) * problem.step
    knots = [0.0, t[grasp_node], t[end]]
    start, target = problem.initial_state, problem.terminal_state
    yaw = problem.grasp_yaw[grasp_node]
    forward, _, up = problem.task.hook_cup_m
    # the rod end where, hanging straight, it puts the cup on the payload's loop
    meet = problem.grasp_position[grasp_node] - np.array(
        [forward * np.cos(yaw), forward * np.sin(yaw), up]
    )
    states = np.zeros((n + 1, NX))
    for axis in range(3):
        states[:, axis] = np.interp(t, knots, [start[axis], meet[axis], target[axis]])
    states[:, 3:6] = np.gradient(states[:, 0:3], problem.step, axis=0)
    states[grasp_node, 3:6] = problem.grasp_velocity[grasp_node]
    states[:, 8] = np.interp(t, knots, [start[8], problem.grasp_yaw[grasp_node], target[8]])
    states[0, :16] = start
    states[:, KAPPA] = np.where(np.arange(n + 1) <= grasp_node, problem.initial_kappa, 0.0)
    inputs = np.zeros((n, NU))
    inputs[:, 0:4] = problem.input_reference
    inputs[grasp_node, EPSILON] = problem.initial_kappa
    return transcription.join(states, inputs)


def judge(
    problem: GraspProblem,
    transcription: Transcription,
    w: np.ndarray,
    iterations: int,
    solve_time: float,
    solver_message: str,
    timings: dict[str, float] | None = None,
) -> Plan:
    """Read a solution and judge it: solved means primal feasible and one grasp in the window."""
    p = transcription.parameters(problem).ravel()
    f, g = (np.asarray(v).ravel() for v in transcription.objective_and_constraints(w, p))
    lbg, ubg = transcription.constraint_bounds
    gap_rows = transcription.is_gap_row
    gap = float(np.max(np.abs(g[gap_rows])))
    comp = float(np.max(np.maximum(g - ubg, lbg - g)[~gap_rows], initial=0.0))
    states, inputs = transcription.split(w)
    lo, hi = problem.window
    epsilon = inputs[:, EPSILON]
    grasp_index = int(np.argmax(epsilon)) if epsilon.max() > 0.5 else None
    status, message = PlanStatus.SOLVED, solver_message
    if not np.isfinite(gap) or max(gap, comp) > FEASIBILITY_TOLERANCE:
        status = PlanStatus.NOT_CONVERGED
        message = f"{solver_message}; residuals gap {gap:.1e}, complementarity {comp:.1e}"
    elif grasp_index is None or not lo <= grasp_index <= hi:
        status = PlanStatus.NOT_CONVERGED
        message = f"{solver_message}; no grasp node with ε > 0.5 inside the window"
    plan = Plan(
        status=status,
        message=message,
        problem=problem,
        states=states,
        inputs=inputs,
        grasp_index=grasp_index,
        objective=float(f[0]),
        iterations=iterations,
        solve_time_s=solve_time,
        max_gap=gap,
        max_complementarity=comp,
        timings=timings or {},
    )
    yaw_error = plan.grasp_errors()[2]
    if status is PlanStatus.SOLVED and yaw_error > problem.task.tolerance.yaw_rad:
        # its row allows far less than the tolerance: this is a half turn the row missed
        message = f"{solver_message}; yaw {yaw_error:.3f} rad off the loop's axis at the grasp"
        plan = replace(plan, status=PlanStatus.NOT_CONVERGED, message=message)
    return plan


class IpoptSolver:
    """IPOPT (exact Hessian, MUMPS) on the transcription: the reference for the SQP."""

    def __init__(self, transcription: Transcription, max_iter: int = 1000) -> None:
        self.transcription = transcription
        self._solver = ca.nlpsol(
            "grasp_ipopt",
            "ipopt",
            transcription.nlp,
            {
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",  # no banner on stdout (it would break --json output)
                "print_time": False,
                "ipopt.max_iter": max_iter,
                "ipopt.tol": 1e-8,
                "ipopt.constr_viol_tol": 1e-9,
                # Start at the guess itself rather than pushed into the interior: an
                # interior point spreads ε over the whole window, where the complementarity
                # rows are degenerate (465 iterations instead of 23 on an 8 s task).
                "ipopt.bound_push": 1e-8,
                "ipopt.bound_frac": 1e-8,
            },
        )

    def solve(
        self, problem: GraspProblem, guess: np.ndarray, grasp_node: int | None = None
    ) -> Plan:
        """Solve from ``guess``; with ``grasp_node`` the grasp is pinned there."""
        tr = self.transcription
        lbw, ubw = tr.bounds(problem, grasp_node)
        lbg, ubg = tr.constraint_bounds
        started = time.perf_counter()
        result = self._solver(
            x0=np.clip(guess, lbw, ubw),
            p=tr.parameters(problem).ravel(),
            lbx=lbw,
            ubx=ubw,
            lbg=lbg,
            ubg=ubg,
        )
        elapsed = time.perf_counter() - started
        stats = self._solver.stats()
        plan = judge(
            problem,
            tr,
            np.asarray(result["x"]).ravel(),
            int(stats.get("iter_count", -1)),
            elapsed,
            f"ipopt: {stats.get('return_status', 'unknown')}",
        )
        log.info("%s in %d iterations, %.2f s", plan.message, plan.iterations, elapsed)
        return plan
