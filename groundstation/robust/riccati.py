"""The Riccati route to the robust L2-to-Euclidean bound (Seiler et al. 2019, Sec. 4).

For a fixed multiplier w(t) M (see :mod:`.iqc`; w ≡ 1 is the paper's constant M) and a
disturbance weight γ_d the least storage that satisfies the dissipation inequality of
:mod:`.iqc` on the whole interval (not only at grid points) solves the indefinite Riccati
differential equation, backwards from P(T) = C_eᵀC_e:

    −Ṗ = AᵀP + PA + Q + (PB + S) R⁻¹ (PB + S)ᵀ,
    Q = w C_zᵀMC_z,  S = w C_zᵀMD_z,  R = diag(0, γ_d I) − w D_zᵀMD_z ≻ 0.

γ_d is feasible iff P stays finite on [t_0, T]; then ‖e(T)‖² ≤ γ_0(P(t_0)) + γ_d ‖d̂‖².
:func:`riccati_radius` takes γ_d for a given M, or M and γ_d both, from the search of
:mod:`.search` on the fast sweep of :mod:`.sweep`; whatever it finds, the returned ρ* is
certified by one adaptive RK45 integration at ``rtol`` (:func:`integrate_storage`): any
(M, w, γ_d) with a finite P gives a valid bound, so the search only decides how tight it is.

:func:`nominal_gain` is the exact nominal L2-to-Euclidean gain (δ = 0, x_0 = 0) from the
controllability Gramian of :func:`controllability_gramian`: β times it is a lower bound on ρ*.
"""

import logging
import time
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from groundstation.robust.iqc import (
    AnalysisError,
    ExtendedSystem,
    Multiplier,
    initial_set_bound,
)
from groundstation.robust.lft import UncertainClosedLoop
from groundstation.robust.search import SweepBound, tune_multiplier

log = logging.getLogger(__name__)

ESCAPE_LEVEL = 1e9
"""‖P‖ beyond which the Riccati solution is taken to have escaped (in output unit²)."""

WEIGHT_KNOTS = 10
"""Knots of the time weight w(t) of the tuned multiplier, evenly over [t_0, T]."""


@dataclass(frozen=True)
class RiccatiResult:
    """The bound of the Riccati route for one multiplier (or the best of a family)."""

    radius: float
    """ρ* [m]: ‖e(T)‖ ≤ ρ* for every η_0 in the ellipsoid, ‖d‖₂ ≤ β and δ in the box."""
    initial_term: float
    """γ_0 [output unit²]."""
    disturbance_term: float
    """γ_d [output unit²], the weight of ‖d/β‖²."""
    multiplier: Multiplier
    riccati_solves: int
    """How many Riccati integrations (sweeps and adaptive ones) were run."""
    solve_time: float
    """Wall time [s]."""
    search_point: np.ndarray | None = None
    """Where the multiplier search ended ([log s, θ] of :class:`~.search._DirectionFamily`), to
    warm-start the search of a similar case (None for a given multiplier)."""


