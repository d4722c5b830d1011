"""Sequential quadratic programming on HPIPM, stage-structured, for the transcribed OCP.

Written here rather than taken from CasADi's ``sqpmethod`` because this problem needs what
that solver does not offer together: the Lagrangian Hessian evaluated stage by stage (22×22
blocks, not the whole NLP's), convexified only when a QP fails, warm starts of primal and
dual iterates between solves, a penalty that needs no multipliers, and single real-time
iterations. (``sqpmethod`` with ``eigen-clip`` stopped after one iteration here and with
``regularize`` crawled: 100 iterations without converging on an 8 s task.)

The QPs are solved by HPIPM through ``casadi.conic`` with the OCP structure given (N, nx,
nu, ng per stage: HPIPM runs its Riccati recursion on the 22×22 stage blocks, no dense
condensing). What its time depends on, measured on the rough-terrain task (N = 330):

- κ's bounds. With the grasp pinned, κ is 1 before the grasp node and 0 after it, on one of
  its bounds at every node, and those bounds are weakly active (zero slack, zero
  multiplier): 18-32 interior-point iterations per QP. They are redundant there (the κ rows
  fix κ exactly), so the QP gets room for κ's step (the iterate is still clipped to
  [0, 1]): 7-15 iterations. The κ multipliers are then unique up to a constant, which
  does not enter the Hessian.
- the mode. With κ freed, "speed" takes 8 iterations where "robust" takes 7-9 but often
  fails on the exact Hessian (45 iterations, then every later QP is clipped); the
  multipliers of the two agree except in that null space. A QP with clipped blocks is
  tried in "robust" first ("speed" failed on a third of them, 16-55 iterations lost).
- the floor: about 10 ms per call (CasADi's copies into HPIPM's structures and HPIPM's
  set-up) plus 2.3-3 ms per interior-point iteration, so 25-35 ms for a typical QP of 8
  iterations on an idle core. Its tolerances (1e-5 to 1e-8), mu0 (0.1 to 100), warm start
  and predictor-corrector settings did not lower that (measured; speed's defaults were
  best). The linearization (stage functions, Jacobian and Hessian blocks) costs 8-10 ms.

Inputs and outputs go through preallocated numpy buffers (:class:`_InPlace`), not ``DM``:
converting the 160k-nonzero Hessian and Jacobian cost more than evaluating them.
"""

import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from groundstation.plan.compile import compiled
from groundstation.plan.transcription import (
    EPSILON,
    KAPPA,
    N_GRASP_ROWS,
    N_PARAM,
    NX,
    NZ,
    Transcription,
)

log = logging.getLogger(__name__)

MERIT_MEMORY = 4
"""Iterations the non-monotone line search looks back."""

QP_MODE = "speed"
"""HPIPM's mode (see :class:`SqpSolver`)."""
QP_SETTINGS = {
    "speed": {"mode": "speed"},
    "speed_mu1": {"mode": "speed", "mu0": 1.0},
    "robust": {"mode": "robust"},
    "balance": {"mode": "balance"},
    "speed_abs": {"mode": "speed_abs"},
}
"""HPIPM settings by name: a mode, and "speed_mu1", speed with the initial barrier at 1
instead of 10 (slower in general, 15 iterations instead of 9, but it solved QPs near an
SQP solution where "speed" stopped at its minimal step)."""
EXACT_QP_RETRIES = ()
"""Settings tried on the exact Hessian after ``qp_mode`` failed, before clipping. None by
default: a retry with "speed_mu1" cost 0-26 % more interior-point iterations on the shipped
tasks and saved no SQP iteration."""
STICKY_CLIP = True
"""Once a QP needed clipped blocks, keep clipping for the rest of the solve."""
CLIPPED_QP_MODES = ("robust", "speed")
"""HPIPM's modes tried in turn on a QP with clipped blocks."""
QP_INPUTS = ("h", "g", "a", "lba", "uba", "lbx", "ubx")
"""The conic's inputs set on every solve, in this order."""

EXACT_QP_ITERATIONS = 20
"""Interior-point iterations allowed to a QP with the unmodified Hessian. A convex one takes
7-15 in "speed" mode here; one that is not convex on the constraints' null space never
finishes, so it is cut short and the rest of the solve uses clipped blocks (slower to
converge, but safe). 20 instead of 45 saved 3-12 % of the interior-point iterations on the
shipped tasks and changed no SQP iteration."""


