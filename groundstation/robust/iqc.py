"""IQC multipliers for constant real parameters and the extended system (paper Sec. V-B).

For each channel i the filter is Ψ^i = diag(ψ, ψ) ⊗ I_{n_i}, ψ = [1, 1/(s + λ)]ᵀ, acting on
p_i and on q_i with zero initial state, and the multiplier is

    M^i = [[X_i, Y_i], [Y_iᵀ, −X_i]],   X_i = X_iᵀ ⪰ 0,  Y_i = −Y_iᵀ   (2 n_i × 2 n_i, eq. 20).

With q_i = δ_i p_i and |δ_i| ≤ 1 constant, z^q_i = δ_i z^p_i, so at every instant
z_iᵀ M^i z_i = (1 − δ_i²) z^pᵀ X_i z^p ≥ 0: a hard IQC (eq. 19) on any horizon. Because this
holds pointwise in time, it holds as well for w(t) M with any weight w(t) > 0 (the paper's
IQC allows a time-varying M(t), eq. 19; its parametrization, eq. 20, takes M constant). The
Riccati route uses such a weight: log w piecewise linear on a few knots
(:meth:`Multiplier.time_weight`), which lets the multiplier charge little for the large
early transient of the initial error and more near the grasp.

The extended system (Seiler et al. 2019, Fig. 1 right) has the state
x = [x_G, x_ψp, x_ψq] (the filter states of p and q, channel by channel), the input
w = [q, d] and the filter output z = [z^p_1 … z^p_k, z^q_1 … z^q_k] with
z^p_i = [p_i, ψp_i], z^q_i = [q_i, ψq_i]:

    ẋ = A(t) x + B(t) w,   z = C_z(t) x + D_z w,   e(T) = C_e x(T).

A storage xᵀP(t)x with the dissipation inequality (Sec. V-C)

    [[Ṗ + AᵀP + PA + C_zᵀMC_z, PB + C_zᵀMD_z], [·, D_zᵀMD_z − diag(0, γ_d I)]] ⪯ 0,

P(T) ⪰ C_eᵀC_e and sup over the initial set of x_0ᵀP(0)x_0 ≤ γ_0 gives
‖e(T)‖² ≤ γ_0 + γ_d ‖d‖².
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from groundstation.errors import HookgraspError, ShapeError
from groundstation.robust.lft import UncertainClosedLoop


class AnalysisError(HookgraspError, ValueError):
    """Inputs of the robustness analysis are inconsistent (sizes, signs, a multiplier)."""


@dataclass(frozen=True)
class Multiplier:
    """The multiplier M = diag(M^1, …, M^k) of eq. (20) with the filter pole λ."""

    pole: float
    """λ > 0 of ψ = [1, 1/(s + λ)]ᵀ [1/s]."""
    scalings: tuple[np.ndarray, ...] = field(repr=False)
    """X_i (2 n_i, 2 n_i), symmetric ⪰ 0, in the order [p_i, ψ p_i]."""
    skews: tuple[np.ndarray, ...] = field(repr=False)
    """Y_i (2 n_i, 2 n_i), skew-symmetric."""
    weight_times: np.ndarray | None = field(default=None, repr=False)
    """Knots t_k [s] of the time weight w(t) (None: w ≡ 1), increasing."""
    weight_logs: np.ndarray | None = field(default=None, repr=False)
    """log w(t_k) at the knots; log w is linear between knots and constant outside."""

    def __post_init__(self) -> None:
        if not self.pole > 0:
            raise AnalysisError(f"pole: λ must be > 0 1/s, got {self.pole}")
        if (self.weight_times is None) != (self.weight_logs is None):
            raise AnalysisError("weight_times and weight_logs: give both or neither")
        if self.weight_times is not None:
            knots, logs = np.asarray(self.weight_times), np.asarray(self.weight_logs)
            if knots.ndim != 1 or knots.shape != logs.shape or knots.size < 1:
                raise ShapeError("weight_times and weight_logs must be 1-D of one length")
            if np.any(np.diff(knots) <= 0) or not np.all(np.isfinite(logs)):
                raise AnalysisError("weight knots must increase and the logs be finite")
        if len(self.scalings) != len(self.skews):
            raise AnalysisError("scalings and skews: need one of each per channel")
        for i, (x, y) in enumerate(zip(self.scalings, self.skews, strict=True)):
            if x.ndim != 2 or x.shape[0] != x.shape[1] or x.shape[0] % 2 or y.shape != x.shape:
                raise ShapeError(f"channel {i}: X and Y must be (2n, 2n), got {x.shape}, {y.shape}")
            scale = max(1.0, float(np.abs(x).max()))
            if np.abs(x - x.T).max() > 1e-9 * scale or np.abs(y + y.T).max() > 1e-9 * scale:
                raise AnalysisError(f"channel {i}: X must be symmetric and Y skew-symmetric")
            if np.linalg.eigvalsh(x).min() < -1e-9 * scale:
                raise AnalysisError(f"channel {i}: X must be positive semidefinite")

    @property
    def channel_sizes(self) -> tuple[int, ...]:
        return tuple(x.shape[0] // 2 for x in self.scalings)

    def time_weight(self, t) -> np.ndarray:
        """w(t) > 0 of the multiplier w(t) M at times ``t`` [s] (ones without a weight)."""
        t = np.asarray(t, dtype=float)
        if self.weight_times is None:
            return np.ones_like(t)
        return np.exp(np.interp(t, self.weight_times, self.weight_logs))

    @classmethod
    def diagonal(
        cls,
        pole: float,
        channel_sizes: tuple[int, ...],
        direct: np.ndarray,
        filtered: np.ndarray | None = None,
        cross: np.ndarray | None = None,
    ) -> "Multiplier":
        """X_i = diag(direct_i I, filtered_i I), Y_i = cross_i [[0, I], [−I, 0]] per channel."""
        k = len(channel_sizes)
        filtered = np.zeros(k) if filtered is None else np.asarray(filtered, dtype=float)
        cross = np.zeros(k) if cross is None else np.asarray(cross, dtype=float)
        scalings, skews = [], []
        for n, a, f, c in zip(
            channel_sizes, np.asarray(direct, float), filtered, cross, strict=True
        ):
            eye, zero = np.eye(n), np.zeros((n, n))
            scalings.append(np.block([[a * eye, zero], [zero, f * eye]]))
            skews.append(np.block([[zero, c * eye], [-c * eye, zero]]))
        return cls(pole, tuple(scalings), tuple(skews))

    def regularized(self, relative: float = 1e-6) -> "Multiplier":
        """The same multiplier with relative·max|X_i| added to the diagonal of each X_i, so
        that its direct blocks are positive definite (R ≻ 0 in the Riccati route); still a
        valid multiplier, since X_i only grows in the PSD order."""
        scale = max((float(np.abs(x).max()) for x in self.scalings), default=0.0)
        bump = relative * max(scale, 1e-300)
        return Multiplier(
            self.pole,
            tuple(x + bump * np.eye(x.shape[0]) for x in self.scalings),
            self.skews,
            self.weight_times,
            self.weight_logs,
        )

    def matrix(self) -> np.ndarray:
        """M (4 n_q, 4 n_q) in the order of z = [z^p_1 … z^p_k, z^q_1 … z^q_k]."""
        x = _block_diagonal(self.scalings)
        y = _block_diagonal(self.skews)
        return np.block([[x, y], [y.T, -x]])


def _block_diagonal(blocks) -> np.ndarray:
    size = sum(b.shape[0] for b in blocks)
    out = np.zeros((size, size))
    at = 0
    for b in blocks:
        out[at : at + b.shape[0], at : at + b.shape[0]] = b
        at += b.shape[0]
    return out


@dataclass(frozen=True)
class ExtendedSystem:
    """The interconnection of G_Δ with the filter Ψ, sampled on the plant's grid.

    The disturbance column is scaled by β and the output by ``output_scale``, so that with
    ‖d̂‖₂ ≤ 1 the bound reads ‖e(T)‖² [output unit²] ≤ γ_0 + γ_d.
    """

    times: np.ndarray = field(repr=False)
    """Grid (T,) [s]."""
    state_matrix: np.ndarray = field(repr=False)
    """A(t) (T, n_x, n_x)."""
    input_matrix: np.ndarray = field(repr=False)
    """B(t) (T, n_x, n_q + 1), inputs [q, d̂]."""
    filter_output: np.ndarray = field(repr=False)
    """C_z(t) (T, 4 n_q, n_x)."""
    filter_feedthrough: np.ndarray = field(repr=False)
    """D_z (4 n_q, n_q + 1)."""
    terminal: np.ndarray = field(repr=False)
    """C_eᵀC_e on x (n_x, n_x), in output unit² per state unit²."""
    plant_size: int
    """n of x_G; the first n entries of x."""
    channel_sizes: tuple[int, ...]
    pole: float
    """λ of the filter [1/s]."""

    @property
    def state_size(self) -> int:
        return self.state_matrix.shape[1]

    @property
    def channel_count(self) -> int:
        return int(sum(self.channel_sizes))

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A(t), B(t), C_z(t), linear between grid samples."""
        grid = self.times
        t = min(max(float(t), grid[0]), grid[-1])
        i = min(int(np.searchsorted(grid, t, side="right")) - 1, grid.size - 2)
        w = (t - grid[i]) / (grid[i + 1] - grid[i])
        return tuple(
            (1 - w) * m[i] + w * m[i + 1]
            for m in (self.state_matrix, self.input_matrix, self.filter_output)
        )