class _Coefficients:
    """A, B, C_z on the grid, linear in between, and from them Q = w C_zᵀMC_z,
    S = w C_zᵀMD_z and R⁻¹ at any time, for one multiplier w(t) M and γ_d (the same
    interpolation as the sweep of :mod:`.sweep`: Q is the quadratic form of the
    interpolated C_z, not a chord)."""

    def __init__(self, system: ExtendedSystem, multiplier: Multiplier, weight: float) -> None:
        m = multiplier.matrix()
        d_z = system.filter_feedthrough
        r = -d_z.T @ m @ d_z
        r[-1, -1] += weight
        try:
            self.factor = np.linalg.inv(np.linalg.cholesky(r))
        except np.linalg.LinAlgError as error:
            raise AnalysisError("R = diag(0, γ_d) − D_zᵀMD_z is not positive definite") from error
        self.m, self.md = m, m @ d_z
        self.multiplier = multiplier
        self.nx, self.nw = system.state_size, d_z.shape[1]
        self.block = np.concatenate(
            [system.state_matrix, system.input_matrix, np.swapaxes(system.filter_output, 1, 2)],
            axis=2,
        )
        self.d_z = d_z
        self.start = float(system.times[0])
        self.step = float(system.times[1] - system.times[0])
        self.last = system.times.size - 2

    def at(self, t: float):
        """(A, B, Q, S, R⁻¹) at time t [s], clamped to the grid."""
        x = (t - self.start) / self.step
        i = min(max(int(x), 0), self.last)
        w = min(max(x - i, 0.0), 1.0)
        block = (1 - w) * self.block[i] + w * self.block[i + 1]
        nx, nw = self.nx, self.nw
        a, b, c_t = block[:, :nx], block[:, nx : nx + nw], block[:, nx + nw :]
        weight = float(self.multiplier.time_weight(t))
        q = weight * (c_t @ self.m @ c_t.T)
        s = weight * (c_t @ self.md)
        scaled = self.factor.copy()
        scaled[: nw - 1] /= np.sqrt(weight)
        return a, b, q, s, scaled.T @ scaled


def integrate_storage(
    system: ExtendedSystem,
    multiplier: Multiplier,
    disturbance_weight: float,
    rtol: float = 1e-6,
):
    """P(t_0) of the Riccati equation (module docstring) by adaptive RK45, or None if P
    escapes (‖P‖ beyond :data:`ESCAPE_LEVEL`) before t_0.

    Parameters
    ----------
    system
        The extended system (uniform grid).
    multiplier
        M (with its time weight, if any), whose direct blocks of X_i must be positive
        definite (R ≻ 0).
    disturbance_weight
        γ_d > 0 [output unit²].
    rtol
        Relative tolerance of the integration (absolute 1e-9).
    """
    coefficients = _Coefficients(system, multiplier, disturbance_weight)
    nx = system.state_size
    end = float(system.times[-1])

    def rate(s: float, flat: np.ndarray) -> np.ndarray:
        p = flat.reshape(nx, nx)
        a, b, q, cross, r_inverse = coefficients.at(end - s)
        pa = p @ a
        coupling = p @ b + cross
        return (pa + pa.T + q + coupling @ r_inverse @ coupling.T).ravel()

    def escape(s: float, flat: np.ndarray) -> float:
        return ESCAPE_LEVEL - np.abs(flat).max()

    escape.terminal = True
    span = end - float(system.times[0])
    with np.errstate(over="ignore", invalid="ignore"):  # an escape may overflow in one step
        solution = solve_ivp(
            rate,
            (0.0, span),
            system.terminal.ravel(),
            method="RK45",
            rtol=rtol,
            atol=1e-9,
            events=escape,
        )
    if solution.status != 0 or not np.all(np.isfinite(solution.y[:, -1])):
        return None
    p = solution.y[:, -1].reshape(nx, nx)
    return 0.5 * (p + p.T)


