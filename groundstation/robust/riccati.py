"""The Riccati route to the robust L2-to-Euclidean bound (Seiler et al. 2019, Sec. 4).

For a fixed multiplier M and disturbance weight γ_d the least storage that satisfies the
dissipation inequality of :mod:`.iqc` on the whole interval (not only at grid points) solves
the indefinite Riccati differential equation, backwards from P(T) = C_eᵀC_e:

    −Ṗ = AᵀP + PA + Q + (PB + S) R⁻¹ (PB + S)ᵀ,
    Q = C_zᵀMC_z,  S = C_zᵀMD_z,  R = diag(0, γ_d I) − D_zᵀMD_z ≻ 0.

γ_d is feasible iff P stays finite on [t_0, T]; then ‖e(T)‖² ≤ γ_0(P(t_0)) + γ_d ‖d̂‖². The
bound is convex in (M, γ_d) (a partial minimum over P of the convex SDP). For a given M it
is minimized over γ_d (bisection for the least feasible γ_d, then a 1-D search); without one,
over every multiplier of eq. (20) and γ_d together by BFGS, with the exact gradient from the
worst-case trajectory (:class:`_Bound`), starting from the best scalar D-scaling. Whatever
the search finds, the returned ρ* is certified by one more integration at the final
tolerance: any (M, γ_d) with a finite P gives a valid bound, so the search only decides
how tight it is.
"""

import logging
import time
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from groundstation.robust.iqc import (
    AnalysisError,
    ExtendedSystem,
    Multiplier,
    initial_set_bound,
)
from groundstation.robust.lft import UncertainClosedLoop

log = logging.getLogger(__name__)

ESCAPE_LEVEL = 1e9
"""‖P‖ beyond which the Riccati solution is taken to have escaped (in output unit²)."""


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
    """How many Riccati integrations were run."""
    solve_time: float
    """Wall time [s]."""


class _Coefficients:
    """A, B, Q = C_zᵀMC_z and S = C_zᵀMD_z on the grid for one M, linear in between, and
    R⁻¹ (constant). Q and S are formed at the samples, so between samples they are the
    chords of the quadratic C_z(t)ᵀMC_z(t), a difference of O(h²) that the 10 ms grid keeps
    far below the linearization's own error."""

    def __init__(self, system: ExtendedSystem, multiplier: Multiplier, weight: float) -> None:
        m = multiplier.matrix()
        d_z = system.filter_feedthrough
        r = -d_z.T @ m @ d_z
        r[-1, -1] += weight
        try:
            factor = np.linalg.inv(np.linalg.cholesky(r))
        except np.linalg.LinAlgError as error:
            raise AnalysisError("R = diag(0, γ_d) − D_zᵀMD_z is not positive definite") from error
        self.r_inverse = factor.T @ factor
        c_z = system.filter_output
        c_t = np.swapaxes(c_z, 1, 2)
        q = (c_t @ m) @ c_z
        s = c_t @ (m @ d_z)
        self.nx, self.nw = q.shape[1], s.shape[2]
        self.block = np.concatenate([system.state_matrix, system.input_matrix, q, s], axis=2)
        self.c_z, self.d_z = c_z, d_z
        self.start = float(system.times[0])
        self.step = float(system.times[1] - system.times[0])
        self.last = system.times.size - 2

    def _index(self, t: float) -> tuple[int, float]:
        x = (t - self.start) / self.step
        i = min(max(int(x), 0), self.last)
        return i, min(max(x - i, 0.0), 1.0)

    def at(self, t: float):
        """(A, B, Q, S) at time t [s], clamped to the grid."""
        i, w = self._index(t)
        block = (1 - w) * self.block[i] + w * self.block[i + 1]
        nx, nw = self.nx, self.nw
        return (
            block[:, :nx],
            block[:, nx : nx + nw],
            block[:, nx + nw : 2 * nx + nw],
            block[:, 2 * nx + nw :],
        )

    def filter_output(self, t: float) -> np.ndarray:
        """C_z at time t [s]."""
        i, w = self._index(t)
        return (1 - w) * self.c_z[i] + w * self.c_z[i + 1]


