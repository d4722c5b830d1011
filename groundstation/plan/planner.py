"""The planner: choose the grasp node, solve, and replan on the shrinking horizon.

The OCP (15) is a mathematical program with complementarity constraints. An SQP can only
keep a grasp where its initial guess has one (at a node with ε = 0 and e ≠ 0 the linearized
complementarity freezes ε), so the planner chooses the node itself: with the grasp pinned at
a node the problem is smooth and the exact-Hessian SQP converges in a handful of iterations.
The objective J(k) over the grasp nodes k is searched: a few SQP iterations at each of
:data:`COARSE_CANDIDATES` nodes spread over the window rank them; then successive parabolic
interpolation around the best (the vertex through it and its solved neighbours, else its
neighbour), each node solved to the ranking tolerance and warm-started from the nearest
solved one, until both neighbours of the best are worse; the winner alone is solved to full
accuracy. On the four shipped tasks that is 7-9 node solves and 28-56 SQP iterations (it
was about 11 solves and 90-120 iterations with a fixed coarse-to-fine halving). The result
is a solution of the same transcription IPOPT solves, with ε one-hot at the best node.

A replan (paper Sec. III-C, end) shifts the previous plan and its multipliers by the steps
flown, takes the measured state as the new start, keeps the grasp node, and runs real-time
iterations (one QP each) until its residuals are below :data:`REPLAN_TOLERANCE`.
"""

import logging
import time
from dataclasses import replace

import numpy as np

from groundstation.errors import ConfigError
from groundstation.model.params import AerialManipulator
from groundstation.plan.forecast import PayloadForecast
from groundstation.plan.problem import GraspProblem, GraspTask, build_problem
from groundstation.plan.solve import (
    IpoptSolver,
    Plan,
    PlanStatus,
    failed_plan,
    initial_guess,
    judge,
)
from groundstation.plan.sqp import SqpSolver
from groundstation.plan.transcription import EPSILON, KAPPA, Transcription, transcribe

log = logging.getLogger(__name__)

COARSE_CANDIDATES = 4
"""Grasp nodes tried evenly over the window before the search narrows."""
COARSE_ITERATIONS = 3
"""SQP iterations of a coarse candidate: enough to rank nodes 15 steps apart (its J is then
within about 2 % of the converged one, while they differ by 10 % or more)."""
COARSE_CONVEXIFY = True
"""Whether coarse candidates use clipped Hessian blocks from the start."""
COARSE_VIOLATION = 0.05
"""Largest violation of a coarse candidate whose objective may rank it."""
RANKING_TOLERANCE = 1e-5
"""SQP tolerance of the solves that only rank grasp nodes (relative change of J and largest
violation). Neighbouring nodes near the optimum differ by about 1e-3 in J, so this ranks
them; the winner alone is then solved to :data:`FINAL_TOLERANCE`."""
RANKING_ITERATIONS = 8
"""SQP iterations allowed to a ranking solve."""
FINAL_TOLERANCE = 1e-7
"""SQP tolerance of the winner's solve: its residuals end well below the 1e-6 that "solved"
asks for, and its objective moved by less than 1e-7 relative in its last step."""
RANKING_VIOLATION = 1e-3
"""Largest constraint violation of a solve whose objective may rank its grasp node."""
REPLAN_ITERATIONS = 3
"""Real-time iterations a replan may take (one QP each)."""
REPLAN_TOLERANCE = 1e-7
"""A replan stops iterating once its residuals are below this (and J has settled)."""
SHIFT_MULTIPLIERS = True
"""Shift the previous plan's multipliers with its trajectory (they are per stage too)."""
WARM_DISTANCE = 6
"""A node is warm-started from the nearest solved node at most this many nodes away (its
trajectory moved by the shift of ε); farther ones start from the initial guess."""


