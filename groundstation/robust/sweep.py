"""A fast fixed-step Riccati sweep for the multiplier search (the certificate stays adaptive).

:func:`~.riccati.integrate_storage` integrates the indefinite Riccati equation with an
adaptive RK45 and a Python callback per stage that interpolates every coefficient; it is
what certifies ρ*. The multiplier search only needs the value and its gradient to good
relative accuracy, many times, so here the same equation is integrated by the classical RK4
with the steps on the plant's uniform grid (the coefficients are linear between samples, so
the half-step stages sit at the interval midpoints, where they are the averages), and

* Q(t) = C_zᵀMC_z and S(t) = C_zᵀMD_z are formed for a multiplier in a few BLAS calls from
  the structure C_z(t) = C_c + E_p V(t) (only the rows of the p-signals vary, and only in the
  plant's columns);
* the worst-case forward trajectory (for the envelope gradient) is a linear RK4 pass over
  the stored P(t) (cubic Hermite at the midpoints), and ∫ z*z*ᵀ dt is Simpson's rule over
  the grid, one matrix product.

Measured on the 45-state extended system of flight_1 (830 grid intervals, one core): a
value sweep 0.10–0.14 s against 0.25 s for RK45 at rtol 1e-4; with the gradient 0.17–0.34 s
against 1.4–3.3 s for RK45 (rtol 1e-8) plus its dense forward pass. The value agrees with
RK45 at rtol 1e-8 to 0.02 % there, the gradient with central differences to 0.1 % in most
entries (up to 15 % in those of the fast attitude directions, which two substeps cure at
twice the cost). The value is not a certificate (the RK4 error is not controlled); the returned
ρ* is always recomputed by :func:`~.riccati.integrate_storage` at its tolerance.
"""

from dataclasses import dataclass

import numpy as np

from groundstation.robust.iqc import AnalysisError, ExtendedSystem, Multiplier, initial_set_bound

ESCAPE_LEVEL = 1e9
"""‖P‖ beyond which the Riccati solution is taken to have escaped (in output unit²)."""


@dataclass(frozen=True)
class Sweep:
    """One backward Riccati sweep and, on request, its worst case."""

    initial_term: float
    """γ_0 = sup x_0ᵀP(t_0)x_0 over the initial set [output unit²]."""
    outer: np.ndarray | None
    """∫ w z*z*ᵀ dt (n_z, n_z), ∂γ_0/∂M along the worst case (w ≡ 1 without a time
    weight; None without the gradient)."""
    disturbance_energy: float | None
    """∫ d*² dt (−∂γ_0/∂γ_d)."""
    profile_gradient: np.ndarray | None = None
    """∂γ_0/∂w at the fine points (quadrature weight × z*ᵀMz*), for a time profile w."""