def integrate_storage(
    system: ExtendedSystem,
    multiplier: Multiplier,
    disturbance_weight: float,
    rtol: float = 1e-6,
    dense: bool = False,
):
    """P(t_0) of the Riccati equation (module docstring), or None if it escapes.

    Parameters
    ----------
    system
        The extended system (uniform grid).
    multiplier
        M, whose direct blocks of X_i must be positive definite (R ≻ 0).
    disturbance_weight
        γ_d > 0 [output unit²].
    rtol
        Relative tolerance of the adaptive RK45 integration (absolute 1e-9).
    dense
        Also return the coefficients and the continuous solution t ↦ P(t).

    Returns
    -------
    P(t_0) (n_x, n_x), or (P(t_0), coefficients, t ↦ P(t)) with ``dense``; None if P
    escapes (‖P‖ beyond :data:`ESCAPE_LEVEL`) before t_0.
    """
    coefficients = _Coefficients(system, multiplier, disturbance_weight)
    r_inverse = coefficients.r_inverse
    nx = system.state_size
    end = float(system.times[-1])

    def rate(s: float, flat: np.ndarray) -> np.ndarray:
        p = flat.reshape(nx, nx)
        a, b, q, cross = coefficients.at(end - s)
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
            dense_output=dense,
        )
    if solution.status != 0 or not np.all(np.isfinite(solution.y[:, -1])):
        return None
    p = solution.y[:, -1].reshape(nx, nx)
    p = 0.5 * (p + p.T)
    if not dense:
        return p

    def storage(t: float) -> np.ndarray:
        return solution.sol(min(max(end - t, 0.0), span)).reshape(nx, nx)

    return p, coefficients, storage


class _Bound:
    """γ_0 + γ_d and its gradient for a multiplier and γ_d, counting the Riccati solves.

    The gradient follows from the envelope theorem along the worst case: with x*(t) the
    trajectory of ẋ = A x + B w*, w* = R⁻¹(PB + S)ᵀx from the maximizing initial state,
    z* = C_z x* + D_z w* and d* its disturbance part,
    ∂(γ_0)/∂M = ∫ z* z*ᵀ dt (paired with ∂M) and ∂(γ_0)/∂γ_d = −∫ d*² dt.
    """

    def __init__(
        self, system: ExtendedSystem, ellipsoid: np.ndarray, forcing: bool, rtol: float = 1e-6
    ) -> None:
        self.system, self.ellipsoid, self.forcing = system, ellipsoid, forcing
        self.rtol = rtol
        self.solves = 0

    def _initial(self, p: np.ndarray) -> tuple[float, np.ndarray]:
        n = self.system.plant_size
        return initial_set_bound(p[:n, :n], self.ellipsoid, self.forcing)

    def initial_term(self, multiplier: Multiplier, weight: float) -> float:
        """γ_0 for this M and γ_d (inf if the Riccati equation escapes)."""
        self.solves += 1
        p = integrate_storage(self.system, multiplier, weight, self.rtol)
        return np.inf if p is None else self._initial(p)[0]

    def with_gradient(self, multiplier: Multiplier, weight: float):
        """(γ_0, ∫z*z*ᵀ dt, ∫d*² dt), or None if the Riccati equation escapes."""
        self.solves += 1
        system = self.system
        solved = integrate_storage(system, multiplier, weight, self.rtol, dense=True)
        if solved is None:
            return None
        p0, coefficients, storage = solved
        gamma_0, eta_0 = self._initial(p0)
        nx, nz = system.state_size, system.filter_output.shape[1]
        x0 = np.zeros(nx + nz * nz + 1)
        x0[: eta_0.size] = eta_0
        if self.forcing:
            x0[eta_0.size] = 1.0
        d_z, r_inverse = coefficients.d_z, coefficients.r_inverse

        def rate(t: float, y: np.ndarray) -> np.ndarray:
            x = y[:nx]
            a, b, _, cross = coefficients.at(t)
            w = r_inverse @ ((storage(t) @ b + cross).T @ x)
            z = coefficients.filter_output(t) @ x + d_z @ w
            return np.concatenate([a @ x + b @ w, np.outer(z, z).ravel(), [w[-1] ** 2]])

        times = system.times
        path = solve_ivp(rate, (times[0], times[-1]), x0, rtol=self.rtol, atol=1e-9)
        if path.status != 0:
            return None
        end = path.y[:, -1]
        return gamma_0, end[nx:-1].reshape(nz, nz), float(end[-1])

    def best_weight(self, multiplier: Multiplier, start: float = 1.0) -> tuple[float, float]:
        """(γ_0, γ_d) minimizing γ_0 + γ_d for this multiplier (γ_0 = inf if none works)."""
        high = start
        while not np.isfinite(self.initial_term(multiplier, high)):
            high *= 10.0
            if high > 1e12:
                return np.inf, np.inf
        low_feasible = high
        while low_feasible > 1e-12 and np.isfinite(
            self.initial_term(multiplier, low_feasible / 10)
        ):
            low_feasible /= 10.0
        low = low_feasible / 10.0
        for _ in range(8):  # bisection on log γ_d for the least feasible weight
            middle = np.sqrt(low * low_feasible)
            if np.isfinite(self.initial_term(multiplier, middle)):
                low_feasible = middle
            else:
                low = middle

        def total(log_weight: float) -> float:
            return self.initial_term(multiplier, np.exp(log_weight)) + np.exp(log_weight)

        found = minimize_scalar(
            total,
            bounds=(np.log(low_feasible), np.log(max(high, low_feasible) * 1e3)),
            method="bounded",
            options={"xatol": 1e-3},
        )
        weight = float(np.exp(found.x))
        return self.initial_term(multiplier, weight), weight


