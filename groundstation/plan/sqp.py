"""Sequential quadratic programming on HPIPM, stage-structured, for the transcribed OCP.

Written here rather than taken from CasADi's ``sqpmethod`` because this problem needs what
that solver does not offer together: the Lagrangian Hessian evaluated stage by stage (22×22
blocks, not the whole NLP's), convexified only when a QP fails, warm starts of primal and
dual iterates between solves, a penalty that needs no multipliers, and single real-time
iterations. (``sqpmethod`` with ``eigen-clip`` stopped after one iteration here and with
``regularize`` crawled: 100 iterations without converging on an 8 s task.)

The QPs are solved by HPIPM through ``casadi.conic`` with the OCP structure given. Its
"robust" mode is used: "speed_abs" returned good primal steps but multipliers that missed
the QP's stationarity by 1e3, and the exact Hessian needs the multipliers.
"""

import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from groundstation.plan.compile import compiled
from groundstation.plan.transcription import N_GRASP_ROWS, N_PARAM, NX, NZ, Transcription

log = logging.getLogger(__name__)

MERIT_MEMORY = 4

EXACT_QP_ITERATIONS = 45
"""Interior-point iterations allowed to a QP with the unmodified Hessian. A convex one took
20-32 here; one that is not convex on the constraints' null space never finishes, so it is
cut short and the rest of the solve uses clipped blocks (slower to converge, but safe)."""
"""Iterations the non-monotone line search looks back."""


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


