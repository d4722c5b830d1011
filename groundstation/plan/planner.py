"""The planner: choose the grasp node, solve, and replan on the shrinking horizon.

The OCP (15) is a mathematical program with complementarity constraints. An SQP can only
keep a grasp where its initial guess has one (at a node with ε = 0 and e ≠ 0 the linearized
complementarity freezes ε), so the planner chooses the node itself: with the grasp pinned at
a node the problem is smooth and the exact-Hessian SQP converges in a handful of iterations;
the objective as a function of the grasp node is searched over the window, coarsely and then
around the best node, each solve warm-started from the nearest one already solved. The
result is a solution of the same transcription IPOPT solves, with ε one-hot at the best node.

A replan (paper Sec. III-C, end) shifts the previous plan by the steps flown, takes the
measured state as the new start, keeps the grasp node, and runs real-time iterations.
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

COARSE_CANDIDATES = 5
"""Grasp nodes tried evenly over the window before the search narrows."""
COARSE_ITERATIONS = 8
"""SQP iterations given to each coarse candidate: enough to rank them."""
RANKING_VIOLATION = 1e-3
"""Largest constraint violation of a solve whose objective may rank its grasp node."""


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

    def problem(self, forecast, initial_state, elapsed_steps: int = 0) -> GraspProblem:
        return build_problem(self.task, forecast, initial_state, self.params, elapsed_steps)

    # -- cold solve ---------------------------------------------------------------------

    def plan(self, forecast: PayloadForecast, initial_state) -> Plan:
        """Solve from scratch: search the grasp node, solving the pinned problem at each."""
        started = time.perf_counter()
        try:
            problem = self.problem(forecast, initial_state)
        except ConfigError as error:
            return failed_plan(None, PlanStatus.INFEASIBLE, str(error))
        reason = unreachable(problem)
        if reason:
            return failed_plan(problem, PlanStatus.INFEASIBLE, reason)
        solved: dict[int, tuple[float, object]] = {}
        lo, hi = problem.window
        candidates = np.unique(np.linspace(lo, hi, COARSE_CANDIDATES).round().astype(int))
        for node in candidates:  # a rough ranking: a few iterations each
            solved[int(node)] = self._pinned(problem, int(node), None, COARSE_ITERATIONS)
        step = max(1, int(np.diff(candidates).max(initial=1)) // 2)
        finished: set[int] = set()  # nodes given the full iteration budget
        while True:  # narrow around the best node until neighbours one step away are known
            best = min(solved, key=lambda k: solved[k][0])
            if not np.isfinite(solved[best][0]):
                break
            if not solved[best][1].converged:
                if best in finished:
                    solved[best] = (np.inf, solved[best][1])
                else:
                    solved[best] = self._pinned(problem, best, solved[best][1])
                    finished.add(best)
                continue
            new = [k for k in (best - step, best + step) if lo <= k <= hi and k not in solved]
            for node in new:
                solved[node] = self._pinned(problem, node, solved[_nearest(solved, node)][1])
                finished.add(node)
            if not new and step == 1:
                break
            if not new:
                step = max(1, step // 2)
        best = min(solved, key=lambda k: solved[k][0])
        objective, result = solved[best]
        elapsed = time.perf_counter() - started
        if not np.isfinite(objective) or not result.converged:
            return failed_plan(
                problem,
                PlanStatus.NOT_CONVERGED,
                f"no grasp node of {lo}..{hi} gave a converged plan",
            )
        iterations = sum(r.iterations for _, r in solved.values() if r is not None)
        plan = judge(
            problem,
            self.transcription,
            result.w,
            iterations,
            elapsed,
            f"sqp: best of {len(solved)} grasp nodes, {result.message}",
            {
                "qp": sum(r.qp_time_s for _, r in solved.values() if r is not None),
                "evaluation": sum(r.eval_time_s for _, r in solved.values() if r is not None),
            },
        )
        return replace(plan, lam_g=result.lam_g)

    def _pinned(self, problem: GraspProblem, node: int, warm, max_iter: int = 30):
        """(score, result) of the problem with the grasp pinned at ``node``.

        The score is the objective where the solution is nearly feasible (a ranking of
        unconverged coarse solves), else infinite.
        """
        tr = self.transcription
        if warm is None:
            guess, lam = initial_guess(problem, tr, node), None
        else:
            guess, lam = _move_grasp(tr, warm.w, node, problem.initial_kappa), warm.lam_g
        lbw, ubw = tr.bounds(problem, node)
        result = self.sqp.solve(guess, tr.parameters(problem), lbw, ubw, lam, max_iter=max_iter)
        objective = result.objective if result.max_violation < RANKING_VIOLATION else np.inf
        log.debug("grasp node %d: %s, J = %.6g", node, result.message, result.objective)
        return objective, result

    # -- replanning ---------------------------------------------------------------------

    def replan(
        self,
        previous: Plan,
        elapsed_steps: int,
        forecast: PayloadForecast,
        initial_state,
        iterations: int = 3,
    ) -> Plan:
        """Replan after ``elapsed_steps`` steps from the first plan's start (Sec. III-C).

        ``forecast`` starts now; ``initial_state`` is the measured ξ̃ now. The previous plan
        is shifted to start now, the grasp node moves with it, and ``iterations`` full SQP
        steps (real-time iterations) are taken from there.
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
        result = self.sqp.solve(
            guess, tr.parameters(problem), lbw, ubw, lam, max_iter=iterations, line_search=False
        )
        elapsed = time.perf_counter() - started
        plan = judge(
            problem,
            tr,
            result.w,
            result.iterations,
            elapsed,
            f"sqp-rti: {result.iterations} iterations after a {shift}-step shift",
            {"qp": result.qp_time_s, "evaluation": result.eval_time_s},
        )
        return replace(plan, lam_g=result.lam_g)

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
