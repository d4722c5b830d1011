"""The planner: choose the grasp node, solve, and replan on the shrinking horizon.

The OCP (15) is a mathematical program with complementarity constraints. An SQP can only
keep a grasp where its initial guess has one (at a node with ε = 0 and e ≠ 0 the linearized
complementarity freezes ε), so the planner chooses the node itself: with the grasp pinned at
a node the problem is smooth and the exact-Hessian SQP converges in a handful of iterations.

The node is searched with predictions rather than solves
(:mod:`groundstation.plan.node_search`). The result is a solution of the same transcription
IPOPT solves, with ε one-hot at the chosen node.

A replan (paper Sec. III-C, end) shifts the previous plan, its multipliers and its Hessian
blocks by the steps flown, takes the measured state as the new start, keeps the grasp node
(far from the grasp it may search it again: ``rechoose``), and runs real-time iterations
(one QP each, the first on the shifted Hessian) until its residuals are below
:attr:`PlannerOptions.replan_tolerance`. The QP then covers the remaining horizon only.

The planner's settings, and through it the node search's and the SQP's, are one
:class:`~groundstation.plan.options.PlannerOptions`.
"""

import functools
import time
from dataclasses import replace

import numpy as np

from groundstation.errors import ConfigError
from groundstation.geometry import wrap_angle
from groundstation.model.dynamics import YAW
from groundstation.model.params import AerialManipulator
from groundstation.plan.forecast import PayloadForecast
from groundstation.plan.node_search import NodeSearch, move_grasp
from groundstation.plan.options import PlannerOptions
from groundstation.plan.problem import GraspProblem, GraspTask, build_problem
from groundstation.plan.solve import (
    IpoptSolver,
    Plan,
    PlanStatus,
    failed_plan,
    initial_guess,
    judge,
)
from groundstation.plan.sqp import SqpResult, SqpSolver
from groundstation.plan.transcription import Transcription, transcribe


