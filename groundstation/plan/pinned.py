"""The OCP with its grasp node pinned, as the SQP sees it: stage functions, layout, values.

With the grasp pinned at node g (ε one-hot there, see the planner) κ and ε are constants:
κ_k = κ_0 up to g and 0 after it. What is still free is the hook-form state ξ̃ (16) and the
input u = [F, τ] (4) of the stages 0 … M − 1 of the active horizon M (a replan's tail past
M is fixed at the hover), with the seven grasp rows at node g alone: the complementarity rows
of every other node are ε_k·e_k = 0·e_k, identically zero. The solver reads and writes the
transcription's full decision vector w, so its solution is one of the problem IPOPT solves.

The stage functions are CasADi's, compiled (:mod:`~groundstation.plan.compile`), mapped
over the horizon and evaluated on preallocated numpy buffers (:class:`InPlace`).
"""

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

NXI = 16
"""Free states per node: ξ̃ (κ is fixed by the pinned grasp)."""
NV = 4
"""Free inputs per stage: [F, τ] (ε is fixed by the pinned grasp)."""
NR = NXI + NV


class InPlace:
    """A CasADi function evaluated on preallocated numpy arrays (``Function.buffer``).

    Every input and output is a flat array of its nonzeros, column-major as CasADi stores
    them; an evaluation writes the outputs in place (the next evaluation overwrites them).
    This skips the conversion of inputs and outputs to and from ``DM``, which cost more than
    the evaluation itself here (13 ms against 9 ms per linearization at N = 330).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self.inputs = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._buffer, self._trigger = function.buffer()
        for i, array in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(array))
        for i, array in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(array))

    def __call__(self, *inputs: np.ndarray) -> list[np.ndarray]:
        for array, value in zip(self.inputs, inputs, strict=True):
            array[:] = np.ravel(value)
        self._trigger()
        return self.outputs


class PinnedStages:
    """The pinned problem's stage functions of z = [ξ̃, u] and p = [stage parameters, κ].

    ``derivatives`` (z, p, λ) → F, l, ∇l, ∂F/∂z, ∇²(l + λᵀF) (7 ms for 330 stages);
    ``first_order`` (z, p) → the same without the Hessian (2 ms); ``values`` (z, p) → F, l
    (0.1 ms); ``grasp`` (ξ̃, p, ε, μ) → the grasp rows ε·e/σ, their Jacobian and ∇²(μᵀ rows),
    at one node.
    """

    def __init__(self, transcription: Transcription, compile_functions: bool = True) -> None:
        tr = transcription
        self.horizon = tr.horizon
        xi, u = ca.SX.sym("xi", NXI), ca.SX.sym("u", NV)
        p, lam = ca.SX.sym("p", N_PARAM + 1), ca.SX.sym("lam", NXI)
        z = ca.vertcat(xi, p[N_PARAM], u, 0)  # [ξ̃, κ, u, ε]; F_ξ does not depend on ε
        step = tr.stages.step(z, p[:N_PARAM])[:NXI]
        cost = tr.stages.cost(z, p[:N_PARAM])
        zr = ca.vertcat(xi, u)
        first = [step, cost, ca.gradient(cost, zr), ca.jacobian(step, zr)]
        hessian = ca.hessian(cost + ca.dot(lam, step), zr)[0]
        epsilon, mu = ca.SX.sym("epsilon"), ca.SX.sym("mu", N_GRASP_ROWS)
        rows = tr.stages.grasp_rows(ca.vertcat(xi, 1, ca.DM.zeros(EPSILON), epsilon), p[:N_PARAM])
        functions = {
            "derivatives": ca.Function(
                "sqp_pinned_derivatives", [zr, p, lam], [ca.densify(v) for v in [*first, hessian]]
            ),
            "first_order": ca.Function(
                "sqp_pinned_first_order", [zr, p], [ca.densify(v) for v in first]
            ),
            "values": ca.Function("sqp_pinned_values", [zr, p], [step, cost]),
        }
        grasp = ca.Function(
            "sqp_pinned_grasp",
            [xi, p, epsilon, mu],
            [
                ca.densify(v)
                for v in (rows, ca.jacobian(rows, xi), ca.hessian(ca.dot(mu, rows), xi)[0])
            ],
        )
        mapped = {
            name: InPlace(compiled(f, compile_functions).map(tr.horizon))
            for name, f in functions.items()
        }
        self.derivatives = mapped["derivatives"]
        self.first_order = mapped["first_order"]
        self.values = mapped["values"]
        self.grasp = InPlace(compiled(grasp, compile_functions))


@dataclass
class Pinned:
    """A pinned problem's layout: where its free variables sit in w, and its fixed parts."""

    horizon: int
    active: int
    """M: stages 0 … M − 1 are free (the state at M is fixed, as the tail after it)."""
    node: int
    kappa0: float
    xi: np.ndarray
    """(M + 1, 16) indices of ξ̃_k in w."""
    u: np.ndarray
    """(M, 4) indices of u_k in w."""
    params: np.ndarray
    """(N, N_PARAM + 1) stage parameters with κ_k appended (zero past M)."""
    lower: np.ndarray
    upper: np.ndarray
    """(M + 1, 20) bounds of [ξ̃_k, u_k] (the last row's u part unused)."""

    @classmethod
    def of(cls, p, lbw, ubw, node: int, active: int) -> "Pinned":
        """The layout of the problem with stage parameters ``p`` (N, N_PARAM) and bounds
        ``lbw``, ``ubw`` (with the grasp pinned at ``node``)."""
        n = len(p)
        kappa0 = float(lbw[KAPPA])
        nodes = np.arange(active + 1)
        xi = nodes[:, None] * NZ + np.arange(NXI)
        u = nodes[:active, None] * NZ + NX + np.arange(NV)
        params = np.zeros((n, N_PARAM + 1))
        params[:active, :N_PARAM] = p[:active]
        params[:active, N_PARAM] = np.where(nodes[:active] <= node, kappa0, 0.0)
        lower, upper = np.zeros((active + 1, NR)), np.zeros((active + 1, NR))
        lower[:, :NXI], upper[:, :NXI] = lbw[xi], ubw[xi]
        lower[:-1, NXI:], upper[:-1, NXI:] = lbw[u], ubw[u]
        return cls(n, active, node, kappa0, xi, u, params, lower, upper)

    def stages(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ξ̃ (M + 1, 16), u (M, 4)) of w."""
        return w[self.xi], w[self.u]

    def stage_vectors(self, w: np.ndarray) -> np.ndarray:
        """(N, 20) [ξ̃_k, u_k], zero past M: the mapped functions' input."""
        xi, u = self.stages(w)
        stages = np.zeros((self.horizon, NR))
        stages[: self.active, :NXI], stages[: self.active, NXI:] = xi[:-1], u
        return stages

    def vector(self, w0, lbw, ubw) -> np.ndarray:
        """``w0`` within its bounds, with κ and ε as the pinned grasp has them."""
        n = self.horizon
        w = np.clip(np.asarray(w0, dtype=float), lbw, ubw)
        w[np.arange(n + 1) * NZ + KAPPA] = np.where(np.arange(n + 1) <= self.node, self.kappa0, 0)
        epsilon = np.zeros(n)
        epsilon[self.node] = self.kappa0
        w[np.arange(n) * NZ + NX + EPSILON] = epsilon
        return w

    def stepped(self, w, step, alpha: float) -> np.ndarray:
        """w + α·step on the free variables, within the bounds; ``step`` is (M, 20), row k
        [Δξ̃_{k+1}, Δu_k]."""
        w = w.copy()
        m = self.active
        xi = w[self.xi[1:]] + alpha * step[:, :NXI]
        w[self.xi[1:]] = np.clip(xi, self.lower[1:, :NXI], self.upper[1:, :NXI])
        u = w[self.u] + alpha * step[:, NXI:]
        w[self.u] = np.clip(u, self.lower[:m, NXI:], self.upper[:m, NXI:])
        return w

    def at_bounds(self, w) -> tuple[np.ndarray, np.ndarray]:
        """(stage, index) of the free variables at one of their bounds."""
        xi, u = self.stages(w)
        values = np.zeros((self.active + 1, NR))
        values[:, :NXI], values[:-1, NXI:] = xi, u
        active = (np.abs(values - self.lower) < 1e-9) | (np.abs(values - self.upper) < 1e-9)
        active[0, :NXI] = False  # ξ̃_0 is not a variable of the QP
        return np.nonzero(active[: self.active])


