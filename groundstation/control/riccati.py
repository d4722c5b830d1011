"""The sampled-data Riccati recursion of :mod:`.lqr`, two ways: per tick in CasADi, or numpy.

:func:`solve_lqr <groundstation.control.lqr.solve_lqr>` needs, on every 2 ms tick of the
horizon (8250 of them on a 16.5 s plan), the Jacobians of eq. (6) at the interval's midpoint,
their zero-order-hold discretization with its cost matrix, and one step of the backward
Riccati recursion. :func:`tick_function` writes that chain for one tick as a single CasADi
expression graph, so that CasADi's ``mapaccum`` runs the whole recursion of a segment in one
call (compiled to C by :func:`groundstation.plan.compile.compiled`, about 9 s on the first
use on a machine, then loaded from the cache).

The arithmetic is the one of :func:`discretize` and :func:`numpy_route` (the reference
implementation, batched numpy and a Python loop over the ticks, kept for checking and as the
fallback):

* exp([A B; 0 0] δ/2) by its Taylor series, the terms T_k = T_{k−1} Z / k summed up to
  k = :data:`TAYLOR_TERMS`; the function also returns max|T_K| / max|Σ| so that the caller
  can check that the series had converged to :data:`TAYLOR_TOLERANCE` (the numpy route's
  stopping rule), and fall back otherwise;
* Φ(δ) = Φ(δ/2)², and the interval's cost by Simpson's rule;
* K_j = (R_d + B_dᵀPB_d)⁻¹(B_dᵀPA_d + N_dᵀ) and
  P_j = Q_d + A_dᵀPA_d − (A_dᵀPB_d + N_d)K_j.

Written by hand, and why:

* only the upper triangle of each symmetric product (HᵀWH, A_dᵀPA_d, the Riccati update) is
  formed: CasADi's ``mtimes`` forms both halves, which was a quarter of the instructions;
  P travels as its 136 upper-triangle entries (column by column), so it is symmetric by
  construction instead of by averaging with its transpose;
* the 4 × 4 solve is a Cholesky factorization with forward and back substitution written out
  (what LAPACK's ``dposv`` does in the numpy route): CasADi's symbolic ``solve`` would
  expand a QR factorization; the smallest pivot is returned, ≤ 0 meaning R_d + B_dᵀPB_d is
  not positive definite.
"""

import casadi as ca
import numpy as np
from scipy.linalg import expm, lapack

from groundstation.control.reference import ControlError
from groundstation.model.dynamics import N_INPUT, N_STATE, HookedQuadrotor

TAYLOR_TERMS = 7
"""Highest power of the Taylor series of exp(Z δ/2): on the rough-terrain plans at δ = 2 ms
the numpy route's stopping rule ends there too (|T_7| / max|Σ| ≈ 3e-18)."""
TAYLOR_TOLERANCE = 1e-16
"""The numpy route's stopping rule: the last term below this fraction of the sum's largest
entry."""

UPPER_ROWS, UPPER_COLUMNS = (
    np.array(index)
    for index in zip(*[(i, j) for j in range(N_STATE) for i in range(j + 1)], strict=True)
)
"""Row and column of each of the 136 packed upper-triangle entries of P (column by column)."""
PACKED = N_STATE * (N_STATE + 1) // 2
"""Entries of a packed symmetric 16 × 16 matrix."""
_UNPACK = np.empty((N_STATE, N_STATE), dtype=np.int64)
_UNPACK[UPPER_ROWS, UPPER_COLUMNS] = np.arange(PACKED)
_UNPACK[UPPER_COLUMNS, UPPER_ROWS] = np.arange(PACKED)


def pack(matrices: np.ndarray) -> np.ndarray:
    """Upper triangles (…, 136) of symmetric matrices (…, 16, 16)."""
    return matrices[..., UPPER_ROWS, UPPER_COLUMNS]


def unpack(packed: np.ndarray) -> np.ndarray:
    """Symmetric matrices (…, 16, 16) from packed upper triangles (…, 136)."""
    return packed[..., _UNPACK]


def _symmetric(entries: list, size: int) -> ca.SX:
    """The symmetric SX matrix whose upper triangle, column by column, is ``entries``."""
    matrix = ca.SX(size, size)
    k = 0
    for j in range(size):
        for i in range(j + 1):
            matrix[i, j] = entries[k]
            matrix[j, i] = entries[k]
            k += 1
    return matrix


def _upper_products(left: ca.SX, right: ca.SX) -> list:
    """Entries (i ≤ j) of leftᵀ right, column by column (both operands n columns wide)."""
    columns_left = [left[:, i] for i in range(left.size2())]
    columns_right = [right[:, j] for j in range(right.size2())]
    return [
        ca.mtimes(columns_left[i].T, columns_right[j])
        for j in range(right.size2())
        for i in range(j + 1)
    ]