@dataclass
class _Linearization:
    f: float
    grad: np.ndarray
    g: np.ndarray
    jac: ca.DM
    hessian_blocks: np.ndarray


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
    ) -> None:
        self.transcription = tr = transcription
        self.regularization = regularization
        n, rows = tr.horizon, tr.grasp_nodes
        z, p = ca.SX.sym("z", NZ), ca.SX.sym("p", N_PARAM)
        lam_gap, lam_rows = ca.SX.sym("lam_gap", NX), ca.SX.sym("lam_rows", N_GRASP_ROWS)
        step, cost, grasp = (tr.stages.step(z, p), tr.stages.cost(z, p), tr.stages.grasp_rows(z, p))
        lagrangian = cost + ca.dot(lam_gap, step) + ca.dot(lam_rows, grasp)
        derivatives = ca.Function(
            "sqp_stage_derivatives",
            [z, p, lam_gap, lam_rows],
            [
                step,
                grasp,
                cost,
                ca.gradient(cost, z),
                ca.jacobian(step, z),
                ca.jacobian(grasp, z),
                ca.hessian(lagrangian, z)[0],
            ],
        )
        values = ca.Function("sqp_stage_values", [z, p], [step, grasp, cost])
        self._derivatives = compiled(derivatives, compile_functions).map(n)
        self._values = compiled(values, compile_functions).map(n)
        self._jacobian_layout = _JacobianLayout(n, rows)
        self._hessian_sparsity = _block_diagonal_sparsity(n)
        self.last_qp_iterations: int | None = None
        self._qp = {
            convexify: ca.conic(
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
                        "mode": "robust",
                    },
                },
            )
            for convexify in (False, True)
        }

    # -- evaluation -------------------------------------------------------------------

    def _stages(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.transcription.horizon
        return w[: n * NZ].reshape(n, NZ).T, w[n * NZ :]

    def _constraints(self, step: np.ndarray, grasp: np.ndarray, w: np.ndarray) -> np.ndarray:
        """g(w), interleaved: gap_k = F(z_k) − x_{k+1}, then the grasp rows of node k."""
        tr = self.transcription
        n = tr.horizon
        stages, terminal = self._stages(w)
        next_states = np.hstack([stages[:NX, 1:], terminal[:, None]])
        gaps = step - next_states
        parts = [gaps[:, : tr.grasp_nodes], grasp[:, : tr.grasp_nodes]]
        head = np.vstack(parts).T.ravel()
        return np.concatenate([head, gaps[:, tr.grasp_nodes : n].T.ravel()])

    def _objective_and_constraints(self, w: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
        stages, _ = self._stages(w)
        step, grasp, cost = (np.asarray(v) for v in self._values(stages, p))
        return float(cost.sum()), self._constraints(step, grasp, w)

    def _merit_terms(self, w: np.ndarray, p: np.ndarray) -> tuple[float, float]:
        """(f, ‖c‖₁) at w: the objective and the ℓ1 norm of constraint violation."""
        f, g = self._objective_and_constraints(w, p)
        return f, float(np.sum(_violations(g, *self.transcription.constraint_bounds)))

    def _linearize(self, w: np.ndarray, p: np.ndarray, lam: np.ndarray) -> _Linearization:
        tr = self.transcription
        n, rows = tr.horizon, tr.grasp_nodes
        stages, _ = self._stages(w)
        lam_gap, lam_rows = self._jacobian_layout.split_multipliers(lam)
        step, grasp, cost, grad, jac_step, jac_grasp, hess = (
            np.asarray(v) for v in self._derivatives(stages, p, lam_gap, lam_rows)
        )
        g = self._constraints(step, grasp, w)
        jac = self._jacobian_layout.matrix(
            jac_step.reshape(NX, n, NZ).transpose(1, 0, 2),
            jac_grasp.reshape(N_GRASP_ROWS, n, NZ).transpose(1, 0, 2)[:rows],
        )
        gradient = np.concatenate([grad.T.ravel(), np.zeros(NX)])
        blocks = hess.reshape(NZ, n, NZ).transpose(1, 0, 2)
        return _Linearization(float(cost.sum()), gradient, g, jac, blocks)

    def _hessian(
        self, blocks: np.ndarray, fixed: np.ndarray, clip: bool
    ) -> tuple[ca.DM, np.ndarray]:
        """The QP Hessian from stage blocks: regularized, or with eigenvalues clipped.

        Rows and columns of variables fixed by their bounds (lbw = ubw) are cleared first:
        their step is zero, so this changes no QP solution, but their cross terms (ε with
        the state, through the complementarity rows) would make the blocks indefinite.
        """
        blocks = 0.5 * (blocks + blocks.transpose(0, 2, 1))
        blocks = blocks * ~fixed[:, :, None] * ~fixed[:, None, :]
        if clip:
            values, vectors = np.linalg.eigh(blocks)
            values = np.maximum(values, self.regularization)
            blocks = np.einsum("kij,kj,klj->kil", vectors, values, vectors)
        else:
            blocks = blocks + self.regularization * np.eye(NZ)
        terminal = self.regularization * np.eye(NX)
        nonzeros = np.concatenate([blocks.transpose(0, 2, 1).ravel(), terminal.ravel()])
        return ca.DM(self._hessian_sparsity, nonzeros), blocks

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
    ) -> SqpResult:
        """Iterate from ``w0`` with per-stage parameters ``p`` (N, 27).

        Converged means the largest constraint violation is below ``tolerance`` and the
        objective changed by less than ``tolerance`` relative over the last iteration. With
        ``line_search=False`` every step is taken in full (a real-time iteration).
        """
        tr = self.transcription
        lbg, ubg = tr.constraint_bounds
        params = np.asarray(p, dtype=float).T
        w = np.clip(np.asarray(w0, dtype=float), lbw, ubw)
        lam = np.zeros(len(lbg)) if lam_g0 is None else np.asarray(lam_g0, dtype=float)
        penalty, merits = 10.0, []
        qp_time = eval_time = 0.0
        step_norm, message, converged, previous_f = np.inf, "maximum iterations", False, None
        convexify = False
        iteration = 0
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
            step, lam_qp, blocks, convexify = self._solve_qp(lin, w, lbw, ubw, lbg, ubg, convexify)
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
        )

    def _solve_qp(self, lin, w, lbw, ubw, lbg, ubg, convexify: bool):
        """The SQP step, the new multipliers, the Hessian blocks used and whether they were
        convexified; if the exact Hessian's QP fails, its blocks are clipped and it is solved
        again. None for the step if even that fails."""
        n = self.transcription.horizon
        fixed = (lbw == ubw)[: n * NZ].reshape(n, NZ)
        for clip in (False, True) if not convexify else (True,):
            hess, blocks = self._hessian(lin.hessian_blocks, fixed, clip)
            qp = self._qp[clip]
            sol = qp(
                h=hess,
                g=lin.grad,
                a=lin.jac,
                lba=lbg - lin.g,
                uba=ubg - lin.g,
                lbx=lbw - w,
                ubx=ubw - w,
            )
            step = np.asarray(sol["x"]).ravel()
            self.last_qp_iterations = qp.stats().get("iter_count")
            if qp.stats().get("success", False) and np.all(np.isfinite(step)):
                return step, np.asarray(sol["lam_a"]).ravel(), blocks, clip
            log.debug("QP failed (%s), clip=%s", qp.stats().get("return_status"), clip)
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
    """Where each stage block lands in the interleaved constraint Jacobian, computed once."""

    def __init__(self, horizon: int, grasp_nodes: int) -> None:
        self.horizon, self.grasp_nodes = horizon, grasp_nodes
        rows, cols, sources = [], [], []
        n_step = horizon * NX * NZ
        n_grasp = grasp_nodes * N_GRASP_ROWS * NZ
        row = 0
        for k in range(horizon):
            z_cols = np.arange(k * NZ, (k + 1) * NZ)
            next_cols = np.arange((k + 1) * NZ, (k + 1) * NZ + NX)
            r = np.repeat(np.arange(row, row + NX), NZ)
            rows += [r, np.arange(row, row + NX)]
            cols += [np.tile(z_cols, NX), next_cols]
            sources += [
                np.arange(k * NX * NZ, (k + 1) * NX * NZ),
                n_step + n_grasp + np.arange(k * NX, (k + 1) * NX),
            ]
            row += NX
            if k < grasp_nodes:
                rows.append(np.repeat(np.arange(row, row + N_GRASP_ROWS), NZ))
                cols.append(np.tile(z_cols, N_GRASP_ROWS))
                start = n_step + k * N_GRASP_ROWS * NZ
                sources.append(np.arange(start, start + N_GRASP_ROWS * NZ))
                row += N_GRASP_ROWS
        rows, cols, sources = (np.concatenate(a) for a in (rows, cols, sources))
        order = np.lexsort((rows, cols))  # column-major, as CasADi stores nonzeros
        self.order = sources[order]
        self.sparsity = ca.Sparsity.triplet(
            row, horizon * NZ + NX, rows[order].tolist(), cols[order].tolist()
        )
        self._minus_ones = -np.ones(horizon * NX)

    def matrix(self, jac_step: np.ndarray, jac_grasp: np.ndarray) -> ca.DM:
        values = np.concatenate([jac_step.ravel(), jac_grasp.ravel(), self._minus_ones])
        return ca.DM(self.sparsity, values[self.order])

    def split_multipliers(self, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-stage multipliers (NX, N) of the gaps and (7, N) of the grasp rows."""
        n, rows = self.horizon, self.grasp_nodes
        head = lam[: rows * (NX + N_GRASP_ROWS)].reshape(rows, NX + N_GRASP_ROWS)
        tail = lam[rows * (NX + N_GRASP_ROWS) :].reshape(n - rows, NX)
        lam_gap = np.vstack([head[:, :NX], tail]).T
        lam_rows = np.zeros((N_GRASP_ROWS, n))
        lam_rows[:, :rows] = head[:, NX:].T
        return lam_gap, lam_rows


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
