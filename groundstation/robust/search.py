"""The search of the Riccati route (:mod:`.riccati`) for its multiplier and disturbance weight.

Every candidate (w(t) M, γ_d) is judged by γ_0 + γ_d, with γ_0 from the fast fixed-step sweep
of :mod:`.sweep` (:class:`SweepBound`); the adaptive integration that certifies the final
choice is :mod:`.riccati`'s. For a given M, :meth:`SweepBound.best_weight` finds γ_d
(bisection for the least feasible γ_d, then a 1-D search). Otherwise
:func:`tune_multiplier` searches M: a scan of scalar D-scalings, then BFGS (:func:`_bfgs`,
with the sweep's envelope gradient) over a per-direction family (:class:`_DirectionFamily`:
for every direction of every channel a 2 × 2 block of X_i on [p, ψp] and the skew entry of
Y_i between them, a log-piecewise-linear time weight w(t), and γ_d), in log coordinates so
that directions whose gains differ by orders of magnitude are searched alike.

Measured on flight_1 (start (1.6, 0, 1.1), 0.6 m/s, 45 extended states): the earlier
search (BFGS over Cholesky factors of the full X_i from one scalar D-scaling, constant M,
RK45 throughout) stopped at ρ* = 4.1 cm after 384 integrations and 140 s; the same
per-direction family without the time weight reached 2.3 cm, with it 1.1 cm, against
0.88 cm for the worst Monte-Carlo flight and 0.885 cm for the exact worst case of the
linearized loop over the corners of the δ box.
"""

import logging

import numpy as np
from scipy.optimize import minimize_scalar

from groundstation.robust.iqc import AnalysisError, ExtendedSystem, Multiplier
from groundstation.robust.sweep import GridRiccati, Sweep

log = logging.getLogger(__name__)


class SweepBound:
    """γ_0 (and its gradient) for a multiplier and γ_d by the fast sweep of :mod:`.sweep`."""

    def __init__(
        self, system: ExtendedSystem, ellipsoid: np.ndarray, forcing: bool, substeps: int = 1
    ) -> None:
        self.system, self.ellipsoid, self.forcing = system, ellipsoid, forcing
        self.grid = GridRiccati(system, ellipsoid, forcing, substeps)
        self.times = self.grid.fine_times

    @property
    def solves(self) -> int:
        return self.grid.solves

    def _profile(self, multiplier: Multiplier) -> np.ndarray | None:
        if multiplier.weight_times is None:
            return None
        return multiplier.time_weight(self.times)

    def initial_term(self, multiplier: Multiplier, weight: float) -> float:
        """γ_0 for this M and γ_d (inf if the Riccati equation escapes)."""
        try:
            found = self.grid.sweep(multiplier, weight, profile=self._profile(multiplier))
        except AnalysisError:
            return np.inf
        return np.inf if found is None else found.initial_term

    def with_gradient(self, multiplier: Multiplier, weight: float) -> Sweep | None:
        """The sweep with ∫z*z*ᵀ, ∫d*² and the time weight's gradient, or None."""
        try:
            return self.grid.sweep(
                multiplier, weight, gradient=True, profile=self._profile(multiplier)
            )
        except AnalysisError:
            return None

    def best_weight(self, multiplier: Multiplier, start: float = 1.0) -> tuple[float, float]:
        """(γ_0, γ_d) minimizing γ_0 + γ_d for this multiplier (γ_0 = inf if none works)."""
        high = start
        while not np.isfinite(self.initial_term(multiplier, high)):
            high *= 10.0
            if high > 1e12 * max(start, 1.0):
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