def extended_system(
    plant: UncertainClosedLoop,
    pole: float,
    disturbance_bound: float,
    output_scale: float = 100.0,
) -> ExtendedSystem:
    """Build the extended system of ``plant`` with the filter ψ = [1, 1/(s + λ)]ᵀ.

    Parameters
    ----------
    plant
        G_Δ of eq. (18).
    pole
        λ [1/s].
    disturbance_bound
        β, the L2 bound of the thrust disturbance [N √s]; the d column is scaled by it.
    output_scale
        Unit of e used inside the analysis per metre (100: centimetres, which keeps the
        numbers of the storage near one, as numerics.md advises).
    """
    if not pole > 0 or not disturbance_bound > 0 or not output_scale > 0:
        raise AnalysisError(
            f"pole, disturbance_bound, output_scale: must be > 0, got {pole}, "
            f"{disturbance_bound}, {output_scale}"
        )
    n, nq, count = plant.state_size, plant.channel_count, plant.times.size
    nx = n + 2 * nq
    a = np.zeros((count, nx, nx))
    a[:, :n, :n] = plant.state_matrix
    a[:, n : n + nq, :n] = plant.uncertainty_output
    a[:, n:, n:] -= pole * np.eye(2 * nq)
    b = np.zeros((count, nx, nq + 1))
    b[:, :n, :nq] = plant.uncertainty_input
    b[:, :n, nq:] = disturbance_bound * plant.disturbance_input
    b[:, n + nq :, :nq] = np.eye(nq)
    c_z = np.zeros((count, 4 * nq, nx))
    d_z = np.zeros((4 * nq, nq + 1))
    p_row, at = 0, 0
    for size in plant.channel_sizes:
        block = slice(at, at + size)
        c_z[:, p_row : p_row + size, :n] = plant.uncertainty_output[:, block]
        c_z[:, p_row + size : p_row + 2 * size, n + at : n + at + size] = np.eye(size)
        q_row = 2 * nq + p_row
        d_z[q_row : q_row + size, at : at + size] = np.eye(size)
        c_z[:, q_row + size : q_row + 2 * size, n + nq + at : n + nq + at + size] = np.eye(size)
        p_row += 2 * size
        at += size
    c_e = np.zeros((plant.error_output.shape[0], nx))
    c_e[:, :n] = output_scale * plant.error_output
    return ExtendedSystem(
        times=plant.times,
        state_matrix=a,
        input_matrix=b,
        filter_output=c_z,
        filter_feedthrough=d_z,
        terminal=c_e.T @ c_e,
        plant_size=n,
        channel_sizes=plant.channel_sizes,
        pole=float(pole),
    )