class _Family:
    """θ ↦ (M, γ_d): X_i = s L_i L_iᵀ (L_i lower triangular), Y_i = s (U_i − U_iᵀ)
    (U_i strictly upper), γ_d = exp(θ_last); s a fixed scale [output unit²]. This is every
    multiplier of eq. (20)."""

    def __init__(self, pole: float, sizes: tuple[int, ...], scale: float) -> None:
        self.pole, self.sizes, self.scale = pole, sizes, scale
        self.lower = [np.tril_indices(2 * n) for n in sizes]
        self.upper = [np.triu_indices(2 * n, 1) for n in sizes]
        self.size = (
            sum(len(lo[0]) + len(up[0]) for lo, up in zip(self.lower, self.upper, strict=True)) + 1
        )

    def start(self, direct: float, filtered: float, weight: float) -> np.ndarray:
        theta = []
        for n, lo, up in zip(self.sizes, self.lower, self.upper, strict=True):
            factor = np.diag(np.r_[np.full(n, np.sqrt(direct)), np.full(n, np.sqrt(filtered))])
            theta += [factor[lo], np.zeros(len(up[0]))]
        return np.concatenate([*theta, [np.log(weight)]])

    def _split(self, theta: np.ndarray):
        at, factors, uppers = 0, [], []
        for n, lo, up in zip(self.sizes, self.lower, self.upper, strict=True):
            factor, upper = np.zeros((2 * n, 2 * n)), np.zeros((2 * n, 2 * n))
            factor[lo] = theta[at : at + len(lo[0])]
            at += len(lo[0])
            upper[up] = theta[at : at + len(up[0])]
            at += len(up[0])
            factors.append(factor)
            uppers.append(upper)
        return factors, uppers

    def multiplier(self, theta: np.ndarray) -> tuple[Multiplier, float]:
        factors, uppers = self._split(theta)
        scalings = tuple(self.scale * f @ f.T for f in factors)
        skews = tuple(self.scale * (u - u.T) for u in uppers)
        return Multiplier(self.pole, scalings, skews), float(np.exp(theta[-1]))

    def gradient(self, theta: np.ndarray, outer: np.ndarray, disturbance: float) -> np.ndarray:
        """∂(γ_0 + γ_d)/∂θ from ∫z*z*ᵀ and ∫d*² (see :class:`_Bound`)."""
        factors, _ = self._split(theta)
        nq = sum(self.sizes)
        grads, row = [], 0
        for n, factor, lo, up in zip(self.sizes, factors, self.lower, self.upper, strict=True):
            p = slice(row, row + 2 * n)
            q = slice(2 * nq + row, 2 * nq + row + 2 * n)
            g_x = outer[p, p] - outer[q, q]
            g_y = 2 * outer[p, q]
            grads += [(2 * self.scale * g_x @ factor)[lo], (self.scale * (g_y - g_y.T))[up]]
            row += 2 * n
        weight = float(np.exp(theta[-1]))
        return np.concatenate([*grads, [weight * (1.0 - disturbance)]])


