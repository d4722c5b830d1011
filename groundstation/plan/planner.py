"""The planner: choose the grasp node, solve, and replan on the shrinking horizon.

The OCP (15) is a mathematical program with complementarity constraints. An SQP can only
keep a grasp where its initial guess has one (at a node with ε = 0 and e ≠ 0 the linearized
complementarity freezes ε), so the planner chooses the node itself: with the grasp pinned at
a node the problem is smooth and the exact-Hessian SQP converges in a handful of iterations.

The objective J(k) over the grasp nodes k is searched with predictions rather than solves
(:meth:`~groundstation.plan.sqp.SqpSolver.predict`: one Riccati recursion from a solved
node's solution, 3-4 ms, against 25-90 ms for a solve). The first node, the window's
centre, is solved from the initial guess; from the solution at the current node the
objective is predicted at its neighbours; if one is lower, the next node is the vertex of
the parabola through the three (a Newton step on the node) when that lies within
:data:`NEWTON_REACH`, else the lowest prediction found going that way in doubling strides;
that node is solved from where its prediction's step led (with the current node's
multipliers) and becomes current if it is better. The search ends at a node whose
neighbours are both predicted (or solved) worse, which is then solved to full accuracy
unless it is already. On the rough-terrain task that is 3 node solves of 4, 2 and 2
iterations and 16 predictions (started from the current node's solution with the grasp
moved instead, the moved solves took 4 and 3 iterations, and their first QPs 10
interior-point iterations instead of 8; before the predictions, 5-8 solves of 4-8
iterations each with a coarse ranking and successive parabolic interpolation over solved
nodes). The result is a solution of the same transcription IPOPT solves, with ε one-hot at
the chosen node.

A replan (paper Sec. III-C, end) shifts the previous plan, its multipliers and its Hessian
blocks by the steps flown, takes the measured state as the new start, keeps the grasp node,
and runs real-time iterations (one QP each, the first on the shifted Hessian) until its
residuals are below :data:`REPLAN_TOLERANCE`. The QP then covers the remaining horizon only.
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

FIRST_NODES = (0.5, 0.25, 0.75, 0.0, 1.0)
"""Where in the window the first solve, from the initial guess, pins the grasp (as a
fraction of the window); the next is tried only if it does not converge."""
NEWTON_REACH = 2
"""Farthest a Newton step on the node (the parabola through a node and its neighbours) is
trusted; beyond it, J over the nodes was not parabolic enough (from the window's centre on
rough terrain its vertex was 3 nodes away, the minimum 18)."""
RANKING_TOLERANCE = 1e-5
"""SQP tolerance of the solves that only rank grasp nodes (relative change of J and largest
violation). Neighbouring nodes near the optimum differ by about 1e-3 in J, so this ranks
them; the winner alone is then solved to :data:`FINAL_TOLERANCE` (if it is not already)."""
RANKING_ITERATIONS = 12
"""SQP iterations allowed to a ranking solve (they took 2-5 on the shipped tasks)."""
FINAL_TOLERANCE = 1e-7
"""SQP tolerance of the winner's solve: its residuals end well below the 1e-6 that "solved"
asks for, and its objective moved by less than 1e-7 relative in its last step. A winner
whose ranking solve already left residuals below this is kept as it is (on rough terrain
they were 1e-8, and continuing moved J by 2e-7 relative, in one more iteration)."""
FAR_TOLERANCE = 1e-3
"""SQP tolerance of the first solve, from the initial guess, far from the optimum: its
solution serves to predict from, and ranks against nodes whose J differs by percents (on
rough terrain 1e-5 took one iteration more and the predictions from it chose the same
nodes). The nodes a march reaches are solved to :data:`RANKING_TOLERANCE` all the same: on
flight 1 the J of one solved to this, 0.03 off, sent a Newton step the wrong way, and the
search took 5 node solves instead of 3."""
RANKING_VIOLATION = 1e-3
"""Largest constraint violation of a solve whose objective may rank its grasp node."""
REPLAN_ITERATIONS = 3
"""Real-time iterations a replan may take (one QP each)."""
REPLAN_TOLERANCE = 1e-7
"""A replan stops iterating once its residuals are below this ..."""
REPLAN_REUSE_STEP = 0.3
"""A replan's Hessian reuse (:data:`~groundstation.plan.sqp.REUSE_STEP`): its first
iteration runs on the previous plan's Hessian blocks, shifted; with this its second does
too (after a 3 cm, 5 cm/s perturbation on rough terrain the first step was 0.1 and the
replan's iterates the same to 3e-12 as with the Hessian evaluated there, 6 ms sooner)."""
REPLAN_SETTLED = 1e-4
"""... and its last step changed J by less than this, relative. (After a 3 cm, 5 cm/s
perturbation on rough terrain the second step left residuals of 3e-10 and changed J by
1e-5 relative, the third by 1e-8: the second is solved by the "solved" standard, which asks
for residuals below 1e-6 and J within 0.5 % of IPOPT's.)"""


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
        self._bounds: tuple = (None, {})
        """(a problem, the bounds of each grasp node asked for in it)."""

    def problem(
        self, forecast, initial_state, elapsed_steps: int = 0, turn: float | None = None
    ) -> GraspProblem:
        return build_problem(self.task, forecast, initial_state, self.params, elapsed_steps, turn)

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
        lo, hi = problem.window
        timings = {}
        phase_started = time.perf_counter()
        node, result = self._first_solve(problem)
        first_node = node  # solved to FAR_TOLERANCE only
        timings["first"] = time.perf_counter() - phase_started
        phase_started = time.perf_counter()
        solved = {} if result is None else {node: result}
        predictions = 0
        while result is not None:
            target, probed, start = self._predicted_minimum(problem, node, result, solved)
            predictions += probed
            if target == node:
                break
            solved[target] = self._pinned(problem, target, result, start=start)
            if _score(solved[target]) < _score(result):
                node, result = target, solved[target]
        timings["search"] = time.perf_counter() - phase_started
        phase_started = time.perf_counter()
        # a winner of the search solved to residuals below FINAL_TOLERANCE is kept as it is
        if result is not None and (node == first_node or result.max_violation >= FINAL_TOLERANCE):
            result = self._pinned(
                problem, node, result, tolerance=FINAL_TOLERANCE, max_iter=30, reuse=True
            )
        timings["final"] = time.perf_counter() - phase_started
        elapsed = time.perf_counter() - started
        if result is None or not result.converged:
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
                "predictions": float(predictions),
                "qp_interior_iterations": float(sum(r.qp_iterations for r in self._results)),
            },
        )
        return replace(plan, lam_g=result.lam_g, hessian=result.hessian)

    def _first_solve(self, problem: GraspProblem):
        """(node, result) of the first converged solve from the initial guess: at the
        window's centre, else at the other :data:`FIRST_NODES`; (None, None) if none
        converges."""
        lo, hi = problem.window
        for fraction in FIRST_NODES:
            node = round(lo + fraction * (hi - lo))
            result = self._pinned(problem, node, None, tolerance=FAR_TOLERANCE)
            if np.isfinite(_score(result)):
                return node, result
        return None, None

    def _predicted_minimum(self, problem, node: int, result, solved: dict):
        """(the node where the predicted objective is least, predictions made, the iterate
        its prediction's step reached or None).

        Predictions (:meth:`SqpSolver.predict`) from ``result``, the solution at ``node``,
        relative to the prediction at ``node`` itself; solved nodes count with their own
        objective. If neither neighbour of ``node`` is lower, ``node`` is returned (a local
        minimum over the nodes). Otherwise, if the parabola through ``node`` and its
        neighbours has its vertex within :data:`NEWTON_REACH` nodes, that vertex is
        returned; if not, the search goes the lower neighbour's way in doubling strides
        until the prediction rises or the window ends, and predicts the vertex of the
        parabola through the last three nodes.
        """
        lo, hi = problem.window
        tr = self.transcription
        params = tr.parameters(problem)
        made = {}

        def predict(k: int) -> float:
            made[k] = self.sqp.predict(result, params, *self._node_bounds(problem, k), k)
            return made[k].objective

        base, values = predict(node), {node: _score(result)}

        def value(k: int) -> float:
            if k not in values:
                values[k] = _score(solved[k]) if k in solved else values[node] + predict(k) - base
            return values[k]

        neighbours = [k for k in (node - 1, node + 1) if lo <= k <= hi]
        lower = [k for k in neighbours if value(k) < values[node]]
        if not lower:
            return node, len(made), None
        direction = min(lower, key=value) - node
        near = None
        if len(neighbours) == 2:
            trio = (node - 1, node, node + 1)
            near = _vertex(*trio, *(value(k) for k in trio))
        if near is not None and abs(near - node) <= NEWTON_REACH:
            target = int(np.clip(round(near), lo, hi))
            if target != node and target not in solved:
                value(target)  # its prediction's step: the solve's start
                return target, len(made), made[target].w
        else:
            path, stride = [node, node + direction], 2
            while path[-1] not in (lo, hi):
                path.append(int(np.clip(node + direction * stride, lo, hi)))
                if value(path[-1]) >= value(path[-2]):
                    break
                stride *= 2
            if len(path) >= 3:
                a, b, c = path[-3:]
                vertex = _vertex(a, b, c, value(a), value(b), value(c))
                if vertex is not None:
                    value(int(np.clip(round(vertex), min(a, c), max(a, c))))
        candidates = [k for k in values if k == node or k not in solved]
        target = min(candidates, key=values.get)
        return target, len(made), made[target].w if target in made else None

    def _pinned(
        self,
        problem: GraspProblem,
        node: int,
        warm,
        tolerance: float = RANKING_TOLERANCE,
        max_iter: int = RANKING_ITERATIONS,
        reuse: bool = False,
        start: np.ndarray | None = None,
    ):
        """The SQP's result with the grasp pinned at ``node``.

        ``warm`` is a result to start from (its grasp is moved to ``node``, or its iterate
        replaced by ``start``, one with the grasp at ``node``; with ``reuse`` it is at
        ``node`` already and is continued), None for the initial guess.
        """
        tr = self.transcription
        if warm is None:
            guess, lam, hessian = initial_guess(problem, tr, node), None, None
        elif reuse:
            guess, lam, hessian = warm.w, warm.lam_g, warm.hessian
        else:
            guess = _move_grasp(tr, warm.w, node, problem.initial_kappa) if start is None else start
            lam, hessian = warm.lam_g, warm.hessian
        lbw, ubw = self._node_bounds(problem, node)
        result = self.sqp.solve(
            guess,
            tr.parameters(problem),
            lbw,
            ubw,
            node,
            lam_g0=lam,
            max_iter=max_iter,
            tolerance=tolerance,
            hessian=hessian,
        )
        self._results.append(result)
        log.debug(
            "grasp node %d: %s, J = %.6g, violation %.1e",
            node,
            result.message,
            result.objective,
            result.max_violation,
        )
        return result

    def _node_bounds(self, problem: GraspProblem, node: int):
        """(lbw, ubw) with the grasp pinned at ``node``, built once per problem (a plan asks
        for them about 20 times, 0.25 ms each)."""
        if self._bounds[0] is not problem:
            self._bounds = (problem, {})
        known = self._bounds[1]
        if node not in known:
            known[node] = self.transcription.bounds(problem, node)
        return known[node]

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
            problem = self.problem(
                forecast, initial_state, elapsed_steps, previous.problem.approach_turn
            )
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
        # the previous plan's multipliers and Hessian blocks, moved with their stages
        lam = (
            None if previous.lam_g is None else self.sqp.shifted_multipliers(previous.lam_g, shift)
        )
        hessian = None if previous.hessian is None else previous.hessian[shift:]
        prepared = time.perf_counter()
        result = self.sqp.solve(
            guess,
            tr.parameters(problem),
            lbw,
            ubw,
            node,
            active=problem.active_horizon,
            lam_g0=lam,
            max_iter=iterations,
            tolerance=REPLAN_TOLERANCE,
            objective_tolerance=REPLAN_SETTLED,
            line_search=False,
            hessian=hessian,
            reuse_step=REPLAN_REUSE_STEP,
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
        plan = replace(plan, lam_g=result.lam_g, hessian=result.hessian)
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


def _score(result) -> float:
    """A solve's objective where it may rank its grasp node (nearly feasible), else ∞."""
    return result.objective if result.max_violation < RANKING_VIOLATION else np.inf


def _vertex(a: int, b: int, c: int, fa: float, fb: float, fc: float) -> float | None:
    """The vertex of the parabola through (a, fa), (b, fb), (c, fc) if it opens upward,
    else None."""
    if not np.all(np.isfinite([fa, fb, fc])):
        return None
    curvature = ((fc - fb) / (c - b) - (fb - fa) / (b - a)) / (c - a)
    if curvature <= 0:
        return None
    slope = (fc - fb) / (c - b) - curvature * (c - b)  # the derivative at b
    return b - slope / (2 * curvature)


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