@dataclass(frozen=True)
class SqpResult:
    w: np.ndarray
    lam_g: np.ndarray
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


@dataclass
class _Linearization:
    f: float
    grad: np.ndarray
    g: np.ndarray
    jac: np.ndarray
    """Nonzeros of the constraint Jacobian, in the QP's sparsity order."""
    hessian_blocks: np.ndarray
    """(N, NZ, NZ) stage blocks of the Lagrangian's Hessian (a view into the buffers)."""


class _InPlace:
    """A CasADi function evaluated on preallocated numpy arrays (``Function.buffer``).

    Every input and output is a flat array of its nonzeros, column-major as CasADi stores
    them; an evaluation writes the outputs in place. This skips the conversion of inputs and
    outputs to and from ``DM``, which cost more than the evaluation itself here (13 ms
    against 9 ms per linearization at N = 330; 45 ms to build the QP's matrices).

    ``rebind``: bind a new buffer for every evaluation. A conic's buffer (CasADi 3.8) writes
    its outputs on the first evaluation only; a new one costs under a millisecond.
    """

    def __init__(self, function: ca.Function, rebind: bool = False) -> None:
        self.function = function
        self.rebind = rebind
        self.inputs = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._bind()

    def _bind(self) -> None:
        self._buffer, self._trigger = self.function.buffer()
        for i, array in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(array))
        for i, array in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(array))

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        """Evaluate with the first inputs set to ``inputs`` (the rest keep their values)."""
        for array, value in zip(self.inputs, inputs, strict=False):
            array[:] = np.ravel(value)
        return self.evaluate()

    def set_input(self, index: int, value: np.ndarray) -> None:
        self.inputs[index][:] = np.ravel(value)

    def evaluate(self) -> list[np.ndarray]:
        if self.rebind:
            self._bind()
        self._trigger()
        return self.outputs

    def stats(self) -> dict:
        """The statistics of the last evaluation (a conic's iterations and status)."""
        return self._buffer.stats()