class GridRiccati:
    """The Riccati equation of :mod:`.riccati` on the grid of one extended system.

    Parameters
    ----------
    system
        The extended system; its grid must be uniform.
    ellipsoid
        A_0 (16, 16) of the initial set.
    forcing
        Whether the plant carries θ ≡ 1 (see :mod:`.lft`).
    substeps
        RK4 steps per grid interval (1: the grid step, 10 ms by default). One step over two
        intervals was tried: 2.5 times cheaper, but on flight_1 the search then ends where
        the accurate equation escapes (the optimum sits at the escape boundary), and the
        certified bound came out 60 times larger.
    """

    def __init__(
        self, system: ExtendedSystem, ellipsoid: np.ndarray, forcing: bool, substeps: int = 1
    ) -> None:
        times = system.times
        steps = np.diff(times)
        if steps.size < 1 or np.ptp(steps) > 1e-9 * max(1.0, abs(steps.mean())):
            raise AnalysisError("the grid of the extended system must be uniform")
        self.system, self.ellipsoid, self.forcing = system, ellipsoid, forcing
        self.count = times.size
        self.substeps = max(1, int(substeps))
        per_interval = 2 * self.substeps  # fine points per grid interval
        self.step = float(steps.mean())
        n, nx = system.plant_size, system.state_size
        c_z = system.filter_output
        varying = np.abs(c_z - c_z[:1]).max(axis=(0, 2)) > 0
        # rows that vary must be zero outside the plant's columns (the p-signals)
        if np.abs(c_z[:, varying, n:]).max(initial=0.0) > 0:
            raise AnalysisError("the filter output varies outside the plant's columns")
        self.rows = np.flatnonzero(varying)
        constant = c_z[0].copy()
        constant[self.rows] = 0.0
        self.constant = constant
        # samples at the grid points (even) and the interval midpoints (odd)
        fine = per_interval * (self.count - 1) + 1
        weights = np.linspace(0.0, self.count - 1, fine)
        low = np.minimum(weights.astype(int), self.count - 2)
        frac = (weights - low)[:, None, None]

        def refine(m: np.ndarray) -> np.ndarray:
            return (1 - frac) * m[low] + frac * m[low + 1]

        self.a = refine(system.state_matrix)
        self.b = refine(system.input_matrix)
        self.v = refine(c_z[:, self.rows, :n])  # (fine, n_v, n)
        self.d_z = system.filter_feedthrough
        self.n, self.nx, self.nw = n, nx, system.input_matrix.shape[2]
        self.h = self.step / self.substeps
        self._flat = np.ascontiguousarray(
            np.swapaxes(self.v, 0, 1).reshape(self.rows.size, self.v.shape[0] * n)
        )
        self._v_t = np.ascontiguousarray(np.swapaxes(self.v, 1, 2))
        self._buffers: dict[str, np.ndarray] = {}
        self.solves = 0

    # -- coefficients ---------------------------------------------------------------------

    def _buffer(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A work array kept between sweeps (fresh large arrays cost page faults)."""
        array = self._buffers.get(name)
        if array is None or array.shape != shape:
            array = self._buffers[name] = np.empty(shape)
        return array

    def coefficients(self, multiplier: Multiplier, weight: float):
        """(Q (fine, n_x, n_x), S (fine, n_x, n_w), factor F with R⁻¹ = FᵀF); Q and S are
        work arrays, overwritten by the next call."""
        m = multiplier.matrix()
        d_z = self.d_z
        r = -d_z.T @ m @ d_z
        r[-1, -1] += weight
        try:
            factor = np.linalg.inv(np.linalg.cholesky(r))
        except np.linalg.LinAlgError as error:
            raise AnalysisError("R = diag(0, γ_d) − D_zᵀMD_z is not positive definite") from error
        n, rows, c, nx, nw = self.n, self.rows, self.constant, self.nx, self.nw
        count, nv = self.v.shape[0], rows.size
        flat = self._flat  # V(t) as (n_v, fine · n)
        # C_z = C_c + E_p V(t): Q = C_cᵀMC_c + (C_cᵀME_p V + ·ᵀ) + VᵀE_pᵀME_p V, each term
        # one matrix product over all samples
        q = self._buffer("q", (count, nx, nx))
        q[:] = c.T @ m @ c
        mixed = np.matmul(c.T @ m[:, rows], flat, out=self._buffer("mixed", (nx, count * n)))
        mixed = mixed.reshape(nx, count, n).transpose(1, 0, 2)
        q[:, :, :n] += mixed
        q[:, :n, :] += np.swapaxes(mixed, 1, 2)
        weighted = np.matmul(
            m[np.ix_(rows, rows)], flat, out=self._buffer("weighted", (nv, count * n))
        )
        q[:, :n, :n] += self._v_t @ weighted.reshape(nv, count, n).transpose(1, 0, 2)
        s = self._buffer("s", (count, nx, nw))
        s[:] = c.T @ m @ d_z
        s[:, :n, :] += (flat.T @ (m[rows] @ d_z)).reshape(count, n, nw)
        return q, s, factor

    # -- the sweep ------------------------------------------------------------------------

    @property
    def fine_times(self) -> np.ndarray:
        """The grid points and midpoints of the RK4 steps [s]."""
        t = self.system.times
        return np.linspace(t[0], t[-1], self.a.shape[0])

    def sweep(
        self,
        multiplier: Multiplier,
        weight: float,
        gradient: bool = False,
        profile: np.ndarray | None = None,
    ) -> Sweep | None:
        """The backward sweep from P(T) = C_eᵀC_e; None if P escapes before t_0.

        ``profile`` is an optional positive time weight w(t) at :attr:`fine_times`: the
        multiplier is then w(t) M, still a valid IQC for a constant δ (module docstring of
        :mod:`.iqc`: zᵀMz ≥ 0 holds at every instant).
        """
        self.solves += 1
        q, s, factor = self.coefficients(multiplier, weight)
        a, b, h = self.a, self.b, self.h
        count, nx, nw = a.shape[0], self.nx, self.nw
        nq = nw - 1
        columns = np.ones((count, nw))
        if profile is not None:
            profile = np.asarray(profile, dtype=float)
            q *= profile[:, None, None]
            s *= profile[:, None, None]
            columns[:, :nq] = profile[:, None] ** -0.5
        # R(t) = diag(w X_q, γ_d) = (diag(c) F)⁻¹(·)⁻ᵀ: (PB + S) R⁻¹ (PB + S)ᵀ = g gᵀ with
        # g = P B̃ + S̃, B̃ = B Fᵀ diag(c), S̃ = S Fᵀ diag(c)
        ft = factor.T
        bt = np.matmul(b, ft, out=self._buffer("bt", (count, nx, nw)))
        bt *= columns[:, None, :]
        st = np.matmul(s, ft, out=self._buffer("st", (count, nx, nw)))
        st *= columns[:, None, :]
        last = count - 1
        p = self.system.terminal.copy()
        if gradient:
            stored = self._buffer("stored", (last // 2 + 1, nx, nx))
            rates = self._buffer("rates", (last // 2 + 1, nx, nx))

        def rate(p, i):
            pa = p @ a[i]
            g = p @ bt[i]
            g += st[i]
            out = g @ g.T
            out += q[i]
            out += pa
            out += pa.T
            return out

        with np.errstate(over="ignore", invalid="ignore"):
            k1 = rate(p, last)
            for j in range(last, 0, -2):  # j: fine index of the step's right end
                if gradient:
                    stored[j // 2], rates[j // 2] = p, k1
                k2 = rate(p + 0.5 * h * k1, j - 1)
                k3 = rate(p + 0.5 * h * k2, j - 1)
                k4 = rate(p + h * k3, j - 2)
                p = p + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                p = 0.5 * (p + p.T)
                if not np.abs(p).max() < ESCAPE_LEVEL:  # also catches NaN
                    return None
                k1 = rate(p, j - 2)
        if not np.all(np.isfinite(p)):
            return None
        gamma_0, eta_0 = initial_set_bound(p[: self.n, : self.n], self.ellipsoid, self.forcing)
        if not gradient:
            return Sweep(float(gamma_0), None, None)
        stored[0], rates[0] = p, k1
        z, energy, simpson = self._worst_case(stored, rates, eta_0, bt, st, factor, columns)
        quadrature = simpson if profile is None else simpson * profile
        outer = (z * quadrature[:, None]).T @ z
        local = None
        if profile is not None:
            local = simpson * np.einsum("ti,ij,tj->t", z, multiplier.matrix(), z)
        return Sweep(float(gamma_0), outer, energy, local)

    def _worst_case(self, stored, rates, eta_0, bt, st, factor, columns):
        """z*(t) at the fine points, ∫d*² dt and Simpson's weights, along the worst case
        ẋ = (A + B R⁻¹(PB + S)ᵀ) x = (A + B̃ gᵀ) x from the maximizing x_0."""
        a, h = self.a, self.h
        count, nx, nw = a.shape[0], self.nx, self.nw
        # P at the fine points: stored at the step ends, cubic Hermite at the midpoints
        # (the stored rates are −dP/dt)
        fine = self._buffer("fine", (count, nx, nx))
        fine[0::2] = stored
        fine[1::2] = 0.5 * (stored[:-1] + stored[1:]) + (h / 8.0) * (rates[1:] - rates[:-1])
        g = np.matmul(fine, bt, out=self._buffer("g", (count, nx, nw)))
        g += st
        closed = np.matmul(bt, np.swapaxes(g, 1, 2), out=self._buffer("closed", (count, nx, nx)))
        closed += a
        x = np.zeros(nx)
        x[: eta_0.size] = eta_0
        if self.forcing:
            x[eta_0.size] = 1.0
        path = np.empty((count, nx))
        path[0] = x
        for j in range(0, count - 1, 2):
            k1 = closed[j] @ x
            k2 = closed[j + 1] @ (x + 0.5 * h * k1)
            k3 = closed[j + 1] @ (x + 0.5 * h * k2)
            k4 = closed[j + 2] @ (x + h * k3)
            new = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            path[j + 1] = 0.5 * (x + new) + (h / 8.0) * (k1 - closed[j + 2] @ new)
            x = path[j + 2] = new
        # w = R⁻¹(PB + S)ᵀx = Fᵀ diag(c) gᵀx
        w = (np.einsum("tij,ti->tj", g, path) * columns) @ factor
        z = path @ self.constant.T + w @ self.d_z.T
        z[:, self.rows] += np.einsum("tvi,ti->tv", self.v, path[:, : self.n])
        simpson = np.zeros(count)  # h/6 (f_0 + 4 f_½ + f_1) per step
        simpson[0:-1:2] += h / 6.0
        simpson[1::2] += 4.0 * h / 6.0
        simpson[2::2] += h / 6.0
        return z, float(simpson @ w[:, -1] ** 2), simpson