class GraspPlanner:
    """Plans and replans one task; the solvers are built once, at construction."""

    def __init__(
        self,
        task: GraspTask,
        params: AerialManipulator | None = None,
        compile_functions: bool = True,
    ) -> None:
        self.task = task
        self.params = params or AerialManipulator()
        started = time.perf_counter()
        self.transcription: Transcription = transcribe(task, self.params)
        self.sqp = SqpSolver(self.transcription, compile_functions=compile_functions)
        self.build_time_s = time.perf_counter() - started
        self._ipopt: IpoptSolver | None = None
        self._results: list = []

    def problem(self, forecast, initial_state, elapsed_steps: int = 0) -> GraspProblem:
        return build_problem(self.task, forecast, initial_state, self.params, elapsed_steps)

    # -- cold solve ---------------------------------------------------------------------

    def plan(self, forecast: PayloadForecast, initial_state) -> Plan:
        """Solve from scratch: search the grasp node, solving the pinned problem at each."""
        started = time.perf_counter()
        self._results = []
        try:
            problem = self.problem(forecast, initial_state)
        except ConfigError as error:
            return failed_plan(None, PlanStatus.INFEASIBLE, str(error))
        reason = unreachable(problem)
        if reason:
            return failed_plan(problem, PlanStatus.INFEASIBLE, reason)
        solved: dict[int, tuple[float, object]] = {}
        lo, hi = problem.window
        timings = {"coarse": 0.0, "refine": 0.0, "final": 0.0}
        phase_started = time.perf_counter()
        candidates = np.unique(np.linspace(lo, hi, COARSE_CANDIDATES).round().astype(int))
        for node in candidates:  # a rough ranking: a few iterations each
            solved[int(node)] = self._pinned(
                problem,
                int(node),
                None,
                max_iter=COARSE_ITERATIONS,
                violation=COARSE_VIOLATION,
                convexify=COARSE_CONVEXIFY,
            )
        timings["coarse"] = time.perf_counter() - phase_started
        phase_started = time.perf_counter()
        while True:  # successive parabolic interpolation over the nodes
            best = min(solved, key=lambda k: solved[k][0])
            if np.isfinite(solved[best][0]) and not solved[best][1].converged:
                # a rough candidate leads: finish it before trusting its objective
                score, result = self._pinned(problem, best, solved[best][1], reuse=True)
                solved[best] = (score if result.converged else np.inf, result)
                continue
            node = _next_node(solved, lo, hi)
            if node is None:
                break
            near = _nearest(solved, node)
            warm = solved[near][1] if abs(near - node) <= WARM_DISTANCE else None
            solved[node] = self._pinned(problem, node, warm)
        timings["refine"] = time.perf_counter() - phase_started
        phase_started = time.perf_counter()
        best = min(solved, key=lambda k: solved[k][0])
        if np.isfinite(solved[best][0]):
            solved[best] = self._pinned(
                problem, best, solved[best][1], tolerance=FINAL_TOLERANCE, max_iter=30, reuse=True
            )
        timings["final"] = time.perf_counter() - phase_started
        best = min(solved, key=lambda k: solved[k][0])
        objective, result = solved[best]
        elapsed = time.perf_counter() - started
        if not np.isfinite(objective) or not result.converged:
            return failed_plan(
                problem,
                PlanStatus.NOT_CONVERGED,
                f"no grasp node of {lo}..{hi} gave a converged plan",
            )
        iterations = sum(r.iterations for r in self._results)
        plan = judge(
            problem,
            self.transcription,
            result.w,
            iterations,
            elapsed,
            f"sqp: best of {len(solved)} grasp nodes, {result.message}",
            {
                **timings,
                "qp": sum(r.qp_time_s for r in self._results),
                "evaluation": sum(r.eval_time_s for r in self._results),
                "node_solves": float(len(solved)),
                "qp_interior_iterations": float(sum(r.qp_iterations for r in self._results)),
            },
        )
        return replace(plan, lam_g=result.lam_g)

    def _pinned(
        self,
        problem: GraspProblem,
        node: int,
        warm,
        tolerance: float = RANKING_TOLERANCE,
        max_iter: int = RANKING_ITERATIONS,
        reuse: bool = False,
        violation: float = RANKING_VIOLATION,
        convexify: bool = False,
    ):
        """(score, result) of the problem with the grasp pinned at ``node``.

        The score is the objective where the solution is nearly feasible (a ranking of
        unconverged solves), else infinite. ``warm`` is a result to start from (its grasp is
        moved to ``node``; with ``reuse`` it is at ``node`` already and is continued).
        """
        tr = self.transcription
        if warm is None:
            guess, lam = initial_guess(problem, tr, node), None
        elif reuse:
            guess, lam = warm.w, warm.lam_g
        else:
            guess, lam = _move_grasp(tr, warm.w, node, problem.initial_kappa), warm.lam_g
        lbw, ubw = tr.bounds(problem, node)
        result = self.sqp.solve(
            guess,
            tr.parameters(problem),
            lbw,
            ubw,
            lam,
            max_iter=max_iter,
            tolerance=tolerance,
            convexify=convexify,
        )
        self._results.append(result)
        objective = result.objective if result.max_violation < violation else np.inf
        log.debug(
            "grasp node %d: %s, J = %.6g, violation %.1e",
            node,
            result.message,
            result.objective,
            result.max_violation,
        )
        return objective, result

    # -- replanning ---------------------------------------------------------------------

    def replan(
        self,
        previous: Plan,
        elapsed_steps: int,
        forecast: PayloadForecast,
        initial_state,
        iterations: int = REPLAN_ITERATIONS,
    ) -> Plan:
        """Replan after ``elapsed_steps`` steps from the first plan's start (Sec. III-C).

        ``forecast`` starts now; ``initial_state`` is the measured ξ̃ now. The previous plan
        is shifted to start now, the grasp node moves with it, and at most ``iterations``
        full SQP steps (real-time iterations, one QP each) are taken from there, stopping
        as soon as the residuals are below :data:`REPLAN_TOLERANCE`. ``iterations=1`` is the
        paper's single real-time iteration; its residuals are then those of one Newton step
        (about 1e-4 after a 3 cm perturbation), which the plan's status reports.
        """
        started = time.perf_counter()
        try:
            problem = self.problem(forecast, initial_state, elapsed_steps)
        except ConfigError as error:
            return failed_plan(previous.problem, PlanStatus.INFEASIBLE, str(error))
        shift = elapsed_steps - previous.problem.elapsed_steps
        if previous.grasp_index is None or shift < 0:
            return failed_plan(
                problem,
                PlanStatus.INFEASIBLE,
                "replanning needs a previous plan with a grasp, earlier in time",
            )
        lo, hi = problem.window
        node = int(np.clip(previous.grasp_index - shift, lo, hi))
        tr = self.transcription
        guess = _shifted(tr, problem, previous, shift)
        guess = _move_grasp(tr, guess, node, problem.initial_kappa)
        lbw, ubw = tr.bounds(problem, node)
        lam = getattr(previous, "lam_g", None)
        if lam is not None and SHIFT_MULTIPLIERS:
            lam = self.sqp.shifted_multipliers(lam, shift)
        prepared = time.perf_counter()
        result = self.sqp.solve(
            guess,
            tr.parameters(problem),
            lbw,
            ubw,
            lam,
            max_iter=iterations,
            tolerance=REPLAN_TOLERANCE,
            line_search=False,
        )
        solved = time.perf_counter()
        plan = judge(
            problem,
            tr,
            result.w,
            result.iterations,
            solved - started,
            f"sqp-rti: {result.iterations} iterations after a {shift}-step shift",
            {
                "preparation": prepared - started,
                "sqp": solved - prepared,
                "qp": result.qp_time_s,
                "evaluation": result.eval_time_s,
                "qp_interior_iterations": float(result.qp_iterations),
            },
        )
        plan = replace(plan, lam_g=result.lam_g)
        plan.timings["judge"] = time.perf_counter() - solved
        return replace(plan, solve_time_s=time.perf_counter() - started)

    # -- reference ----------------------------------------------------------------------

    def reference_plan(
        self, forecast: PayloadForecast, initial_state, guess_node: int | None = None
    ) -> Plan:
        """IPOPT on the same transcription, free, then polished with the grasp pinned.

        IPOPT starts from the guess that meets the payload at ``guess_node`` (default: the
        window's centre). Started at the guess itself (see :class:`IpoptSolver`) it stays
        near that node, as any local method of a complementarity problem does; its ε keeps
        a small spread over neighbouring nodes, so the node with the largest ε is then
        pinned and the smooth problem re-solved (the literature's "polishing" step).
        """
        if self._ipopt is None:
            self._ipopt = IpoptSolver(self.transcription)
        problem = self.problem(forecast, initial_state)
        lo, hi = problem.window
        tr = self.transcription
        node = (lo + hi) // 2 if guess_node is None else guess_node
        free = self._ipopt.solve(problem, initial_guess(problem, tr, node))
        if free.grasp_index is None:
            return free
        polished = self._ipopt.solve(problem, tr.join(free.states, free.inputs), free.grasp_index)
        return replace(
            polished,
            iterations=free.iterations + polished.iterations,
            solve_time_s=free.solve_time_s + polished.solve_time_s,
            message=f"{free.message}, polished at node {free.grasp_index}: {polished.message}",
        )