class SqpSolver:
    """Exact-Hessian SQP with an ℓ1 merit line search, or real-time iterations (full steps).

    Built once per transcription; every solve takes its own parameters and bounds, so the
    same solver serves every fixed grasp node and every replan of a mission.
    """

    def __init__(
        self,
        transcription: Transcription,
        regularization: float = 1e-6,
        compile_functions: bool = True,
        qp_mode: str = QP_MODE,
        widen_kappa: bool = True,
    ) -> None:
        self.transcription = tr = transcription
        self.regularization = regularization
        self.widen_kappa = widen_kappa
        n, rows = tr.horizon, tr.grasp_nodes
        z, p = ca.SX.sym("z", NZ), ca.SX.sym("p", N_PARAM)
        lam_gap, lam_rows = ca.SX.sym("lam_gap", NX), ca.SX.sym("lam_rows", N_GRASP_ROWS)
        step, cost, grasp = (tr.stages.step(z, p), tr.stages.cost(z, p), tr.stages.grasp_rows(z, p))
        lagrangian = cost + ca.dot(lam_gap, step) + ca.dot(lam_rows, grasp)
        outputs = [
            step,
            grasp,
            cost,
            ca.gradient(cost, z),
            ca.jacobian(step, z),
            ca.jacobian(grasp, z),
            ca.hessian(lagrangian, z)[0],
        ]
        derivatives = ca.Function(
            "sqp_stage_derivatives",
            [z, p, lam_gap, lam_rows],
            [ca.densify(v) for v in outputs],
        )
        values = ca.Function(
            "sqp_stage_values", [z, p], [ca.densify(v) for v in (step, grasp, cost)]
        )
        self._derivatives = _InPlace(compiled(derivatives, compile_functions).map(n))
        self._values = _InPlace(compiled(values, compile_functions).map(n))
        self._jacobian_layout = _JacobianLayout(n, rows)
        self._hessian_sparsity = _block_diagonal_sparsity(n)
        self.last_qp_iterations: int | None = None
        self.trace: list[tuple[bool, int, float]] = []
        """(convexified, interior-point iterations, seconds) of every QP since cleared."""
        self._kappa_columns = np.append(np.arange(n) * NZ + KAPPA, n * NZ + KAPPA)
        self._hessian_values = np.zeros(self._hessian_sparsity.nnz())
        self._hessian_values[n * NZ * NZ :] = np.eye(NX).ravel() * regularization
        clipped = CLIPPED_QP_MODES
        exact = (qp_mode, *(m for m in EXACT_QP_RETRIES if m != qp_mode))
        self._attempts = {
            False: [*((False, mode) for mode in exact), *((True, mode) for mode in clipped)],
            True: [(True, mode) for mode in clipped],
        }
        """QPs tried in turn, (convexified, HPIPM mode), before and after a first clip."""
        self._qp = {
            (convexify, mode): _InPlace(
                ca.conic(
                    "sqp_qp",
                    "hpipm",
                    {"h": self._hessian_sparsity, "a": self._jacobian_layout.sparsity},
                    {
                        "N": n,
                        "nx": [NX] * (n + 1),
                        "nu": [NZ - NX] * n + [0],
                        "ng": tr.constraints_per_stage,
                        "error_on_fail": False,
                        "print_time": False,
                        "hpipm": {
                            "iter_max": 100 if convexify else EXACT_QP_ITERATIONS,
                            **QP_SETTINGS[mode],
                        },
                    },
                ),
                rebind=True,
            )
            for convexify, mode in {*self._attempts[False], *self._attempts[True]}
        }
        self._qp_inputs = [ca.conic_in().index(name) for name in QP_INPUTS]
        self._qp_outputs = [ca.conic_out().index(name) for name in ("x", "lam_a")]

    def shifted_multipliers(self, lam_g: np.ndarray, shift: int) -> np.ndarray:
        """Constraint multipliers of a solution started ``shift`` stages later."""
        return self._jacobian_layout.shifted_multipliers(lam_g, shift)

    # -- evaluation -------------------------------------------------------------------

    def _stages(self, w: np.ndarray) -> np.ndarray:
        """The stage vectors z_k of w, flat: (N, NZ) row-major is NZ × N column-major."""
        n = self.transcription.horizon
        return w[: n * NZ]

    def _constraints(self, step: np.ndarray, grasp: np.ndarray, w: np.ndarray) -> np.ndarray:
        """g(w), interleaved: gap_k = F(z_k) − x_{k+1}, then the grasp rows of node k.

        ``step`` is (N, NX) and ``grasp`` (N, 7), one row per stage.
        """
        tr = self.transcription
        n, rows = tr.horizon, tr.grasp_nodes
        stages = w[: n * NZ].reshape(n, NZ)
        next_states = np.vstack([stages[1:, :NX], w[n * NZ :]])
        gaps = step - next_states
        head = np.hstack([gaps[:rows], grasp[:rows]]).ravel()
        return np.concatenate([head, gaps[rows:].ravel()])

    def _objective_and_constraints(self, w: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        n = self.transcription.horizon
        step, grasp, cost = self._values(self._stages(w), p)
        return float(cost.sum()), self._constraints(
            step.reshape(n, NX), grasp.reshape(n, N_GRASP_ROWS), w
        )

    def _merit_terms(self, w: np.ndarray, p: np.ndarray) -> tuple[float, float]:
        """(f, ‖c‖₁) at w: the objective and the ℓ1 norm of constraint violation."""
        f, g = self._objective_and_constraints(w, p)
        return f, float(np.sum(_violations(g, *self.transcription.constraint_bounds)))

    def _linearize(self, w: np.ndarray, p: np.ndarray, lam: np.ndarray) -> _Linearization:
        n = self.transcription.horizon
        lam_gap, lam_rows = self._jacobian_layout.split_multipliers(lam)
        step, grasp, cost, grad, jac_step, jac_grasp, hess = self._derivatives(
            self._stages(w), p, lam_gap, lam_rows
        )
        g = self._constraints(step.reshape(n, NX), grasp.reshape(n, N_GRASP_ROWS), w)
        jac = self._jacobian_layout.values(jac_step, jac_grasp)
        gradient = np.concatenate([grad, np.zeros(NX)])
        # column-major NZ × NZ blocks, stage after stage; symmetric, so read as row-major
        blocks = hess.reshape(n, NZ, NZ)
        return _Linearization(float(cost.sum()), gradient, g, jac, blocks)

    def _hessian(
        self, blocks: np.ndarray, free: np.ndarray, clip: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """The QP Hessian's nonzeros from stage blocks: regularized, or eigenvalue-clipped.

        Rows and columns of variables fixed by their bounds (lbw = ubw) are cleared first
        (``free`` is the (N, NZ, NZ) mask of the rest): their step is zero, so this changes
        no QP solution, but their cross terms (ε with the state, through the
        complementarity rows) would make the blocks indefinite.
        """
        n = self.transcription.horizon
        blocks = blocks * free
        if clip:
            blocks = 0.5 * (blocks + blocks.transpose(0, 2, 1))
            values, vectors = np.linalg.eigh(blocks)
            values = np.maximum(values, self.regularization)
            blocks = np.einsum("kij,kj,klj->kil", vectors, values, vectors)
        else:
            blocks.reshape(n, NZ * NZ)[:, :: NZ + 1] += self.regularization
        self._hessian_values[: n * NZ * NZ] = blocks.ravel()
        return self._hessian_values, blocks

    # -- iteration --------------------------------------------------------------------

    def solve(
        self,
        w0: np.ndarray,
        p: np.ndarray,
        lbw: np.ndarray,
        ubw: np.ndarray,
        lam_g0: np.ndarray | None = None,
        max_iter: int = 30,
        tolerance: float = 1e-8,
        line_search: bool = True,
        convexify: bool = False,
    ) -> SqpResult:
        """Iterate from ``w0`` with per-stage parameters ``p`` (N, N_PARAM).

        Converged means the largest constraint violation is below ``tolerance`` and the
        objective changed by less than ``tolerance`` relative over the last iteration. With
        ``line_search=False`` every step is taken in full (a real-time iteration). With
        ``convexify`` the Hessian's blocks are eigenvalue-clipped from the first iteration.
        """
        tr = self.transcription
        lbg, ubg = tr.constraint_bounds
        params = np.ascontiguousarray(p, dtype=float)
        w = np.clip(np.asarray(w0, dtype=float), lbw, ubw)
        lam = np.zeros(len(lbg)) if lam_g0 is None else np.asarray(lam_g0, dtype=float)
        penalty, merits = 10.0, []
        qp_time = eval_time = 0.0
        step_norm, message, converged, previous_f = np.inf, "maximum iterations", False, None
        iteration = 0
        first_qp = len(self.trace)
        for iteration in range(1, max_iter + 1):
            started = time.perf_counter()
            lin = self._linearize(w, params, lam)
            eval_time += time.perf_counter() - started
            violation = float(np.max(_violations(lin.g, lbg, ubg), initial=0.0))
            if (
                previous_f is not None
                and violation < tolerance
                and abs(lin.f - previous_f) <= tolerance * max(1.0, abs(lin.f))
            ):
                converged, message = True, f"converged in {iteration - 1} iterations"
                break
            started = time.perf_counter()
            step, lam_qp, blocks, clipped = self._solve_qp(lin, w, lbw, ubw, lbg, ubg, convexify)
            convexify = convexify or (clipped and STICKY_CLIP)
            qp_time += time.perf_counter() - started
            if step is None:
                message = "QP failed even with a convexified Hessian"
                break
            step_norm = float(np.max(np.abs(step)))
            alpha = 1.0
            if line_search:
                penalty = _updated_penalty(penalty, step, lin, blocks, lbg, ubg)
                alpha = self._line_search(w, step, params, lin, penalty, merits)
            log.debug(
                "sqp %2d: f %.8g, violation %.2e, |step| %.2e, alpha %.3g, qp iterations %s",
                iteration,
                lin.f,
                violation,
                step_norm,
                alpha,
                self.last_qp_iterations,
            )
            previous_f = lin.f
            w = np.clip(w + alpha * step, lbw, ubw)
            lam = lam + alpha * (lam_qp - lam)
        f, g = self._objective_and_constraints(w, params)
        return SqpResult(
            w=w,
            lam_g=lam,
            objective=f,
            iterations=iteration,
            converged=converged,
            max_violation=float(np.max(_violations(g, lbg, ubg), initial=0.0)),
            step_norm=step_norm,
            qp_time_s=qp_time,
            eval_time_s=eval_time,
            message=message,
            qp_iterations=sum(int(its or 0) for _, its, _ in self.trace[first_qp:]),
        )

    def _solve_qp(self, lin, w, lbw, ubw, lbg, ubg, convexify: bool):
        """The SQP step, the new multipliers, the Hessian blocks used and whether they were
        convexified; if the exact Hessian's QP fails, its blocks are clipped and it is solved
        again. None for the step if even that fails."""
        n = self.transcription.horizon
        fixed = (lbw == ubw)[: n * NZ].reshape(n, NZ)
        free = ~fixed[:, :, None] & ~fixed[:, None, :]
        lbx, ubx = lbw - w, ubw - w
        if self.widen_kappa and np.all(fixed[:, NX + EPSILON]):
            # With every ε fixed (a pinned grasp), κ follows from the linear κ rows exactly
            # and sits on one of its bounds at every node. Those bounds are then redundant
            # but weakly active (zero slack and zero multiplier), which slows the interior
            # point (18-32 iterations instead of 7-15 here): give κ's step room; the
            # iterate is still clipped to [0, 1].
            widened = self._kappa_columns[lbw[self._kappa_columns] < ubw[self._kappa_columns]]
            lbx[widened], ubx[widened] = -1.0, 1.0
        hessians = {}
        for clip, mode in self._attempts[convexify]:
            if clip not in hessians:
                hessians[clip] = self._hessian(lin.hessian_blocks, free, clip)
            hess, blocks = hessians[clip]
            qp = self._qp[clip, mode]
            started = time.perf_counter()
            values = (hess, lin.grad, lin.jac, lbg - lin.g, ubg - lin.g, lbx, ubx)
            for index, value in zip(self._qp_inputs, values, strict=True):
                qp.set_input(index, value)
            outputs = qp.evaluate()
            x, lam_a = (outputs[index] for index in self._qp_outputs)
            stats = qp.stats()
            self.last_qp_iterations = stats.get("iter_count")
            self.trace.append((clip, self.last_qp_iterations, time.perf_counter() - started))
            if stats.get("success", False) and np.all(np.isfinite(x)):
                return x.copy(), lam_a.copy(), blocks.copy(), clip
            log.debug("QP failed (%s), clip=%s, mode %s", stats.get("return_status"), clip, mode)
        return None, None, None, True

    def _line_search(self, w, step, params, lin, penalty, history: list[float]) -> float:
        """Backtracking on the ℓ1 merit f + ρ‖c‖₁, non-monotone over recent iterations.

        A step is accepted if it lowers the merit below the largest of the last few merits
        (a watchdog against the Maratos effect, which otherwise halves full steps).
        """
        lbg, ubg = self.transcription.constraint_bounds
        infeasibility = float(np.sum(_violations(lin.g, lbg, ubg)))
        merit = lin.f + penalty * infeasibility
        reference = max([merit, *history[-MERIT_MEMORY:]])
        history.append(merit)
        slope = float(lin.grad @ step) - penalty * infeasibility
        alpha = 1.0
        for _ in range(12):
            f_new, infeasibility_new = self._merit_terms(w + alpha * step, params)
            if f_new + penalty * infeasibility_new <= reference + 1e-4 * alpha * min(slope, 0.0):
                return alpha
            alpha *= 0.5
        return alpha


class _JacobianLayout:
    """Where each stage block lands in the interleaved constraint Jacobian, computed once.

    The stage Jacobians come as CasADi writes a mapped function's outputs: column-major
    NX × (NZ·N) for the gaps and 7 × (NZ·N) for the grasp rows.
    """

    def __init__(self, horizon: int, grasp_nodes: int) -> None:
        self.horizon, self.grasp_nodes = horizon, grasp_nodes
        rows, cols, sources = [], [], []
        n_step = horizon * NX * NZ
        n_grasp = horizon * N_GRASP_ROWS * NZ
        r_step, c_step = np.meshgrid(np.arange(NX), np.arange(NZ), indexing="ij")
        r_grasp, c_grasp = np.meshgrid(np.arange(N_GRASP_ROWS), np.arange(NZ), indexing="ij")
        row = 0
        for k in range(horizon):
            rows += [row + r_step.ravel(), np.arange(row, row + NX)]
            cols += [k * NZ + c_step.ravel(), np.arange((k + 1) * NZ, (k + 1) * NZ + NX)]
            sources += [
                (k * NZ + c_step.ravel()) * NX + r_step.ravel(),
                n_step + n_grasp + np.arange(k * NX, (k + 1) * NX),
            ]
            row += NX
            if k < grasp_nodes:
                rows.append(row + r_grasp.ravel())
                cols.append(k * NZ + c_grasp.ravel())
                sources.append(n_step + (k * NZ + c_grasp.ravel()) * N_GRASP_ROWS + r_grasp.ravel())
                row += N_GRASP_ROWS
        rows, cols, sources = (np.concatenate(a) for a in (rows, cols, sources))
        order = np.lexsort((rows, cols))  # column-major, as CasADi stores nonzeros
        self.order = sources[order]
        self.sparsity = ca.Sparsity.triplet(
            row, horizon * NZ + NX, rows[order].tolist(), cols[order].tolist()
        )
        self._minus_ones = -np.ones(horizon * NX)

    def values(self, jac_step: np.ndarray, jac_grasp: np.ndarray) -> np.ndarray:
        """The Jacobian's nonzeros in :attr:`sparsity`'s order."""
        return np.concatenate([jac_step, jac_grasp, self._minus_ones])[self.order]

    def matrix(self, jac_step: np.ndarray, jac_grasp: np.ndarray) -> ca.DM:
        return ca.DM(self.sparsity, self.values(jac_step, jac_grasp))

    def split_multipliers(self, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-stage multipliers (N, NX) of the gaps and (N, 7) of the grasp rows."""
        n, rows = self.horizon, self.grasp_nodes
        head = lam[: rows * (NX + N_GRASP_ROWS)].reshape(rows, NX + N_GRASP_ROWS)
        tail = lam[rows * (NX + N_GRASP_ROWS) :].reshape(n - rows, NX)
        lam_rows = np.zeros((n, N_GRASP_ROWS))
        lam_rows[:rows] = head[:, NX:]
        return np.vstack([head[:, :NX], tail]), lam_rows

    def join_multipliers(self, lam_gap: np.ndarray, lam_rows: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`split_multipliers`."""
        rows = self.grasp_nodes
        head = np.hstack([lam_gap[:rows], lam_rows[:rows]]).ravel()
        return np.concatenate([head, lam_gap[rows:].ravel()])

    def shifted_multipliers(self, lam: np.ndarray, shift: int) -> np.ndarray:
        """Multipliers of a solution started ``shift`` stages later; the tail's are zero."""
        lam_gap, lam_rows = self.split_multipliers(lam)
        gap, rows = np.zeros_like(lam_gap), np.zeros_like(lam_rows)
        gap[: self.horizon - shift] = lam_gap[shift:]
        rows[: self.horizon - shift] = lam_rows[shift:]
        return self.join_multipliers(gap, rows)


def _updated_penalty(penalty, step, lin, blocks, lbg, ubg) -> float:
    """Raise ρ so the step descends on the ℓ1 merit (Nocedal & Wright, eq. 18.36).

    Needs no multipliers, so a step taken with a convexified Hessian is judged alike.
    """
    infeasibility = float(np.sum(_violations(lin.g, lbg, ubg)))
    if infeasibility <= 0.0:
        return penalty
    n = len(blocks)
    z = step[: n * NZ].reshape(n, NZ)
    curvature = float(np.einsum("ki,kij,kj->", z, blocks, z))
    needed = (float(lin.grad @ step) + 0.5 * max(curvature, 0.0)) / (0.9 * infeasibility)
    return max(penalty, 1.1 * needed)


def _violations(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> np.ndarray:
    return np.maximum(g - ubg, lbg - g).clip(min=0.0)


def _block_diagonal_sparsity(horizon: int) -> ca.Sparsity:
    """Dense NZ blocks per stage, then the terminal NX block."""
    sizes = [NZ] * horizon + [NX]
    return ca.diagcat(*[ca.DM.ones(s, s) for s in sizes]).sparsity()