def _exp_half_step(z: ca.SX) -> tuple[ca.SX, ca.SX]:
    """exp(z) by its Taylor series to the power :data:`TAYLOR_TERMS`, and max|T_K| / max|Σ|."""
    total = ca.SX.eye(z.size1()) + z
    term = z
    for k in range(2, TAYLOR_TERMS + 1):
        term = ca.mtimes(term, z) / k
        total = total + term
    largest = ca.mmax(ca.fabs(total))
    return total, ca.mmax(ca.fabs(term)) / largest


def _cholesky_solve(s: ca.SX, rhs: ca.SX) -> tuple[ca.SX, ca.SX]:
    """s⁻¹ rhs for a symmetric positive definite ``s`` (n × n, upper triangle read), and the
    smallest pivot of its Cholesky factorization s = L Lᵀ (≤ 0: not positive definite)."""
    n = s.size1()
    lower = [[None] * n for _ in range(n)]
    pivots = []
    for j in range(n):
        pivot = s[j, j] - sum((lower[j][k] ** 2 for k in range(j)), ca.SX(0))
        pivots.append(pivot)
        lower[j][j] = ca.sqrt(pivot)
        for i in range(j + 1, n):
            inner = sum((lower[i][k] * lower[j][k] for k in range(j)), ca.SX(0))
            lower[i][j] = (s[j, i] - inner) / lower[j][j]
    forward = [None] * n
    for i in range(n):
        inner = sum((lower[i][k] * forward[k] for k in range(i)), ca.SX.zeros(1, rhs.size2()))
        forward[i] = (rhs[i, :] - inner) / lower[i][i]
    solution = [None] * n
    for i in reversed(range(n)):
        inner = sum(
            (lower[k][i] * solution[k] for k in range(i + 1, n)), ca.SX.zeros(1, rhs.size2())
        )
        solution[i] = (forward[i] - inner) / lower[i][i]
    return ca.vertcat(*solution), ca.mmin(ca.vertcat(*pivots))


def tick_function(model: HookedQuadrotor) -> ca.Function:
    """The LQR's work on one controller tick, backwards in time (module docstring).

    Inputs: ``P_next`` (136,) packed P_{j+1}; ``xi`` (16,), ``u`` (4,) the reference at the
    interval's midpoint; ``m_L`` [kg]; ``step`` δ [s]; ``q`` (16,), ``r`` (4,) the diagonals
    of 𝒲_Q and 𝒲_R. Outputs: ``P`` (136,) packed P_j; ``K`` (64,) K_j column by column
    (K[i, j] at i + 4 j); ``check`` (2,) the smallest Cholesky pivot and max|T_K| / max|Σ|.
    """
    size = N_STATE + N_INPUT
    p_next = ca.SX.sym("P", PACKED)
    xi = ca.SX.sym("xi", N_STATE)
    u = ca.SX.sym("u", N_INPUT)
    load_mass = ca.SX.sym("m_L")
    step = ca.SX.sym("step")
    q = ca.SX.sym("q", N_STATE)
    r = ca.SX.sym("r", N_INPUT)
    f = model.drone_dynamics(xi, u, load_mass)
    z = ca.vertcat(ca.horzcat(ca.jacobian(f, xi), ca.jacobian(f, u)), ca.SX(N_INPUT, size))
    half, convergence = _exp_half_step(z * (step / 2))
    full = ca.mtimes(half, half)
    weight = ca.vertcat(q, r)
    weighted_half = ca.mtimes(ca.diag(weight), half)
    weighted_full = ca.mtimes(ca.diag(weight), full)
    simpson = [
        4 * h + f
        for h, f in zip(
            _upper_products(half, weighted_half),
            _upper_products(full, weighted_full),
            strict=True,
        )
    ]
    cost = _symmetric(simpson, size) + ca.diag(weight)
    cost = cost * (step / 6)
    a_d, b_d = full[:N_STATE, :N_STATE], full[:N_STATE, N_STATE:]
    q_d, n_d, r_d = cost[:N_STATE, :N_STATE], cost[:N_STATE, N_STATE:], cost[N_STATE:, N_STATE:]
    p = _symmetric([p_next[k] for k in range(PACKED)], N_STATE)
    pb = ca.mtimes(p, b_d)
    coupling = ca.mtimes(pb.T, a_d) + n_d.T  # B_dᵀ P A_d + N_dᵀ, (4, 16)
    gain, pivot = _cholesky_solve(r_d + ca.mtimes(b_d.T, pb), coupling)
    pa = ca.mtimes(p, a_d)
    quadratic = _upper_products(a_d, pa)
    correction = _upper_products(coupling, gain)
    p_new = ca.vertcat(
        *[
            q_d[i, j] + quadratic[k] - correction[k]
            for k, (i, j) in enumerate(zip(UPPER_ROWS, UPPER_COLUMNS, strict=True))
        ]
    )
    return ca.Function(
        "lqr_tick",
        [p_next, xi, u, load_mass, step, q, r],
        [p_new, ca.vec(gain), ca.vertcat(pivot, convergence)],
        ["P_next", "xi", "u", "m_L", "step", "q", "r"],
        ["P", "K", "check"],
    )