def unreachable(problem: GraspProblem) -> str | None:
    """Why the task cannot be done, if that is plain before solving; else None.

    The hook cannot meet the payload anywhere in the window if even at the window's end the
    straight-line distance exceeds what the speed bound allows.
    """
    task = problem.task
    low, high = np.array(task.arena_min_m), np.array(task.arena_max_m)
    for name, point in (
        ("target", problem.terminal_state[0:3]),
        ("start", problem.initial_state[0:3]),
    ):
        if np.any(point < low) or np.any(point > high):
            return f"the {name} {np.round(point, 3).tolist()} m is outside the flying space"
    speed = float(np.linalg.norm(problem.initial_state[3:6]))
    if speed > task.max_speed_m_s:
        return f"the hook moves at {speed:.2f} m/s, above the plan's bound {task.max_speed_m_s}"
    lo, hi = problem.window
    start = problem.initial_state[0:3]
    times = np.arange(lo, hi + 1) * problem.step
    distance = np.linalg.norm(problem.grasp_position[lo : hi + 1] - start, axis=1)
    if np.all(distance > task.max_speed_m_s * times):
        return (
            f"the payload is out of reach in the window: at best {distance.min():.2f} m away "
            f"with at most {task.max_speed_m_s} m/s"
        )
    window = problem.grasp_position[lo : hi + 1]
    inside = np.all(window >= low, axis=1) & np.all(window <= high, axis=1)
    if not np.any(inside):
        return "the payload stays outside the flying space during the whole window"
    return None


