"""The search for the grasp node: J(k) plus the calm penalty over the window's nodes.

The planner pins the grasp at a node and solves a smooth problem there
(:mod:`groundstation.plan.planner`); which node is searched here, with predictions rather
than solves (:meth:`~groundstation.plan.sqp.SqpSolver.predict`: one Riccati recursion from a
solved node's solution, 3-4 ms, against 25-90 ms for a solve). The first node, the window's
centre, is solved from the initial guess; from the solution at the current node the
objective is predicted at its neighbours; if one is lower, the next node is the vertex of
the parabola through the three (a Newton step on the node) when that lies within
:attr:`PlannerOptions.newton_reach`, else the lowest prediction found going that way in
doubling strides; that node is solved from where its prediction's step led (with the
current node's multipliers) and becomes current if it is better. The search ends at a node
whose neighbours are both predicted (or solved) worse; the window's calmest node
(:attr:`~groundstation.plan.problem.GraspTask.calm_weight`) is then tried too. On the
rough-terrain task that was 3 node solves of 4, 2 and 2 iterations and 16 predictions
(started from the current node's solution with the grasp moved instead, the moved solves
took 4 and 3 iterations, and their first QPs 10 interior-point iterations instead of 8;
before the predictions, 5-8 solves of 4-8 iterations each with a coarse ranking and
successive parabolic interpolation over solved nodes).

What ranks a node is its solve's objective J plus the node's calm penalty
(:meth:`~groundstation.plan.problem.GraspProblem.node_penalty`). The search's tolerances,
iteration budgets and reach are fields of
:class:`~groundstation.plan.options.PlannerOptions`.
"""

import logging

import numpy as np

from groundstation.plan.options import PlannerOptions
from groundstation.plan.problem import GraspProblem
from groundstation.plan.solve import initial_guess
from groundstation.plan.sqp import SqpSolver
from groundstation.plan.transcription import EPSILON, KAPPA, Transcription

log = logging.getLogger(__name__)