@dataclass
class Linearization:
    """The QP's data at an iterate (views of the stage functions' outputs are copied)."""

    f: float
    gaps: np.ndarray
    """(M, 16) F(z_k) − ξ̃_{k+1}."""
    rows: np.ndarray
    """(7,) the grasp rows at the node."""
    grad: np.ndarray
    """(M, 20)."""
    jac: np.ndarray
    """(M, 20, 16): stage k's ∂F/∂[ξ̃, u], column by column."""
    grasp_jac: np.ndarray
    """(16, 7): ∂rows/∂ξ̃, column by column."""
    grasp_hessian: np.ndarray
    """(16, 16): the grasp rows' part of the Lagrangian's Hessian, at the node."""
    stage_hessian: np.ndarray
    """(M, 20, 20) the Lagrangian's stage blocks without the grasp rows' part (that of the
    fixed ξ̃_0 cleared)."""

    def hessian(self, node: int) -> np.ndarray:
        """The Lagrangian's stage blocks, the grasp rows' part at ``node`` included."""
        blocks = self.stage_hessian.copy()
        blocks[node, :NXI, :NXI] += self.grasp_hessian
        return blocks

    def curvature(self, z: np.ndarray, node: int, regularization: float) -> float:
        """zᵀ(H + δI)z for stage steps z (M, 20), H the blocks of :meth:`hessian`."""
        stage = np.sum(np.matmul(self.stage_hessian, z[:, :, None])[:, :, 0] * z)
        grasp = z[node, :NXI] @ self.grasp_hessian @ z[node, :NXI]
        return float(stage + grasp + regularization * np.sum(z * z))

    def violations(self, slack_max: float) -> tuple[float, float]:
        """(‖c‖₁, max |c|): gaps and grasp rows outside ±ν_max."""
        return _violations(self.gaps, self.rows, slack_max)