PREPARED_CHUNKS = 11
"""A :class:`TickRecursion` builds chunks of 1, 2, 4 … 1024 ticks (building one costs time in
proportion to its ticks: all eleven ~0.05 s, up to 8192 ~0.6 s) and runs a segment as
1024-tick chunks and the binary expansion of the rest."""


class TickRecursion:
    """The backward recursion over the ticks of one segment by ``mapaccum`` of
    :func:`tick_function`, for any tick count.

    A ``mapaccum`` of N steps costs milliseconds to build and the count changes with every
    replan, so a count is run as a chain of power-of-two chunks (:data:`PREPARED_CHUNKS`),
    built once and kept. Each chunk reads and writes numpy arrays in place through
    ``Function.buffer`` (as :class:`groundstation.plan.pinned.InPlace` does): converting the
    outputs through ``DM`` cost more than the recursion.

    Parameters
    ----------
    function
        :func:`tick_function`, compiled or not.
    prepared
        Chunks of 1, 2, 4 … 2^(prepared − 1) ticks are built now, so that no solve pays for
        building one.
    """

    def __init__(self, function: ca.Function, prepared: int = PREPARED_CHUNKS) -> None:
        self.function = function
        self._chunks: dict[int, tuple] = {}
        for bit in range(prepared):
            self._chunk(1 << bit)

    def _chunk(self, count: int) -> tuple:
        """(function, buffer, trigger) of the ``mapaccum`` of ``count`` ticks."""
        if count not in self._chunks:
            function = self.function.mapaccum(count)
            self._chunks[count] = (function, *function.buffer())
        return self._chunks[count]

    def run(
        self,
        p_end: np.ndarray,
        states: np.ndarray,
        inputs: np.ndarray,
        load_mass: float,
        step: float,
        state_weights: np.ndarray,
        input_weights: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """P and K on every interval of a segment, from its end backwards.

        Parameters
        ----------
        p_end
            P at the segment's end, packed (136,).
        states, inputs
            ξ*, u* at the intervals' midpoints, (n, 16) and (n, 4), in time order.
        load_mass
            m_L over the segment [kg].
        step
            δ [s].
        state_weights, input_weights
            Diagonals of 𝒲_Q (16,) and 𝒲_R (4,).

        Returns
        -------
        P_j packed (n, 136) and K_j (n, 4, 16) in time order, and the checks (n, 2): the
        smallest Cholesky pivot and the Taylor series' last-term ratio of each interval.
        """
        count = states.shape[0]
        # Column-major (16, n) nonzeros of CasADi are the rows of a C-ordered (n, 16) array.
        arguments = [
            np.ascontiguousarray(states[::-1], dtype=float),
            np.ascontiguousarray(inputs[::-1], dtype=float),
            np.full(count, float(load_mass)),
            np.full(count, float(step)),
            np.tile(np.asarray(state_weights, dtype=float), (count, 1)),
            np.tile(np.asarray(input_weights, dtype=float), (count, 1)),
        ]
        results = [np.empty((count, PACKED)), np.empty((count, 64)), np.empty((count, 2))]
        largest = 1 << (PREPARED_CHUNKS - 1)
        whole, rest = divmod(count, largest)
        bits = reversed(range(PREPARED_CHUNKS - 1))
        chunks = [largest] * whole + [1 << b for b in bits if rest & (1 << b)]
        p, done = np.array(p_end, dtype=float), 0
        for chunk in chunks:
            rows = slice(done, done + chunk)
            _, buffer, trigger = self._chunk(chunk)
            for i, array in enumerate([p, *(a[rows] for a in arguments)]):
                buffer.set_arg(i, memoryview(array.reshape(-1)))
            for i, array in enumerate(results):
                buffer.set_res(i, memoryview(array[rows].reshape(-1)))
            trigger()
            p = results[0][done + chunk - 1].copy()
            done += chunk
        packed, gains, checks = (r[::-1] for r in results)
        return packed, gains.reshape(count, N_STATE, N_INPUT).transpose(0, 2, 1), checks


# -- the numpy route ---------------------------------------------------------------------


def _expm_batch(z: np.ndarray) -> np.ndarray:
    """exp(Z) of a stack of small matrices (…, n, n) by its Taylor series.

    For the ZOH blocks here the series converges fast (‖A δ‖ is a few hundredths); if it has
    not converged to 1e-16 after 30 terms, scipy's scaling-and-squaring is used instead.
    """
    total = np.broadcast_to(np.eye(z.shape[-1]), z.shape) + z
    term = z
    for k in range(2, 31):
        term = term @ z / k
        total = total + term
        if np.abs(term).max() <= TAYLOR_TOLERANCE * np.abs(total).max():
            return total
    return expm(z)


def discretize(
    a: np.ndarray, b: np.ndarray, weights, step: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sampled-data problem of intervals of ``step`` seconds, batched over the first axis.

    Parameters
    ----------
    a, b
        A (n, 16, 16) and B (n, 16, 4) of the continuous system, frozen over each interval.
    weights
        An :class:`~groundstation.control.lqr.LqrWeights`: 𝒲_Q and 𝒲_R (per second).
    step
        Interval length δ [s], the input held over it.

    Returns
    -------
    A_d (n, 16, 16), B_d (n, 16, 4) by zero-order hold, and the interval's cost matrix
    [Q_d N_d; N_dᵀ R_d] (n, 20, 20) = ∫₀^δ Φ(s)ᵀ diag(𝒲_Q, 𝒲_R) Φ(s) ds by Simpson's rule with
    Φ(δ/2) from the series and Φ(δ) = Φ(δ/2)².
    """
    count = a.shape[0]
    size = N_STATE + N_INPUT
    augmented = np.zeros((count, size, size))
    augmented[:, :N_STATE, :N_STATE] = a
    augmented[:, :N_STATE, N_STATE:] = b
    half = _expm_batch(augmented * (step / 2))
    full = half @ half
    weight = np.zeros((size, size))
    weight[:N_STATE, :N_STATE] = weights.Q
    weight[N_STATE:, N_STATE:] = weights.R
    tr = np.swapaxes
    cost = step / 6 * (weight + 4 * tr(half, 1, 2) @ weight @ half + tr(full, 1, 2) @ weight @ full)
    cost = 0.5 * (cost + tr(cost, 1, 2))
    return full[:, :N_STATE, :N_STATE], full[:, :N_STATE, N_STATE:], cost


def numpy_route(
    reference, linearization, weights, grids: list
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(K_j (n + 1, 4, 16), packed P_j (n + 1, 136)) per segment, by batched numpy and a
    Python loop over the ticks: the reference implementation (module docstring).

    Parameters
    ----------
    reference
        The :class:`~groundstation.control.reference.Reference`.
    linearization
        Its :class:`~groundstation.control.lqr.Linearization`.
    weights
        :class:`~groundstation.control.lqr.LqrWeights`.
    grids
        The tick times of each segment [s], from t_s to t_{s+1} inclusive.
    """
    models = []
    for s, grid in enumerate(grids):
        a, b = linearization.along_many(reference, 0.5 * (grid[:-1] + grid[1:]), s)
        models.append(discretize(a, b, weights, float(grid[1] - grid[0])))
    p = weights.F
    segments: list[tuple[np.ndarray, np.ndarray]] = []
    for a_d, b_d, cost in reversed(models):
        q_d, n_d = cost[:, :N_STATE, :N_STATE], cost[:, :N_STATE, N_STATE:]
        r_d = cost[:, N_STATE:, N_STATE:]
        intervals = a_d.shape[0]
        k_s = np.empty((intervals + 1, N_INPUT, N_STATE))
        p_s = np.empty((intervals + 1, N_STATE, N_STATE))
        p_s[intervals] = p
        for j in reversed(range(intervals)):
            a, b = a_d[j], b_d[j]
            pb = p @ b
            coupling = pb.T @ a + n_d[j].T  # B_dᵀ P A_d + N_dᵀ, (4, 16)
            _, k_s[j], info = lapack.dposv(r_d[j] + b.T @ pb, coupling)
            if info != 0:
                raise ControlError(f"R_d + B_dᵀ P B_d is not positive definite (LAPACK {info})")
            p = q_d[j] + a.T @ (p @ a) - coupling.T @ k_s[j]
            p = 0.5 * (p + p.T)
            p_s[j] = p
        k_s[intervals] = k_s[intervals - 1]
        segments.insert(0, (k_s, pack(p_s)))
    return segments