class NodeSearch:
    """Pinned solves and the node search over them, for one transcription.

    :attr:`results` holds every solve since it was last cleared (their iterations are the
    plan's)."""

    def __init__(
        self, sqp: SqpSolver, transcription: Transcription, options: PlannerOptions
    ) -> None:
        self.sqp = sqp
        self.transcription = transcription
        self.options = options
        self.results: list = []
        self._bounds: tuple = (None, {})
        """(a problem, the bounds of each grasp node asked for in it)."""

    def search(self, problem: GraspProblem, node: int, result, solved: dict):
        """(node, result, predictions made): the local search over the grasp nodes from
        ``result`` at ``node`` (module docstring) on J plus the node's calm penalty
        (:meth:`GraspProblem.node_penalty`), then the same from the calmest node of the
        window if its prediction beats where the search ended (the penalty is as bumpy as
        the terrain, so the calm stretch may lie beyond a hill of J + penalty)."""
        predictions = 0
        while True:
            target, probed, start = self._predicted_minimum(problem, node, result, solved)
            predictions += probed
            if target == node:
                break
            solved[target] = self.pinned(problem, target, result, start=start)
            if self.ranked(problem, target, solved[target]) < self.ranked(problem, node, result):
                node, result = target, solved[target]
        calmest = self._calmest(problem)
        if calmest is None or calmest in solved:
            return node, result, predictions
        guess = self.sqp.predict(
            result,
            self.transcription.parameters(problem),
            *self.node_bounds(problem, calmest),
            calmest,
            active=problem.active_horizon,
        )
        predictions += 1
        ahead = guess.objective - self._predicted_here(problem, node, result)
        if self.score(result) + ahead + problem.node_penalty(calmest) >= self.ranked(
            problem, node, result
        ):
            return node, result, predictions
        solved[calmest] = self.pinned(problem, calmest, result, start=guess.w)
        if self.ranked(problem, calmest, solved[calmest]) >= self.ranked(problem, node, result):
            return node, result, predictions
        node, result, more = self.search(problem, calmest, solved[calmest], solved)
        return node, result, predictions + more

    def _calmest(self, problem: GraspProblem) -> int | None:
        """The window's node of least calm penalty, None without a penalty."""
        if problem.task.calm_weight == 0:
            return None
        lo, hi = problem.window
        return lo + int(np.argmin(problem.roughness[lo : hi + 1]))

    def _predicted_here(self, problem: GraspProblem, node: int, result) -> float:
        """The prediction's objective at ``result``'s own node (the base of differences)."""
        params = self.transcription.parameters(problem)
        bounds = self.node_bounds(problem, node)
        return self.sqp.predict(
            result, params, *bounds, node, active=problem.active_horizon
        ).objective

    def first_solve(self, problem: GraspProblem):
        """(node, result) of the first converged solve from the initial guess: at the
        window's centre, else at the other :attr:`PlannerOptions.first_nodes`; (None, None)
        if none converges."""
        lo, hi = problem.window
        for fraction in self.options.first_nodes:
            node = round(lo + fraction * (hi - lo))
            result = self.pinned(problem, node, None, tolerance=self.options.far_tolerance)
            if np.isfinite(self.score(result)):
                return node, result
        return None, None

    def _predicted_minimum(self, problem, node: int, result, solved: dict):
        """(the node where the predicted objective is least, predictions made, the iterate
        its prediction's step reached or None).

        Predictions (:meth:`SqpSolver.predict`) from ``result``, the solution at ``node``,
        relative to the prediction at ``node`` itself; solved nodes count with their own
        objective. If neither neighbour of ``node`` is lower, ``node`` is returned (a local
        minimum over the nodes). Otherwise, if the parabola through ``node`` and its
        neighbours has its vertex within :attr:`PlannerOptions.newton_reach` nodes, that
        vertex is returned; if not, the search goes the lower neighbour's way in doubling
        strides until the prediction rises or the window ends, and predicts the vertex of the
        parabola through the last three nodes.
        """
        lo, hi = problem.window
        tr = self.transcription
        params = tr.parameters(problem)
        made = {}

        def predict(k: int) -> float:
            made[k] = self.sqp.predict(
                result, params, *self.node_bounds(problem, k), k, active=problem.active_horizon
            )
            return made[k].objective

        base, values = predict(node), {node: self.ranked(problem, node, result)}

        def value(k: int) -> float:
            if k not in values:
                if k in solved:
                    values[k] = self.ranked(problem, k, solved[k])
                else:
                    calm = problem.node_penalty(k) - problem.node_penalty(node)
                    values[k] = values[node] + predict(k) - base + calm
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
        if near is not None and abs(near - node) <= self.options.newton_reach:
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

    def pinned(
        self,
        problem: GraspProblem,
        node: int,
        warm,
        tolerance: float | None = None,
        max_iter: int | None = None,
        reuse: bool = False,
        start: np.ndarray | None = None,
    ):
        """The SQP's result with the grasp pinned at ``node``.

        ``warm`` is a result to start from (its grasp is moved to ``node``, or its iterate
        replaced by ``start``, one with the grasp at ``node``; with ``reuse`` it is at
        ``node`` already and is continued), None for the initial guess. ``tolerance`` and
        ``max_iter`` default to a ranking solve's (:attr:`PlannerOptions.ranking_tolerance`,
        :attr:`PlannerOptions.ranking_iterations`).
        """
        options = self.options
        tolerance = options.ranking_tolerance if tolerance is None else tolerance
        max_iter = options.ranking_iterations if max_iter is None else max_iter
        tr = self.transcription
        if warm is None:
            guess, lam, hessian = initial_guess(problem, tr, node), None, None
        elif reuse:
            guess, lam, hessian = warm.w, warm.lam_g, warm.hessian
        else:
            guess = move_grasp(tr, warm.w, node, problem.initial_kappa) if start is None else start
            lam, hessian = warm.lam_g, warm.hessian
        lbw, ubw = self.node_bounds(problem, node)
        result = self.sqp.solve(
            guess,
            tr.parameters(problem),
            lbw,
            ubw,
            node,
            active=problem.active_horizon,
            lam_g0=lam,
            max_iter=max_iter,
            tolerance=tolerance,
            hessian=hessian,
        )
        self.results.append(result)
        log.debug(
            "grasp node %d: %s, J = %.6g, violation %.1e",
            node,
            result.message,
            result.objective,
            result.max_violation,
        )
        return result

    def final(self, problem: GraspProblem, node: int, result):
        """``result``, the winner at ``node``, solved on to :attr:`PlannerOptions.final_tolerance`
        in at most :attr:`PlannerOptions.final_iterations`."""
        options = self.options
        return self.pinned(
            problem, node, result, options.final_tolerance, options.final_iterations, reuse=True
        )

    def score(self, result) -> float:
        """A solve's objective where it may rank its grasp node (nearly feasible), else ∞."""
        return result.objective if result.max_violation < self.options.ranking_violation else np.inf

    def ranked(self, problem: GraspProblem, node: int, result) -> float:
        """What ranks grasp ``node`` solved as ``result``: its score plus the node's penalty."""
        return self.score(result) + problem.node_penalty(node)

    def node_bounds(self, problem: GraspProblem, node: int):
        """(lbw, ubw) with the grasp pinned at ``node``, built once per problem (a plan asks
        for them about 20 times, 0.25 ms each)."""
        if self._bounds[0] is not problem:
            self._bounds = (problem, {})
        known = self._bounds[1]
        if node not in known:
            known[node] = self.transcription.bounds(problem, node)
        return known[node]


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


def move_grasp(tr: Transcription, w: np.ndarray, node: int, kappa0: float) -> np.ndarray:
    """``w`` with ε one-hot at ``node`` and κ following it."""
    states, inputs = tr.split(w)
    states, inputs = states.copy(), inputs.copy()
    inputs[:, EPSILON] = 0.0
    inputs[node, EPSILON] = kappa0
    states[:, KAPPA] = np.where(np.arange(len(states)) <= node, kappa0, 0.0)
    return tr.join(states, inputs)