def linearize(stages: PinnedStages, w, pin: Pinned, lam_gaps, lam_rows, hessian=None, first=None):
    """The :class:`Linearization` at w; with ``hessian`` (the stage blocks of an earlier
    one) only first derivatives are evaluated, and with ``first`` as well (F, l, ∇l, ∂F/∂z
    of w's stages with ``pin``'s parameters, as :attr:`PinnedStages.first_order` gives them)
    only the grasp rows."""
    n, m = pin.horizon, pin.active
    xi = w[pin.xi]
    vectors = pin.stage_vectors(w)
    if hessian is None:
        multipliers = np.zeros((n, NXI))
        multipliers[:m] = lam_gaps[:m]
        step, cost, grad, jac, hess = stages.derivatives(vectors, pin.params, multipliers)
        hessian = hess.reshape(n, NR, NR)[:m].copy()
        hessian[0, :NXI, :] = hessian[0, :, :NXI] = 0.0  # ξ̃_0 is fixed
    elif first is None:
        step, cost, grad, jac = stages.first_order(vectors, pin.params)
    else:
        step, cost, grad, jac = first  # the caller's own arrays: no copies needed
    own = np.asarray if first is not None else np.copy
    rows, grasp_jac, grasp_hess = stages.grasp(
        xi[pin.node], pin.params[pin.node], pin.kappa0, lam_rows
    )
    return Linearization(
        f=float(cost[:m].sum()),
        gaps=step.reshape(n, NXI)[:m] - xi[1:],
        rows=rows.copy(),
        grad=own(grad.reshape(n, NR)[:m]),
        jac=own(jac.reshape(n, NR, NXI)[:m]),
        grasp_jac=grasp_jac.reshape(NXI, N_GRASP_ROWS).copy(),
        grasp_hessian=grasp_hess.reshape(NXI, NXI).copy(),
        stage_hessian=hessian,
    )


def merit_terms(stages: PinnedStages, w, pin: Pinned, slack_max: float):
    """(f, ‖c‖₁, max |c|) at w: the objective and the constraint violation."""
    m = pin.active
    xi = w[pin.xi]
    step, cost = stages.values(pin.stage_vectors(w), pin.params)
    rows = stages.grasp(xi[pin.node], pin.params[pin.node], pin.kappa0, np.zeros(N_GRASP_ROWS))[0]
    gaps = step.reshape(pin.horizon, NXI)[:m] - xi[1:]
    return (float(cost[:m].sum()), *_violations(gaps, rows, slack_max))


def _violations(gaps, rows, slack_max: float) -> tuple[float, float]:
    excess = (np.abs(rows) - slack_max).clip(min=0.0)
    absolute = np.abs(gaps)
    return float(absolute.sum() + excess.sum()), float(max(absolute.max(initial=0.0), *excess))


def stage_steps(step: np.ndarray) -> np.ndarray:
    """(M, 20) [Δξ̃_k, Δu_k] per stage from a QP step (M, 20) [Δξ̃_{k+1}, Δu_k]."""
    stages = np.zeros_like(step)
    stages[1:, :NXI] = step[:-1, :NXI]
    stages[:, NXI:] = step[:, NXI:]
    return stages
