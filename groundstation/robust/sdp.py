"""The paper's route: the dissipation inequality as gridded LMIs, one SDP (Sec. V-C).

P(t) is piecewise linear between N grid points t_0 < … < t_{N−1} = T, so on segment k its
derivative is (P_{k+1} − P_k)/h_k; the LMI of :mod:`.iqc` is imposed at both ends of every
segment (2 (N − 1) LMIs), with P(T) ⪰ C_eᵀC_e, the initial set by the S-procedure and all
multipliers of eq. (20) free (X_i ⪰ 0, Y_i skew). The optimum of γ_0 + γ_d is ρ*².

This certifies the inequality at the grid points only; between them it may fail, so ρ*
from a coarse grid can lie below the true bound. :func:`~.riccati.riccati_radius` with the
SDP's multiplier checks it on the whole interval (as LTVTools' ``tvwcgain`` does).
Solved with Clarabel through cvxpy (no licence-bound solver). Sizes: n_x = n + 2 n_q states,
LMIs of n_x + n_q + 1. Measured on flight_1 with the paper's LFT (friction of the paper,
n_q = 8, no reference forcing: 32 states, LMIs of 41): cvxpy compiles in under a second and
Clarabel takes the rest, about 1 s per interior-point iteration already at N = 3 (98 s, 86
iterations) and 338 s at N = 5, and N = 10 had not finished after 19 minutes (the dense
blocks of the PSD cones couple through the P_k); SCS did N = 5 in 59 s but only to its
tolerance (X_i ⪰ 0 to 1e-9 failed: the multiplier is projected, see :func:`_psd_part`).
The default LFT (n_q = 14, 45 states, LMIs of 60) did not finish N = 10 in 25 minutes.
Coarse grids are loose as well: P piecewise linear on N − 1 pieces is a small family (N = 3:
7.1 cm, N = 5: 3.5 cm on that case, against 0.89 cm for the time-weighted Riccati route),
and the N = 5 multiplier checked by the Riccati equation gives 8.4 cm.
"""

import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from groundstation.robust.iqc import AnalysisError, ExtendedSystem, Multiplier


@dataclass(frozen=True)
class SdpResult:
    """The gridded SDP's bound and multiplier."""

    radius: float
    """ρ* [m] (certified at the grid points only)."""
    initial_term: float
    """γ_0 [output unit²]."""
    disturbance_term: float
    """γ_d [output unit²]."""
    multiplier: Multiplier | None
    """The optimal M (None without uncertain channels)."""
    status: str
    """cvxpy's status string."""
    points: int
    """N, the grid points."""
    solve_time: float
    """Wall time of building and solving [s]."""


def _psd_part(x: np.ndarray) -> np.ndarray:
    """The nearest PSD matrix to sym(x): a first-order solver (SCS) leaves X_i ⪰ 0 only to
    its tolerance, and the Riccati check needs a valid multiplier (it certifies any)."""
    values, vectors = np.linalg.eigh(0.5 * (x + x.T))
    return (vectors * np.maximum(values, 0.0)) @ vectors.T


def _multiplier_variables(sizes: tuple[int, ...]):
    scalings = [cp.Variable((2 * n, 2 * n), symmetric=True) for n in sizes]
    frees = [cp.Variable((2 * n, 2 * n)) for n in sizes]
    skews = [w - w.T for w in frees]
    return scalings, skews


def _block_diagonal(blocks: list, size: int):
    if not blocks:
        return np.zeros((0, 0))
    rows, at = [], 0
    for b in blocks:
        n = b.shape[0]
        rows.append([np.zeros((n, at)), b, np.zeros((n, size - at - n))])
        at += n
    return cp.bmat([[c for c in row if c.shape[1] > 0] for row in rows])


def sdp_radius(
    system: ExtendedSystem,
    ellipsoid: np.ndarray,
    reference_forcing: bool,
    points: int = 50,
    output_scale: float = 100.0,
    solver: str = "CLARABEL",
) -> SdpResult:
    """ρ* from the gridded LMIs with N = ``points`` (module docstring).

    Parameters
    ----------
    system
        The extended system (disturbance scaled by β, output by ``output_scale``).
    ellipsoid
        A_0 (16, 16) of the initial set [1 / state unit²].
    reference_forcing
        Whether the plant carries θ ≡ 1 (see :mod:`.lft`).
    points
        N ≥ 2 grid points, uniform on [t_0, T].
    output_scale
        The output unit per metre that ``system`` was built with.
    solver
        A cvxpy solver name ("CLARABEL" or "SCS").

    Raises
    ------
    AnalysisError
        If the SDP is not solved to optimality.
    """
    if points < 2:
        raise AnalysisError(f"points: need N ≥ 2, got {points}")
    started = time.perf_counter()
    nx, nq = system.state_size, system.channel_count
    nw = nq + 1
    n0 = ellipsoid.shape[0] + (1 if reference_forcing else 0)
    grid = np.linspace(system.times[0], system.times[-1], points)
    storages = [cp.Variable((nx, nx), symmetric=True) for _ in grid]
    scalings, skews = _multiplier_variables(system.channel_sizes)
    disturbance = cp.Variable(nonneg=True)
    initial = cp.Variable()
    constraints = [x >> 0 for x in scalings]
    if nq:
        x_all = _block_diagonal(scalings, 2 * nq)
        y_all = _block_diagonal(skews, 2 * nq)
        m = cp.bmat([[x_all, y_all], [y_all.T, -x_all]])
    d_z = system.filter_feedthrough
    selector = np.zeros((nw, nw))
    selector[-1, -1] = 1.0
    for k in range(points - 1):
        rate = (storages[k + 1] - storages[k]) / (grid[k + 1] - grid[k])
        for j, t in ((k, grid[k]), (k + 1, grid[k + 1])):
            a, b, c_z = system.sample(float(t))
            p = storages[j]
            upper = rate + a.T @ p + p @ a
            cross = p @ b
            corner = -disturbance * selector
            if nq:
                upper = upper + c_z.T @ m @ c_z
                cross = cross + c_z.T @ m @ d_z
                corner = corner + d_z.T @ m @ d_z
            lmi = cp.bmat([[upper, cross], [cross.T, corner]])
            constraints.append(0.5 * (lmi + lmi.T) << 0)
    constraints.append(storages[-1] - system.terminal >> 0)
    start = storages[0][:n0, :n0]
    if reference_forcing:
        tau = cp.Variable(nonneg=True)
        m0 = ellipsoid.shape[0]
        bound = cp.bmat(
            [
                [tau * ellipsoid, np.zeros((m0, 1))],
                [np.zeros((1, m0)), cp.reshape(initial - tau, (1, 1), order="C")],
            ]
        )
    else:
        bound = initial * ellipsoid
    constraints.append(0.5 * ((bound - start) + (bound - start).T) >> 0)
    problem = cp.Problem(cp.Minimize(initial + disturbance), constraints)
    problem.solve(solver=solver)
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise AnalysisError(f"the gridded SDP was not solved: {problem.status}")
    multiplier = None
    if nq:
        multiplier = Multiplier(
            system.pole,
            tuple(_psd_part(x.value) for x in scalings),
            tuple(0.5 * (y.value - y.value.T) for y in skews),
        )
    gamma_0, gamma_d = float(initial.value), float(disturbance.value)
    return SdpResult(
        radius=float(np.sqrt(max(gamma_0 + gamma_d, 0.0))) / output_scale,
        initial_term=gamma_0,
        disturbance_term=gamma_d,
        multiplier=multiplier,
        status=problem.status,
        points=points,
        solve_time=time.perf_counter() - started,
    )