def initial_set_bound(
    storage: np.ndarray, ellipsoid: np.ndarray, reference_forcing: bool
) -> tuple[float, np.ndarray]:
    """sup x_0ᵀ P x_0 over η_0ᵀ A_0 η_0 ≤ 1 (and θ = 1 with the reference forcing), and η_0.

    The filter states start at zero, so only the plant block of P (``storage``, n × n)
    matters. Without θ this is λ_max(A_0^{-1/2} P A_0^{-1/2}); with θ it is the trust-region
    problem max_{|y| ≤ 1} yᵀHy + 2gᵀy + c (y = A_0^{1/2} η_0), evaluated through its S-lemma
    dual min_{τ ≥ max(λ_max(H), 0)} τ + c + gᵀ(τI − H)⁻¹g, which is exact (one constraint)
    and an upper bound at any τ, so an inexact 1-D search errs on the safe side.

    Returns
    -------
    The bound [unit of P] and a maximizing (or, in the degenerate case, near-maximizing)
    initial error η_0 (16,) on the ellipsoid's boundary.
    """
    m = ellipsoid.shape[0]
    values, vectors = np.linalg.eigh(ellipsoid)
    if values.min() <= 0:
        raise AnalysisError("initial ellipsoid: A_0 must be positive definite")
    root_inverse = vectors @ np.diag(values**-0.5) @ vectors.T
    h = root_inverse @ storage[:m, :m] @ root_inverse
    h = 0.5 * (h + h.T)
    lam, basis = np.linalg.eigh(h)
    top = root_inverse @ basis[:, -1]
    if not reference_forcing:
        return float(max(lam[-1], 0.0)), top
    g = basis.T @ (root_inverse @ storage[:m, m])
    c = float(storage[m, m])
    low = max(lam[-1], 0.0)
    width = float(np.linalg.norm(g))
    if width == 0.0:
        return low + c, top

    def dual(tau: float) -> float:
        return tau + c + float(np.sum(g**2 / (tau - lam)))

    lo = low + 1e-12 * max(1.0, abs(low))
    found = minimize_scalar(
        dual,
        bounds=(lo, low + width + 1e-12),
        method="bounded",
        options={"xatol": 1e-10 * max(1.0, width)},
    )
    tau = float(found.x) if found.fun <= dual(low + width) else low + width
    y = basis @ (g / (tau - lam))
    norm = float(np.linalg.norm(y))
    if norm < 1.0 - 1e-6:  # the hard case: complete y along the top eigenvector
        y = y + np.sqrt(1.0 - norm**2) * basis[:, -1] * (1.0 if g[-1] >= 0 else -1.0)
    elif norm > 0:
        y = y / max(norm, 1.0)
    return float(dual(tau)), root_inverse @ y