class GraspPlanner:
    """Plans and replans one task; the solvers are built once, at construction, with
    ``options`` (None: the defaults; the SQP's are ``options.sqp``)."""

    def __init__(
        self,
        task: GraspTask,
        params: AerialManipulator | None = None,
        compile_functions: bool = True,
        options: PlannerOptions | None = None,
    ) -> None:
        self.task = task
        self.params = params or AerialManipulator()
        self.options = options = PlannerOptions() if options is None else options
        started = time.perf_counter()
        self.transcription: Transcription = transcribe(task, self.params)
        self.sqp = SqpSolver(self.transcription, options.sqp, compile_functions)
        self.build_time_s = time.perf_counter() - started
        self._ipopt: IpoptSolver | None = None
        self.nodes = NodeSearch(self.sqp, self.transcription, options)

    def problem(
        self, forecast, initial_state, elapsed_steps: int = 0, turn: float | None = None
    ) -> GraspProblem:
        return build_problem(self.task, forecast, initial_state, self.params, elapsed_steps, turn)

    # -- cold solve ---------------------------------------------------------------------

    def plan(
        self,
        forecast: PayloadForecast,
        initial_state,
        elapsed_steps: int = 0,
        latest_node: int | None = None,
    ) -> Plan:
        """Solve from scratch: search the grasp node, solving the pinned problem at each;
        ``elapsed_steps`` shrinks the problem as a replan's and ``latest_node`` cuts its
        window there (a new attempt at the grasp).

        The plan counts the yaw from the initial yaw wrapped to (−π, π]: a cold plan owes
        nothing to an earlier plan's count of turns (the onboard law wraps its yaw error),
        and counted on from a drone that has followed the payload round the path for a lap
        or two, the yaw bound |ψ| ≤ ``max_yaw_rad`` = 4π leaves the references no room (on
        the class campaign a second attempt from a yaw of 11.6 rad turning at 2.4 rad/s
        gave no QP a feasible point at any grasp node).
        """
        started = time.perf_counter()
        initial_state = np.array(initial_state, dtype=float)
        initial_state[YAW] = wrap_angle(float(initial_state[YAW]))
        self.nodes.results = []
        try:
            problem = self.problem(forecast, initial_state, elapsed_steps)
        except ConfigError as error:
            return failed_plan(None, PlanStatus.INFEASIBLE, str(error))
        if latest_node is not None:
            lo, hi = problem.window
            if latest_node < lo:
                reason = f"the grasp window {lo}..{hi} opens after the latest node {latest_node}"
                return failed_plan(problem, PlanStatus.INFEASIBLE, reason)
            problem = replace(problem, window=(lo, min(hi, latest_node)))
        reason = unreachable(problem)
        if reason:
            return failed_plan(problem, PlanStatus.INFEASIBLE, reason)
        lo, hi = problem.window
        result, node_solves, predictions, timings = self._choose_node(problem)
        elapsed = time.perf_counter() - started
        if result is None or not result.converged:
            return failed_plan(
                problem,
                PlanStatus.NOT_CONVERGED,
                f"no grasp node of {lo}..{hi} gave a converged plan",
            )
        return self._judged_plan(problem, result, node_solves, predictions, timings, elapsed)

    def _choose_node(
        self, problem: GraspProblem
    ) -> tuple[SqpResult | None, int, int, dict[str, float]]:
        """Solve at the first node that converges (:meth:`NodeSearch.first_solve`), search the
        grasp node from there with predictions, and solve the winner on to
        :attr:`PlannerOptions.final_tolerance` unless it is there already.

        Returns
        -------
        result
            The chosen node's result, None if no first solve converged.
        node_solves
            The number of nodes solved.
        predictions
            The number of predictions made.
        timings
            Seconds [s] in each phase: ``first``, ``search`` and ``final``.
        """
        timings = {}
        phase_started = time.perf_counter()
        node, result = self.nodes.first_solve(problem)
        first_node = node  # solved to the far tolerance only
        timings["first"] = time.perf_counter() - phase_started
        phase_started = time.perf_counter()
        solved = {} if result is None else {node: result}
        predictions = 0
        if result is not None:
            node, result, predictions = self.nodes.search(problem, node, result, solved)
        timings["search"] = time.perf_counter() - phase_started
        phase_started = time.perf_counter()
        # a winner of the search solved to residuals below the final tolerance is kept as it is
        final_tolerance = self.options.final_tolerance
        if result is not None and (node == first_node or result.max_violation >= final_tolerance):
            result = self.nodes.final(problem, node, result)
        timings["final"] = time.perf_counter() - phase_started
        return result, len(solved), predictions, timings

    def _judged_plan(
        self,
        problem: GraspProblem,
        result: SqpResult,
        node_solves: int,
        predictions: int,
        timings: dict[str, float],
        elapsed: float,
    ) -> Plan:
        """The cold plan of ``result``, judged, with its multipliers and Hessian blocks;
        ``elapsed`` [s] is its solve time, ``timings`` [s] its phases', to which the totals
        of the SQP solves' QP and evaluation times are added."""
        iterations = sum(r.iterations for r in self.nodes.results)
        plan = judge(
            problem,
            self.transcription,
            result.w,
            iterations,
            elapsed,
            f"sqp: best of {node_solves} grasp nodes, {result.message}",
            {
                **timings,
                "qp": sum(r.qp_time_s for r in self.nodes.results),
                "evaluation": sum(r.eval_time_s for r in self.nodes.results),
                "node_solves": float(node_solves),
                "predictions": float(predictions),
                "qp_interior_iterations": float(sum(r.qp_iterations for r in self.nodes.results)),
            },
        )
        return replace(plan, lam_g=result.lam_g, hessian=result.hessian)

    # -- replanning ---------------------------------------------------------------------

    def replan(
        self,
        previous: Plan,
        elapsed_steps: int,
        forecast: PayloadForecast,
        initial_state,
        iterations: int | None = None,
        rechoose: bool = False,
        globalized_iterations: int | None = None,
    ) -> Plan:
        """Replan after ``elapsed_steps`` steps from the first plan's start (Sec. III-C).

        ``forecast`` starts now; ``initial_state`` is the measured ξ̃ now. The previous plan
        is shifted to start now, the grasp node moves with it, and at most ``iterations``
        (default :attr:`PlannerOptions.replan_iterations`) full SQP steps (real-time
        iterations, one QP each) are taken from there, stopping as soon as the residuals are
        below :attr:`PlannerOptions.replan_tolerance`. ``iterations=1`` is the paper's single
        real-time iteration; its residuals are then those of one Newton step (about 1e-4
        after a 3 cm perturbation), which the plan's status reports.

        Real-time iterations that have not converged by then are followed by at most
        ``globalized_iterations`` (default :attr:`PlannerOptions.globalized_iterations`) SQP
        iterations with the line search from the same shifted guess (0: none); they take
        longer, and the plan is late rather than stale.

        With ``rechoose`` the grasp node is searched again from there, as a cold plan
        searches it (J plus the calm penalty), among the nodes at least
        :attr:`PlannerOptions.rechoose_least_ahead_s` after the replan's start: the terrain
        revealed since the last choice may put a smoother stretch of the loop's path elsewhere
        in the window. It costs a few more solves; the pipeline asks it of replans far from
        the grasp only.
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
        start = self._shifted_start(problem, previous, shift, node)
        prepared = time.perf_counter()
        result, message, iterations_done = self._solve_from_shifted(
            problem, node, shift, start, iterations, globalized_iterations
        )
        if rechoose and np.isfinite(self.nodes.score(result)):
            result, message, iterations_done = self._rechoose_node(problem, node, result, message)
        return self._judged_replan(problem, result, iterations_done, message, started, prepared)

    def _shifted_start(
        self, problem: GraspProblem, previous: Plan, shift: int, node: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """The replan's start: ``previous`` shifted by ``shift`` steps, with the grasp moved to
        ``node``.

        Returns
        -------
        guess
            The shifted plan's decision vector, the grasp at ``node``.
        lbw, ubw
            The bounds of ``problem`` with the grasp at ``node``.
        lam
            The previous plan's multipliers moved with their stages (None if it has none).
        hessian
            The previous plan's stage Hessian blocks from the ``shift``-th on (None if it has
            none).
        """
        tr = self.transcription
        guess = _shifted(tr, problem, previous, shift)
        guess = move_grasp(tr, guess, node, problem.initial_kappa)
        lbw, ubw = tr.bounds(problem, node)
        lam = (
            None if previous.lam_g is None else self.sqp.shifted_multipliers(previous.lam_g, shift)
        )
        hessian = None if previous.hessian is None else previous.hessian[shift:]
        return guess, lbw, ubw, lam, hessian

    def _solve_from_shifted(
        self,
        problem: GraspProblem,
        node: int,
        shift: int,
        start: tuple,
        iterations: int | None,
        globalized_iterations: int | None,
    ) -> tuple[SqpResult, str, int]:
        """Real-time iterations from the shifted ``start`` (of :meth:`_shifted_start`), then,
        if they neither converged nor gave a solved plan, SQP iterations with the line search
        from the same start (``iterations``, ``globalized_iterations`` as in :meth:`replan`).

        Returns
        -------
        result
            The last solve's result.
        message
            What was run.
        iterations
            The SQP iterations of both solves.
        """
        options = self.options
        iterations = options.replan_iterations if iterations is None else iterations
        if globalized_iterations is None:
            globalized_iterations = options.globalized_iterations
        guess, lbw, ubw, lam, hessian = start
        tr = self.transcription
        from_shifted = functools.partial(
            self.sqp.solve,
            guess,
            tr.parameters(problem),
            lbw,
            ubw,
            node,
            active=problem.active_horizon,
            lam_g0=lam,
            tolerance=options.replan_tolerance,
            objective_tolerance=options.replan_settled,
            hessian=hessian,
        )
        result = from_shifted(
            max_iter=iterations, line_search=False, reuse_step=options.replan_reuse_step
        )
        message = f"sqp-rti: {result.iterations} iterations after a {shift}-step shift"
        iterations_done = result.iterations
        if (
            globalized_iterations > 0
            and not result.converged
            and judge(problem, tr, result.w, 0, 0.0, "").status is not PlanStatus.SOLVED
        ):
            result = from_shifted(max_iter=globalized_iterations)
            message += f", not converged; then {result.iterations} with the line search"
            iterations_done += result.iterations
        return result, message, iterations_done

    def _rechoose_node(
        self, problem: GraspProblem, node: int, result: SqpResult, message: str
    ) -> tuple[SqpResult, str, int]:
        """Search the grasp node again from ``result`` (at ``node``) among the nodes at least
        :attr:`PlannerOptions.rechoose_least_ahead_s` ahead; a new node's result is solved on
        to :attr:`PlannerOptions.final_tolerance`.

        Returns
        -------
        result
            The result at the node chosen.
        message
            ``message``, with the move if the node moved.
        iterations
            The SQP iterations of ``result`` and of the search's solves.
        """
        lo, hi = problem.window
        first = round(self.options.rechoose_least_ahead_s / problem.step)
        searched = replace(problem, window=(max(lo, min(first, node)), hi))
        self.nodes.results = [result]
        moved, best, _ = self.nodes.search(searched, node, result, {node: result})
        if moved != node:
            best = self.nodes.final(searched, moved, best)
            message += f"; grasp moved from node {node} to {moved} (a calmer loop)"
            result = best
        return result, message, sum(r.iterations for r in self.nodes.results)

    def _judged_replan(
        self,
        problem: GraspProblem,
        result: SqpResult,
        iterations: int,
        message: str,
        started: float,
        prepared: float,
    ) -> Plan:
        """The replan of ``result``, judged, with its multipliers and Hessian blocks, and its
        times [s]: since ``started`` (the solve time), of the preparation until ``prepared``,
        of the SQP since, and of judging."""
        solved = time.perf_counter()
        plan = judge(
            problem,
            self.transcription,
            result.w,
            iterations,
            solved - started,
            message,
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