def _bfgs(evaluate, theta: np.ndarray, iterations: int, tolerance: float):
    """Minimize with BFGS and a backtracking (Armijo) line search that treats an escaping
    Riccati equation (value None) as a failed step."""
    value, gradient = evaluate(theta)
    inverse = np.diag(0.1 / (np.abs(gradient) + 1e-3 * np.abs(gradient).max() + 1e-300))
    stalls = 0
    for _ in range(iterations):
        direction = -inverse @ gradient
        slope = float(gradient @ direction)
        if slope >= 0:
            inverse = np.eye(theta.size) * (0.1 / max(np.linalg.norm(gradient), 1e-12))
            direction, slope = -inverse @ gradient, -0.1 * np.linalg.norm(gradient)
        step = 1.0
        while step > 1e-6:
            trial = evaluate(theta + step * direction)
            if trial is not None and trial[0] <= value + 1e-4 * step * slope:
                break
            step /= 2.0
        else:
            break
        s = step * direction
        y = trial[1] - gradient
        if s @ y > 1e-12 * np.linalg.norm(s) * np.linalg.norm(y):
            rho = 1.0 / (s @ y)
            left = np.eye(theta.size) - rho * np.outer(s, y)
            inverse = left @ inverse @ left.T + rho * np.outer(s, s)
        stalls = stalls + 1 if value - trial[0] < tolerance * value else 0
        theta, value, gradient = theta + s, trial[0], trial[1]
        log.debug("BFGS: bound %.6g, step %.3g", value, step)
        if stalls >= 3:
            break
    return theta, value


def riccati_radius(
    system: ExtendedSystem,
    ellipsoid: np.ndarray,
    reference_forcing: bool,
    output_scale: float = 100.0,
    multiplier: Multiplier | None = None,
    iterations: int = 40,
    tuning_rtol: float = 1e-4,
    rtol: float = 1e-6,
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
        over all X_i ⪰ 0 and skew Y_i of eq. (20) together with γ_d by BFGS with the exact
        gradient of :class:`_Bound`, from the best D-scaling X_i = x I on the direct part.
    iterations
        BFGS iterations.
    tuning_rtol, rtol
        Relative tolerances of the Riccati integration while searching, and for the
        certificate: the bound returned is γ_0 of the final (M, γ_d) integrated at ``rtol``
        (γ_d raised by 10 % steps if the coarse search left it at the escape boundary).

    Raises
    ------
    AnalysisError
        If no multiplier and weight keep the Riccati solution finite on [t_0, T].
    """
    started = time.perf_counter()
    ellipsoid = np.asarray(ellipsoid, dtype=float)
    search = _Bound(system, ellipsoid, reference_forcing, tuning_rtol)
    if multiplier is not None:
        best = multiplier.regularized()
        _, gamma_d = search.best_weight(best)
    else:
        best, gamma_d = _tune(system, search, iterations)
    certificate = _Bound(system, ellipsoid, reference_forcing, rtol)
    gamma_0 = certificate.initial_term(best, gamma_d)
    for _ in range(20):
        if np.isfinite(gamma_0):
            break
        gamma_d *= 1.1
        gamma_0 = certificate.initial_term(best, gamma_d)
    else:
        raise AnalysisError("the Riccati equation escapes for every disturbance weight")
    result = RiccatiResult(
        radius=float(np.sqrt(gamma_0 + gamma_d)) / output_scale,
        initial_term=float(gamma_0),
        disturbance_term=float(gamma_d),
        multiplier=best,
        riccati_solves=search.solves + certificate.solves,
        solve_time=time.perf_counter() - started,
    )
    log.info(
        "Riccati route: rho* = %.4g m after %d solves in %.2f s",
        result.radius,
        result.riccati_solves,
        result.solve_time,
    )
    return result


def _tune(system: ExtendedSystem, bound: _Bound, iterations: int):
    """The best multiplier: a scan of D-scalings, then BFGS over the whole family."""
    scale = float(np.linalg.eigvalsh(system.terminal)[-1])
    sizes = system.channel_sizes
    large = 1e3 * scale
    scan = []
    for exponent in range(-3, 5):
        x = scale * 10.0**exponent
        candidate = Multiplier.diagonal(system.pole, sizes, np.full(len(sizes), x))
        scan.append((bound.initial_term(candidate, large), x))
    value, direct = min(scan)
    if not np.isfinite(value):
        raise AnalysisError("no D-scaling keeps the Riccati solution finite")
    family = _Family(system.pole, sizes, direct)
    start = Multiplier.diagonal(
        system.pole, sizes, np.full(len(sizes), direct), np.full(len(sizes), 1e-3 * direct)
    )
    _, weight = bound.best_weight(start, large)

    def evaluate(theta: np.ndarray):
        multiplier, gamma_d = family.multiplier(theta)
        try:
            found = bound.with_gradient(multiplier, gamma_d)
        except AnalysisError:
            return None
        if found is None:
            return None
        gamma_0, outer, disturbance = found
        return gamma_0 + gamma_d, family.gradient(theta, outer, disturbance)

    theta, _ = _bfgs(evaluate, family.start(1.0, 1e-3, weight), iterations, 1e-4)
    return family.multiplier(theta)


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