class _DirectionFamily:
    """θ ↦ (w(t) M, γ_d) with, for direction j of channel i (local index k, size n_i),

        X_i[(k, n_i + k), (k, n_i + k)] = s L_j L_jᵀ,
        L_j = [[e^{a_j}, 0], [e^{a_j} l_j, e^{b_j}]]  (l_j: ``tilt``),
        Y_i[k, n_i + k] = −Y_i[n_i + k, k] = s e^{2 a_j} y_j,

    all other entries zero (so X_i ⪰ 0 and Y_i skew: a sub-family of eq. 20), the time weight
    log w(t) piecewise linear through (t_k, c_k) with the last c fixed at 0, and
    γ_d = exp(θ_last). θ = [a, b, l, y, c_0 … c_{K−2}, log γ_d]."""

    def __init__(self, pole: float, sizes: tuple[int, ...], scale: float, knots) -> None:
        self.pole, self.sizes, self.scale = pole, tuple(sizes), scale
        self.count = int(sum(sizes))
        self.knots = None if knots is None or len(knots) < 2 else np.asarray(knots, float)
        self.free_knots = 0 if self.knots is None else self.knots.size - 1
        self.size = 4 * self.count + self.free_knots + 1
        self.channel = np.repeat(np.arange(len(sizes)), sizes).astype(int)
        self.local = np.concatenate([np.arange(n) for n in sizes]).astype(int)
        offsets = np.concatenate([[0], np.cumsum([2 * n for n in sizes])[:-1]]).astype(int)
        # rows of z (order of :func:`~.iqc.extended_system`) of p_j and ψp_j; q rows at +2 n_q
        self.p_row = offsets[self.channel] + self.local
        self.f_row = self.p_row + np.asarray(sizes, int)[self.channel]

    def start(self, filtered: float, weight: float) -> np.ndarray:
        nq = self.count
        return np.concatenate(
            [
                np.zeros(nq),
                np.full(nq, 0.5 * np.log(filtered)),
                np.zeros(2 * nq),
                np.zeros(self.free_knots),
                [np.log(weight)],
            ]
        )

    def feasible(self, theta: np.ndarray) -> bool:
        """θ within the range where the exponentials stay finite."""
        nq = self.count
        return bool(
            np.all(np.isfinite(theta))
            and np.abs(theta[: 2 * nq]).max(initial=0.0) < 30
            and np.abs(theta[4 * nq :]).max() < 50
        )

    def multiplier(self, theta: np.ndarray) -> tuple[Multiplier, float]:
        nq, s = self.count, self.scale
        a, b, tilt, y = (theta[k * nq : (k + 1) * nq] for k in range(4))
        scalings = [np.zeros((2 * n, 2 * n)) for n in self.sizes]
        skews = [np.zeros((2 * n, 2 * n)) for n in self.sizes]
        ea, eb = np.exp(2 * a), np.exp(2 * b)
        for j in range(nq):
            x, sk, k = scalings[self.channel[j]], skews[self.channel[j]], self.local[j]
            f = k + self.sizes[self.channel[j]]
            x[k, k] = s * ea[j]
            x[k, f] = x[f, k] = s * ea[j] * tilt[j]
            x[f, f] = s * (ea[j] * tilt[j] ** 2 + eb[j])
            sk[k, f], sk[f, k] = s * ea[j] * y[j], -s * ea[j] * y[j]
        times = logs = None
        if self.knots is not None:
            times = self.knots
            logs = np.concatenate([theta[4 * nq : 4 * nq + self.free_knots], [0.0]])
        multiplier = Multiplier(self.pole, tuple(scalings), tuple(skews), times, logs)
        return multiplier, float(np.exp(theta[-1]))

    def gradient(self, theta: np.ndarray, found: Sweep, fine_times: np.ndarray) -> np.ndarray:
        """∂(γ_0 + γ_d)/∂θ from the sweep's envelope gradient."""
        nq, s = self.count, self.scale
        a, b, tilt, y = (theta[k * nq : (k + 1) * nq] for k in range(4))
        g = found.outer
        p, f, p2, f2 = self.p_row, self.f_row, self.p_row + 2 * nq, self.f_row + 2 * nq
        # ∂/∂ of the entries x_d, x_c, x_f of X (with −X on the q rows) and of y
        g_d = g[p, p] - g[p2, p2]
        g_f = g[f, f] - g[f2, f2]
        g_c = 2 * (g[p, f] - g[p2, f2])
        g_y = 2 * (g[p, f2] - g[f, p2])
        ea, eb = np.exp(2 * a), np.exp(2 * b)
        parts = [
            2 * s * ea * (g_d + g_c * tilt + g_f * tilt**2 + g_y * y),
            2 * s * eb * g_f,
            s * ea * (g_c + 2 * g_f * tilt),
            s * ea * g_y,
        ]
        if self.knots is not None:
            logs = np.concatenate([theta[4 * nq : 4 * nq + self.free_knots], [0.0]])
            weight = np.exp(np.interp(fine_times, self.knots, logs))
            hats = np.array(
                [
                    np.interp(fine_times, self.knots, np.eye(self.knots.size)[k])
                    for k in range(self.free_knots)
                ]
            ).reshape(self.free_knots, -1)
            parts.append(hats @ (found.profile_gradient * weight))
        gamma_d = float(np.exp(theta[-1]))
        parts.append([gamma_d * (1.0 - found.disturbance_energy)])
        return np.concatenate(parts)