def riccati_radius(
    system: ExtendedSystem,
    ellipsoid: np.ndarray,
    reference_forcing: bool,
    output_scale: float = 100.0,
    multiplier: Multiplier | None = None,
    iterations: int = 150,
    rtol: float = 1e-6,
    knots: int = WEIGHT_KNOTS,
    budget: int | None = None,
    start: np.ndarray | None = None,
    substeps: int = 1,
    tolerance: float = 1e-4,
) -> RiccatiResult:
    """ρ* by the Riccati route: for the given multiplier, or the best one found.

    Parameters
    ----------
    system
        The extended system (disturbance scaled by β, output by ``output_scale``).
    ellipsoid
        A_0 (16, 16) of the initial set {η_0ᵀA_0η_0 ≤ 1} [1 / state unit²].
    reference_forcing
        Whether the plant carries θ ≡ 1 (see :mod:`.lft`).
    output_scale
        The output unit per metre that ``system`` was built with.
    multiplier
        A fixed M (for instance the SDP's, made definite by
        :meth:`~.iqc.Multiplier.regularized`): only γ_d is searched. If None, M is searched
        (module docstring).
    iterations
        BFGS iterations.
    rtol
        Relative tolerance of the certifying RK45 integration: the bound returned is γ_0 of
        the final (M, γ_d) integrated at ``rtol`` (γ_d raised by 10 % steps if the search
        left it at the escape boundary).
    knots
        Knots of the time weight w(t) of the searched multiplier (< 2: constant M, the
        paper's).
    budget
        Most sweeps of the BFGS search (default 2 × ``iterations``).
    start
        The ``search_point`` of an earlier result on a similar system (the same channels
        and knots), to start the search from; ignored if the Riccati equation escapes there.
    substeps
        RK4 steps per grid interval of the search's sweeps (:class:`~.sweep.GridRiccati`).
    tolerance
        The search ends after three BFGS steps in a row that lower the bound by less than
        this fraction each.

    Raises
    ------
    AnalysisError
        If no multiplier and weight keep the Riccati solution finite on [t_0, T].
    """
    started = time.perf_counter()
    ellipsoid = np.asarray(ellipsoid, dtype=float)
    search = SweepBound(system, ellipsoid, reference_forcing, substeps)
    point = None
    if multiplier is not None:
        best = multiplier.regularized()
        _, gamma_d = search.best_weight(best)
    else:
        best, gamma_d, point = tune_multiplier(
            system,
            search,
            iterations,
            knots,
            2 * iterations if budget is None else budget,
            None if start is None else np.asarray(start, dtype=float),
            tolerance,
        )
    certified = 0
    gamma_0 = np.inf
    for _ in range(20):
        certified += 1
        p = integrate_storage(system, best, gamma_d, rtol)
        if p is not None:
            n = system.plant_size
            gamma_0 = initial_set_bound(p[:n, :n], ellipsoid, reference_forcing)[0]
            break
        gamma_d *= 1.1
    else:
        raise AnalysisError("the Riccati equation escapes for every disturbance weight")
    result = RiccatiResult(
        radius=float(np.sqrt(gamma_0 + gamma_d)) / output_scale,
        initial_term=float(gamma_0),
        disturbance_term=float(gamma_d),
        multiplier=best,
        riccati_solves=search.solves + certified,
        search_point=point,
        solve_time=time.perf_counter() - started,
    )
    log.info(
        "Riccati route: rho* = %.4g m after %d solves in %.2f s",
        result.radius,
        result.riccati_solves,
        result.solve_time,
    )
    return result


def nominal_gain(plant: UncertainClosedLoop, rtol: float = 1e-8) -> float:
    """The exact nominal L2-to-Euclidean gain sup ‖e(T)‖/‖d‖₂ [m / (N √s)] (δ = 0, x_0 = 0).

    It is sqrt(λ_max(C_e W(T) C_eᵀ)) with the controllability Gramian
    Ẇ = A_G W + W A_Gᵀ + B_2 B_2ᵀ, W(t_0) = 0 (LTVTools' ``tvL2toE``).
    """
    gramian = controllability_gramian(plant, rtol)
    c = plant.error_output
    return float(np.sqrt(max(np.linalg.eigvalsh(c @ gramian @ c.T)[-1], 0.0)))


def controllability_gramian(plant: UncertainClosedLoop, rtol: float = 1e-8) -> np.ndarray:
    """W(T) = ∫ Φ(T, t) B_2 B_2ᵀ Φ(T, t)ᵀ dt of the nominal closed loop (n, n) [state² / N²]."""
    n = plant.state_size

    def rate(t: float, flat: np.ndarray) -> np.ndarray:
        w = flat.reshape(n, n)
        a, _, b = plant.sample(t)
        aw = a @ w
        return (aw + aw.T + b @ b.T).ravel()

    solution = solve_ivp(
        rate, (plant.start_time, plant.end_time), np.zeros(n * n), rtol=rtol, atol=1e-12
    )
    w = solution.y[:, -1].reshape(n, n)
    return 0.5 * (w + w.T)
