"""Sequential quadratic programming on HPIPM for the OCP with its grasp node pinned.

Written here rather than taken from CasADi's ``sqpmethod`` because this problem needs what
that solver does not offer together: the Lagrangian Hessian evaluated stage by stage,
convexified only when a QP fails, warm (hot) starts of the QPs, a penalty that needs no
multipliers, single real-time iterations, and predictions of other grasp nodes
(:meth:`SqpSolver.predict`). (``sqpmethod`` with ``eigen-clip`` stopped after one iteration
here and with ``regularize`` crawled: 100 iterations without converging on an 8 s task.)

The QP is posed on the free variables of the pinned problem (:mod:`~groundstation.plan.pinned`:
ξ̃ and u, the grasp rows at the node alone). Against the QP of the whole transcription (22
variables and 7 rows per stage, κ's weakly active bounds) that took 8-10 interior-point
iterations instead of 13-16, and 2.5 ms per iteration instead of 3.3, on the rough-terrain
task (N = 330). The QPs go to HPIPM (:mod:`~groundstation.plan.hpipm`), which runs its
Riccati recursion on the stage blocks (no condensing). What made the exact Hessian usable
there (measured on the same task; before, a third of the exact QPs failed and the solves
fell back to clipped blocks, converging linearly in 20-30 iterations instead of 5-7):

- the classical Riccati recursion (``ric_alg=0``): the square-root one factorizes every
  stage's full block and fails where the exact Hessian is indefinite although the QP is
  convex on its constraints' null space (the stage blocks are indefinite, the grasp rows
  and the terminal state make the reduced Hessian positive definite);
- a terminal state whose QP bounds are 1e-10 apart, not equal
  (:attr:`~groundstation.plan.options.SqpOptions.fixed_state_room`);
- hot starts (:attr:`~groundstation.plan.options.SqpOptions.hot_start`) and Hessian reuse
  (:attr:`~groundstation.plan.options.SqpOptions.reuse_step`) near convergence.

The solver's settings are the fields of an :class:`~groundstation.plan.options.SqpOptions`.
"""

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from groundstation.plan.hpipm import OcpQp
from groundstation.plan.options import SqpOptions
from groundstation.plan.pinned import (
    NV,
    NXI,
    Linearization,
    Pinned,
    PinnedStages,
    linearize,
    merit_terms,
    stage_steps,
)
from groundstation.plan.transcription import N_GRASP_ROWS, Transcription

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Prediction:
    objective: float
    """The objective predicted (see :meth:`SqpSolver.predict`), ∞ if the QP failed."""
    w: np.ndarray | None
    """The iterate the prediction's step reaches, with the grasp at the predicted node: a
    start for the solve there (None if the QP failed)."""


@dataclass(frozen=True)
class SqpResult:
    w: np.ndarray
    lam_g: np.ndarray
    """Multipliers in the solver's own layout (:meth:`SqpSolver.shifted_multipliers`)."""
    objective: float
    iterations: int
    converged: bool
    max_violation: float
    step_norm: float
    qp_time_s: float
    eval_time_s: float
    message: str
    qp_iterations: int = 0
    """Interior-point iterations of all its QPs."""
    hessian: np.ndarray | None = field(default=None, repr=False)
    """The Lagrangian's stage blocks at the last linearization (see :meth:`SqpSolver.predict`)."""


@dataclass
class _Iterate:
    """What an SQP solve carries from one iteration to the next."""

    w: np.ndarray
    lam_gaps: np.ndarray
    lam_rows: np.ndarray
    lin: Linearization | None = None
    moved: float = 0.0
    """Σ α·max|step| since the stage Hessian blocks in use were evaluated."""
    penalty: float = 10.0
    """ρ of the ℓ1 merit f + ρ‖c‖₁."""
    merits: list[float] = field(default_factory=list)
    """The merits at the linearization points (the line search's memory)."""
    f: float = np.inf
    max_violation: float = np.inf
    step_norm: float = np.inf
    qp_time_s: float = 0.0
    eval_time_s: float = 0.0

    def settled(self, tolerance: float, objective_tolerance: float) -> bool:
        """Violation below ``tolerance``, objective moved ≤ ``objective_tolerance`` relative."""
        room = objective_tolerance * max(1.0, abs(self.f))
        return self.max_violation < tolerance and abs(self.f - self.lin.f) <= room