def _bfgs(evaluate, theta: np.ndarray, iterations: int, tolerance: float, budget: int):
    """Minimize with BFGS and a backtracking (Armijo) line search that treats an escaping
    Riccati equation (value None) as a failed step; a failed line search restarts from a
    diagonal inverse Hessian once, a second in a row ends the search, and so do three
    steps in a row that gain less than ``tolerance`` (relative) or ``budget`` evaluations."""
    first = evaluate(theta)
    if first is None:
        raise AnalysisError("the multiplier search starts where the Riccati equation escapes")
    value, gradient = first
    evaluations = 1

    def fresh(g: np.ndarray) -> np.ndarray:
        return np.diag(0.1 / (np.abs(g) + 1e-3 * np.abs(g).max() + 1e-300))

    inverse = fresh(gradient)
    stalls = failures = 0
    for _ in range(iterations):
        direction = -inverse @ gradient
        slope = float(gradient @ direction)
        if slope >= 0:
            inverse = fresh(gradient)
            direction = -inverse @ gradient
            slope = float(gradient @ direction)
        step, trial = 1.0, None
        while step > 1e-8 and evaluations < budget:
            trial = evaluate(theta + step * direction)
            evaluations += 1
            if trial is not None and trial[0] <= value + 1e-4 * step * slope:
                break
            step *= 0.3 if trial is None else 0.5
            trial = None
        if trial is None:
            failures += 1
            if failures >= 2 or evaluations >= budget:
                break
            inverse = fresh(gradient)
            continue
        failures = 0
        s = step * direction
        y = trial[1] - gradient
        if s @ y > 1e-12 * np.linalg.norm(s) * np.linalg.norm(y):
            rho = 1.0 / (s @ y)
            left = np.eye(theta.size) - rho * np.outer(s, y)
            inverse = left @ inverse @ left.T + rho * np.outer(s, s)
        stalls = stalls + 1 if value - trial[0] < tolerance * value else 0
        theta, value, gradient = theta + s, trial[0], trial[1]
        log.debug("BFGS: bound %.6g, step %.3g", value, step)
        if stalls >= 3 or evaluations >= budget:
            break
    return theta, value


START_RAMP = -5.0
"""log w(t_0) of the time weight at the start of a cold search (log w rises linearly to 0 at
T): the weights found on flight_1 start near e^{-5}."""


def tune_multiplier(
    system: ExtendedSystem,
    bound: SweepBound,
    iterations: int,
    knots: int,
    budget: int,
    start: np.ndarray | None = None,
    tolerance: float = 1e-4,
):
    """The best multiplier (M, γ_d, search point): BFGS over :class:`_DirectionFamily` from
    ``start`` (a search point of an earlier case: [log s, θ]) if it is feasible here, else
    from the best of a scan of scalar D-scalings."""
    sizes = system.channel_sizes
    times = system.times
    knot_times = np.linspace(times[0], times[-1], knots) if knots > 1 else None
    ramp = None if knot_times is None else START_RAMP * (1 - np.linspace(0, 1, knots))
    fine = bound.times

    memo: dict[tuple[int, bytes], object] = {}

    def evaluator(family: _DirectionFamily):
        def evaluate(theta: np.ndarray):
            key = (id(family), theta.tobytes())
            if key in memo:  # the warm start's check is the search's first point
                return memo[key]
            memo.clear()
            value = None
            if family.feasible(theta):
                multiplier, gamma_d = family.multiplier(theta)
                found = bound.with_gradient(multiplier, gamma_d)
                if found is not None:
                    value = found.initial_term + gamma_d, family.gradient(theta, found, fine)
            memo[key] = value
            return value

        return evaluate

    family = theta = None
    if start is not None:
        family = _DirectionFamily(system.pole, sizes, float(np.exp(start[0])), knot_times)
        if start.size == family.size + 1:
            # the search ends near the escape boundary of its own case: allow a larger γ_d
            for raise_by in (0.0, np.log(2.0), np.log(8.0)):
                candidate = np.asarray(start[1:], dtype=float).copy()
                candidate[-1] += raise_by
                if evaluator(family)(candidate) is not None:
                    theta = candidate
                    log.debug("multiplier search warm-started (γ_d × %.0f)", np.exp(raise_by))
                    break
    if theta is None:
        scale = float(np.linalg.eigvalsh(system.terminal)[-1])
        scan = []
        for logs in (ramp, None if ramp is None else np.zeros(knots)):
            for exponent in range(-3, 4):
                x = scale * 10.0**exponent
                diagonal = Multiplier.diagonal(
                    system.pole, sizes, np.full(len(sizes), x), np.full(len(sizes), 1e-3 * x)
                )
                candidate = Multiplier(
                    system.pole,
                    diagonal.scalings,
                    diagonal.skews,
                    None if logs is None else knot_times,
                    logs,
                )
                for weight in (scale, 10 * scale, 100 * scale):
                    value = bound.initial_term(candidate, weight)
                    scan.append((value + weight, x, weight, 0 if logs is ramp else 1))
            if np.isfinite(min(scan)[0]):
                break  # the ramped weight works: no need to scan the flat one
        value, direct, weight, flat = min(scan)
        if not np.isfinite(value):
            raise AnalysisError("no D-scaling keeps the Riccati solution finite")
        family = _DirectionFamily(system.pole, sizes, direct, knot_times)
        theta = family.start(1e-3, weight)
        if ramp is not None and not flat:
            theta[4 * family.count : 4 * family.count + family.free_knots] = ramp[:-1]
    theta, _ = _bfgs(evaluator(family), theta, iterations, tolerance, budget)
    multiplier, gamma_d = family.multiplier(theta)
    return multiplier, gamma_d, np.concatenate([[np.log(family.scale)], theta])