def _next_node(solved: dict, lo: int, hi: int) -> int | None:
    """The next grasp node to solve, or None when the best one's neighbours are both worse.

    J over the grasp nodes is smooth and usually unimodal near its minimum: the vertex of
    the parabola through the best node and its nearest solved neighbours on either side is
    tried (rounded to a node not solved yet); where that gives nothing new, the unsolved
    neighbour of the best node on the vertex's side, then the other one.
    """
    finite = {k: v[0] for k, v in solved.items() if np.isfinite(v[0])}
    if not finite:
        return None
    best = min(finite, key=finite.get)
    neighbours = [k for k in (best - 1, best + 1) if lo <= k <= hi and k not in solved]
    if not neighbours:
        return None
    left = max((k for k in finite if k < best), default=None)
    right = min((k for k in finite if k > best), default=None)
    vertex = None
    if left is not None and right is not None:
        a, b, c = left, best, right
        fa, fb, fc = finite[a], finite[b], finite[c]
        denominator = (b - a) * (fb - fc) - (b - c) * (fb - fa)
        if denominator != 0:
            numerator = (b - a) ** 2 * (fb - fc) - (b - c) ** 2 * (fb - fa)
            vertex = b - 0.5 * numerator / denominator
            candidate = int(np.clip(round(vertex), a + 1, c - 1))
            if candidate not in solved and lo <= candidate <= hi:
                return candidate
    elif left is not None or right is not None:
        # the best node is the last solved one on its side: look beyond it, toward the edge
        vertex = best + (1 if left is not None else -1)
    side = 1 if vertex is not None and vertex > best else -1
    for k in (best + side, best - side):
        if k in neighbours:
            return k
    return None


def _nearest(solved: dict, node: int) -> int:
    finite = [k for k in solved if np.isfinite(solved[k][0])] or list(solved)
    return min(finite, key=lambda k: abs(k - node))


def _move_grasp(tr: Transcription, w: np.ndarray, node: int, kappa0: float) -> np.ndarray:
    """``w`` with ε one-hot at ``node`` and κ following it."""
    states, inputs = tr.split(w)
    states, inputs = states.copy(), inputs.copy()
    inputs[:, EPSILON] = 0.0
    inputs[node, EPSILON] = kappa0
    states[:, KAPPA] = np.where(np.arange(len(states)) <= node, kappa0, 0.0)
    return tr.join(states, inputs)


def _shifted(tr: Transcription, problem: GraspProblem, previous: Plan, shift: int) -> np.ndarray:
    """The previous plan started ``shift`` nodes later, its tail held at the terminal hover."""
    n = tr.horizon
    states = np.empty_like(previous.states)
    inputs = np.empty_like(previous.inputs)
    states[: n + 1 - shift] = previous.states[shift:]
    states[n + 1 - shift :] = previous.states[-1]
    inputs[: n - shift] = previous.inputs[shift:]
    inputs[n - shift :] = np.append(problem.hover_input, 0.0)
    states[0, :16] = problem.initial_state
    return tr.join(states, inputs)