class SqpSolver:
    """Exact-Hessian SQP with an ℓ1 merit line search, or real-time iterations (full steps).

    Built once per transcription, with ``options`` (None: the defaults); every solve takes
    its own parameters, bounds, grasp node and active horizon, so the same solver serves
    every grasp node and every replan.
    """

    def __init__(
        self,
        transcription: Transcription,
        options: SqpOptions | None = None,
        compile_functions: bool = True,
    ) -> None:
        self.transcription = transcription
        self.options = SqpOptions() if options is None else options
        self.slack_max = transcription.slack_max
        self.stages = PinnedStages(transcription, compile_functions)
        self._qps: dict[tuple[int, int], OcpQp] = {}
        self._probes: dict[int, OcpQp] = {}
        self._hot: dict[tuple[int, int], np.ndarray] = {}
        """The iterate each QP shape's last solution leads to in a full step."""
        self._probed: tuple | None = None
        """(result, prediction QP, parameters, first derivatives with κ = κ_0 and with κ = 0)
        of the last result predictions were made from."""
        self.last_qp_iterations: int | None = None
        self.trace: list[tuple[bool, int, float]] = []
        """(convexified, interior-point iterations, seconds in HPIPM) of every QP."""

    def multipliers(self, lam: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(gap multipliers (N, 16), grasp-row multipliers (7,)) of a flat ``lam``."""
        n = self.transcription.horizon
        if lam is None:
            return np.zeros((n, NXI)), np.zeros(N_GRASP_ROWS)
        return lam[: n * NXI].reshape(n, NXI).copy(), lam[n * NXI :].copy()

    def shifted_multipliers(self, lam: np.ndarray, shift: int) -> np.ndarray:
        """Multipliers of a solution started ``shift`` stages later: the gaps' move with
        their stages (the tail's are zero), the grasp rows' with the grasp node."""
        gaps, rows = self.multipliers(lam)
        shifted = np.zeros_like(gaps)
        shifted[: len(gaps) - shift] = gaps[shift:]
        return np.concatenate([shifted.ravel(), rows])

    def _pin(self, p, lbw, ubw, node: int, active: int | None) -> Pinned:
        active = self.transcription.horizon if active is None else active
        return Pinned.of(np.ascontiguousarray(p, dtype=float), lbw, ubw, node, active)

    def _qp(self, active: int, node: int, bounded: bool = True) -> OcpQp:
        """The QP shape of a pinned problem (with bounds), or of its predictions (without
        bounds or grasp rows), built once."""
        cache, key = (self._qps, (active, node)) if bounded else (self._probes, active)
        if key not in cache:
            if len(cache) >= self.options.qp_cache:
                cache.pop(next(iter(cache)))
            stages = np.arange(active + 1)
            cache[key] = OcpQp(
                nx=np.where(stages == 0, 0, NXI),
                nu=np.where(stages < active, NV, 0),
                ng=np.where(stages == node, N_GRASP_ROWS, 0) if bounded else 0 * stages,
                bounded=bounded,
            )
        return cache[key]

    # -- iteration ------------------------------------------------------------------------

    def solve(
        self,
        w0: np.ndarray,
        p: np.ndarray,
        lbw: np.ndarray,
        ubw: np.ndarray,
        node: int,
        active: int | None = None,
        lam_g0: np.ndarray | None = None,
        max_iter: int = 30,
        tolerance: float = 1e-8,
        objective_tolerance: float | None = None,
        line_search: bool = True,
        hessian: np.ndarray | None = None,
        reuse_step: float | None = None,
    ) -> SqpResult:
        """Iterate from ``w0`` with per-stage parameters ``p`` (N, N_PARAM), the grasp
        pinned at ``node`` and the stages from ``active`` on (default N) fixed by the bounds.

        Converged means the largest constraint violation is below ``tolerance`` and the
        last step changed the objective by less than ``objective_tolerance`` (default
        ``tolerance``) relative. With ``line_search=False`` every step is taken in full (a
        real-time iteration). ``hessian``: stage blocks (an earlier result's, of the same
        active horizon) that the first iteration uses instead of evaluating its own;
        ``reuse_step``: see :attr:`~groundstation.plan.options.SqpOptions.reuse_step` (default
        the options').
        """
        reuse_step = self.options.reuse_step if reuse_step is None else reuse_step
        pin = self._pin(p, lbw, ubw, node, active)
        state = _Iterate(pin.vector(w0, lbw, ubw), *self.multipliers(lam_g0))
        objective_tolerance = tolerance if objective_tolerance is None else objective_tolerance
        message, converged, iteration = "maximum iterations", False, 0
        first_qp = len(self.trace)
        for iteration in range(1, max_iter + 1):
            if not self._iterate(state, pin, iteration, hessian, reuse_step, line_search):
                message = "QP failed even with a convexified Hessian"
                break
            if state.settled(tolerance, objective_tolerance):
                converged, message = True, f"converged in {iteration} iterations"
                break
        return SqpResult(
            w=state.w,
            lam_g=np.concatenate([state.lam_gaps.ravel(), state.lam_rows]),
            objective=state.f,
            iterations=iteration,
            converged=converged,
            max_violation=state.max_violation,
            step_norm=state.step_norm,
            qp_time_s=state.qp_time_s,
            eval_time_s=state.eval_time_s,
            message=message,
            qp_iterations=sum(int(its or 0) for _, its, _ in self.trace[first_qp:]),
            hessian=None if state.lin is None else state.lin.stage_hessian,
        )

    def _iterate(
        self, state: _Iterate, pin: Pinned, iteration: int, hessian, reuse_step, line_search
    ) -> bool:
        """Iteration ``iteration`` of :meth:`solve` (and its arguments) on ``state``: linearize,
        solve the QP, step, and move the multipliers toward the QP's by the step's fraction α.

        Returns
        -------
        bool
            False if the QP failed (``state`` then linearized anew, its iterate unmoved).
        """
        started = time.perf_counter()
        lin = state.lin = self._linearized(state, pin, hessian, reuse_step)
        state.eval_time_s += time.perf_counter() - started
        infeasibility, violation = lin.violations(self.slack_max)
        state.f, state.max_violation = lin.f, violation
        started = time.perf_counter()
        solution = self._solve_qp(lin, state.w, pin)
        state.qp_time_s += time.perf_counter() - started
        if solution is None:
            return False
        step, gaps_qp, rows_qp, clipped = solution
        state.step_norm = float(np.max(np.abs(step)))
        if line_search:
            alpha = self._merit_step(state, step, pin, lin, clipped, infeasibility)
        else:
            alpha, state.w = 1.0, pin.stepped(state.w, step, 1.0)
            terms = merit_terms(self.stages, state.w, pin, self.slack_max)
            state.f, _, state.max_violation = terms
        log.debug(
            "sqp %2d: f %.8g, violation %.2e, |step| %.2e, alpha %.3g, qp iterations %s",
            iteration,
            lin.f,
            violation,
            state.step_norm,
            alpha,
            self.last_qp_iterations,
        )
        state.moved += alpha * state.step_norm
        if self.options.hot_start and alpha == 1.0 and clipped is None:
            self._hot[pin.active, pin.node] = state.w
        m = pin.active
        state.lam_gaps[:m] += alpha * (gaps_qp - state.lam_gaps[:m])
        state.lam_rows += alpha * (rows_qp - state.lam_rows)
        return True

    def _linearized(self, state: _Iterate, pin: Pinned, hessian, reuse_step) -> Linearization:
        """The linearization at ``state``'s iterate, reusing stage Hessian blocks: first
        ``hessian`` if it covers the active horizon, then the last linearization's while the
        iterate has moved less than ``reuse_step`` (Σ α·max|step|) since their evaluation."""
        if state.lin is None:
            reuse = hessian if hessian is not None and len(hessian) == pin.active else None
        else:
            reuse = state.lin.stage_hessian if state.moved < reuse_step else None
        state.moved = state.moved if reuse is not None else 0.0
        return linearize(self.stages, state.w, pin, state.lam_gaps, state.lam_rows, hessian=reuse)

    def _merit_step(
        self, state: _Iterate, step, pin: Pinned, lin: Linearization, clipped, infeasibility
    ) -> float:
        """Raise the ℓ1 merit's penalty so ``step`` descends on it (curvature of the ``clipped``
        blocks if the QP had them), then move ``state``'s iterate, objective and violation to
        the line search's point: α."""
        z = stage_steps(step)
        curvature = (
            _curvature(z, clipped)
            if clipped is not None
            else lin.curvature(z, pin.node, self.options.regularization)
        )
        state.penalty = _updated_penalty(state.penalty, z, lin, curvature, infeasibility)
        alpha, state.w, (state.f, _, state.max_violation) = self._line_search(
            state.w, step, pin, lin, state.penalty, infeasibility, state.merits
        )
        return alpha

    def _line_search(self, w, step, pin, lin, penalty, infeasibility, history: list[float]):
        """Backtracking on the ℓ1 merit f + ρ‖c‖₁, non-monotone over recent iterations:
        (α, the new iterate, its merit terms).

        A step is accepted if it lowers the merit below the largest of the last few merits
        (a watchdog against the Maratos effect, which otherwise halves full steps).
        """
        merit = lin.f + penalty * infeasibility
        reference = max([merit, *history[-self.options.merit_memory :]])
        history.append(merit)
        slope = float(np.sum(lin.grad * stage_steps(step))) - penalty * infeasibility
        for alpha in 0.5 ** np.arange(12):
            trial = pin.stepped(w, step, alpha)
            terms = merit_terms(self.stages, trial, pin, self.slack_max)
            if terms[0] + penalty * terms[1] <= reference + 1e-4 * alpha * min(slope, 0.0):
                break
        return float(alpha), trial, terms

    # -- QPs ------------------------------------------------------------------------------

    def _fill(self, qp: OcpQp, lin: Linearization, w, pin: Pinned) -> None:
        """The QP's dynamics, gradient and bounds at w (the Hessian is set apart)."""
        m, s = pin.active, self.options.cost_scale
        qp.A[:m] = lin.jac[:, :NXI, :]
        qp.B[:m] = lin.jac[:, NXI:, :]
        qp.b[:m] = lin.gaps
        qp.q[:m], qp.r[:m] = s * lin.grad[:, :NXI], s * lin.grad[:, NXI:]
        qp.q[m] = 0.0
        if qp.bounded:
            xi, u = pin.stages(w)
            qp.lbx[1:] = pin.lower[1:, :NXI] - xi[1:]
            qp.ubx[1:] = pin.upper[1:, :NXI] - xi[1:]
            room = self.options.fixed_state_room  # the terminal state's: see its docstring
            qp.lbx[m] -= room
            qp.ubx[m] += room
            qp.lbu[:m] = pin.lower[:m, NXI:] - u
            qp.ubu[:m] = pin.upper[:m, NXI:] - u

    def _set_hessian(self, qp: OcpQp, blocks: np.ndarray, m: int, extra_diagonal=0.0) -> None:
        """Q, S, R of the stage blocks (M, 20, 20), times the cost scale, with
        ``extra_diagonal`` (the regularization) added; Q_M = δ·I."""
        s, delta = self.options.cost_scale, extra_diagonal
        np.multiply(blocks[:, :NXI, :NXI], s, out=qp.Q[:m])
        np.multiply(blocks[:, :NXI, NXI:], s, out=qp.S[:m])
        np.multiply(blocks[:, NXI:, NXI:], s, out=qp.R[:m])
        if delta:
            qp.Q[:m].reshape(m, NXI * NXI)[:, :: NXI + 1] += s * delta
            qp.R[:m].reshape(m, NV * NV)[:, :: NV + 1] += s * delta
        qp.Q[m] = s * self.options.regularization * np.eye(NXI)

    def _solve_qp(self, lin: Linearization, w, pin: Pinned):
        """(step (M, 20) whose row k is [Δξ̃_{k+1}, Δu_k], gap multipliers (M, 16),
        grasp-row multipliers (7,), the clipped blocks or None for the exact Hessian);
        if the exact Hessian's QP fails, its blocks are clipped and it is solved again.
        None if even that fails."""
        options = self.options
        m, g, s, delta = pin.active, pin.node, options.cost_scale, options.regularization
        qp = self._qp(m, g)
        hot_from = self._hot.pop((m, g), None)
        hot = hot_from is not None and np.array_equal(hot_from, w)
        self._fill(qp, lin, w, pin)
        qp.C[g] = lin.grasp_jac
        qp.lg[g] = -self.slack_max - lin.rows
        qp.ug[g] = self.slack_max - lin.rows
        attempts = [(False, options.exact_qp), *((True, a) for a in options.clipped_qps)]
        clipped = None
        for clip, attempt in attempts:
            if not clip:
                self._set_hessian(qp, lin.stage_hessian, m, delta)
                qp.Q[g] += s * lin.grasp_hessian
            elif clipped is None:
                clipped = _clipped(lin.hessian(g), delta)
                self._set_hessian(qp, clipped, m)
            started = time.perf_counter()
            solved = False
            if not clip and hot:
                qp.keep_duals()
                solved = qp.solve(attempt.mode, **attempt.settings, warm_start=3)
            if not solved:
                solved = qp.solve(attempt.mode, **attempt.settings)
            self.last_qp_iterations = qp.iterations
            self.trace.append((clip, qp.iterations, time.perf_counter() - started))
            step = np.hstack([qp.x[1:], qp.u[:m]])
            if solved and np.all(np.isfinite(step)):
                rows = (qp.lam_ug[g] - qp.lam_lg[g]) / s
                return step, qp.pi[:m] / s, rows, clipped if clip else None
            log.debug("QP failed (%s), clip=%s, mode %s", qp.message, clip, attempt.mode)
        return None

    def predict(
        self,
        result: SqpResult,
        p: np.ndarray,
        lbw: np.ndarray,
        ubw: np.ndarray,
        node: int,
        active: int | None = None,
    ) -> Prediction:
        """The objective a solve with the grasp at ``node`` would reach from ``result``'s
        solution, to second order: the value of one QP's model, solved without inequality
        constraints (one Riccati recursion, 2.5 ms instead of 20-25 for an interior point),
        and where that QP's step leads.

        That QP keeps the bounds active at the solution (at their values) and takes the grasp
        rows and the terminal state as exact penalties (:attr:`SqpOptions.probe_penalty`); its
        Hessian is the result's own (only the first derivatives are evaluated at the moved
        point). Its bias (the band ±ν_max of the grasp rows and the dropped bounds: 0.05 of
        J = 207 on the rough-terrain task) is about the same at every node, so compare
        predictions with each other, the result's own node included, not with the result's
        objective. With the result's node converged, a prediction one node away was within
        2e-3 of the solved objective there (neighbours differed by 8e-3 and 2e-2), five nodes
        away within 0.05. Infinite if the QP fails.

        Moving the grasp changes κ alone, so the first derivatives of the result's stages
        are evaluated once per result, with either mass, and its Hessian blocks are set
        once; each prediction picks its stages' derivatives from those and adds its grasp
        rows' part (2 ms of evaluation and 0.5 ms of assembly saved per prediction at
        N = 330: 2.7 ms each instead of 3.5, 2 of them in HPIPM). The returned iterate, the
        result's with that QP's step and the grasp moved, started the solves at the
        predicted nodes on rough terrain with a violation of 4e-3-2e-2 instead of 5-30.
        """
        pin = self._pin(p, lbw, ubw, node, active)
        w = pin.vector(result.w, lbw, ubw)
        lam_gaps, lam_rows = self.multipliers(result.lam_g)
        m, s, rho = pin.active, self.options.cost_scale, self.options.probe_penalty
        qp = self._qp(m, node, bounded=False)
        first = self._probe_base(result, pin, w, qp)
        lin = linearize(self.stages, w, pin, lam_gaps, lam_rows, result.hessian, first)
        self._fill(qp, lin, w, pin)
        jac = lin.grasp_jac.T
        target = np.clip(lin.rows, -self.slack_max, self.slack_max)
        held = qp.Q[node].copy()
        qp.Q[node] += s * (lin.grasp_hessian + rho * jac.T @ jac)
        qp.q[node] += s * rho * jac.T @ (lin.rows - target)
        started = time.perf_counter()
        probe = self.options.probe_qp
        solved = qp.solve(probe.mode, **probe.settings)
        self.trace.append((False, qp.iterations, time.perf_counter() - started))
        qp.Q[node] = held
        if not solved:
            return Prediction(np.inf, None)
        step = np.hstack([qp.x[1:], qp.u[:m]])
        z = stage_steps(step)
        curvature = lin.curvature(z, node, self.options.regularization)
        objective = float(lin.f + np.sum(lin.grad * z) + 0.5 * curvature)
        return Prediction(objective, pin.stepped(w, step, 1.0))

    def _probe_base(self, result: SqpResult, pin: Pinned, w, qp: OcpQp) -> tuple:
        """The first-order outputs at ``w``'s stages with ``pin``'s κ; the prediction QP's
        Hessian blocks of ``result``, with the penalties of the bounds active at ``w`` and
        of the terminal state, are set when ``result`` is new (see :meth:`predict`)."""
        params = pin.params[:, :-1]
        probed = self._probed
        if (
            probed is None
            or probed[0] is not result
            or probed[1] is not qp
            or not np.array_equal(probed[2], params)
        ):
            n, m, vectors = pin.horizon, pin.active, pin.stage_vectors(w)
            masses = []
            for kappa in (pin.kappa0, 0.0):
                varied = pin.params.copy()
                varied[:m, -1] = kappa
                outputs = self.stages.first_order(vectors, varied)
                masses.append([o.reshape(n, -1).copy() for o in outputs])
            probed = self._probed = (result, qp, params.copy(), *masses)
            s, rho = self.options.cost_scale, self.options.probe_penalty
            self._set_hessian(qp, result.hessian, m, self.options.regularization)
            stage, index = pin.at_bounds(w)
            qp.Q[stage[index < NXI], index[index < NXI], index[index < NXI]] += s * rho
            inputs = index >= NXI
            qp.R[stage[inputs], index[inputs] - NXI, index[inputs] - NXI] += s * rho
            qp.Q[m] = s * rho * np.eye(NXI)
        cut = pin.node + 1  # κ = κ_0 on the stages up to the node, 0 after it
        return tuple(np.concatenate([a[:cut], b[cut:]]) for a, b in zip(*probed[3:], strict=True))


def _clipped(blocks: np.ndarray, floor: float) -> np.ndarray:
    """The stage blocks with their eigenvalues raised to ``floor``."""
    values, vectors = np.linalg.eigh(0.5 * (blocks + blocks.transpose(0, 2, 1)))
    return (vectors * np.maximum(values, floor)[:, None, :]) @ vectors.transpose(0, 2, 1)


def _curvature(z: np.ndarray, blocks: np.ndarray) -> float:
    return float(np.sum(np.matmul(blocks, z[:, :, None])[:, :, 0] * z))


def _updated_penalty(penalty, z, lin: Linearization, curvature: float, infeasibility) -> float:
    """Raise ρ so the step descends on the ℓ1 merit (Nocedal & Wright, eq. 18.36).

    Needs no multipliers, so a step taken with a convexified Hessian is judged alike.
    """
    if infeasibility <= 0.0:
        return penalty
    needed = (float(np.sum(lin.grad * z)) + 0.5 * max(curvature, 0.0)) / (0.9 * infeasibility)
    return max(penalty, 1.1 * needed)
