"""Closed reference paths of the UGV, parametrized by arc length.

A path is a closed planar curve c(s) in the inertial x-y plane [m], with s ∈ [0, length) the
arc length [m] (values outside wrap around). Two kinds exist:

- :func:`paperclip`: the authors' test track (lab §6), built exactly from two straights and
  two semicircles, so its curvature is exactly 0 or 1/R;
- :meth:`ClosedPath.from_points`: any closed path through given points, interpolated by a
  periodic cubic spline and re-parametrized by arc length.

Both answer the same questions (:class:`ClosedPath`): position, unit tangent and signed
curvature at s, and the projection of a point onto the path (nearest s and signed lateral
error, positive to the left of the direction of travel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from groundstation.errors import ConfigError, ShapeError

_SAMPLES_PER_METRE = 400
"""Density of the lookup table used to seed projections [1/m]."""


@dataclass(frozen=True)
class Projection:
    """Where a point lies relative to a path.

    Attributes
    ----------
    s : float
        Arc length of the nearest path point [m], in [0, length).
    lateral_error : float
        Signed distance from the path [m]: positive to the left of the tangent (the normal
        n = (−t_y, t_x)).
    point : numpy.ndarray
        Nearest path point, shape (2,) [m; inertial x-y].
    tangent : numpy.ndarray
        Unit tangent at the nearest point, shape (2,).
    curvature : float
        Signed curvature at the nearest point [1/m], positive for a left turn.
    """

    s: float
    lateral_error: float
    point: np.ndarray
    tangent: np.ndarray
    curvature: float


class ClosedPath:
    """A closed planar curve parametrized by arc length.

    Do not construct directly; use :func:`paperclip` or :meth:`from_points`.

    Parameters
    ----------
    length : float
        Perimeter [m].
    evaluate : callable
        ``evaluate(s) -> (position (n, 2), tangent (n, 2), curvature (n,))`` for an array s of
        arc lengths already wrapped into [0, length).
    evaluate_one : callable, optional
        ``evaluate_one(s) -> (x, y, t_x, t_y, curvature)`` as plain floats for one wrapped
        arc length: the same curve, faster for the projection's Newton steps (the UGV
        controller projects every 25 ms, also inside the twin). Default: from ``evaluate``.
    """

    def __init__(self, length: float, evaluate, evaluate_one=None) -> None:
        if not length > 0:
            raise ConfigError(f"path length must be positive, got {length!r}")
        self._length = float(length)
        self._evaluate = evaluate
        if evaluate_one is None:

            def evaluate_one(s: float):
                xy, t, k = evaluate(np.array([s]))
                return float(xy[0, 0]), float(xy[0, 1]), float(t[0, 0]), float(t[0, 1]), float(k[0])

        self._evaluate_one = evaluate_one
        n = max(int(np.ceil(self._length * _SAMPLES_PER_METRE)), 64)
        self._table_s = np.linspace(0.0, self._length, n, endpoint=False)
        self._table_xy, _, _ = evaluate(self._table_s)

    @property
    def length(self) -> float:
        """Perimeter of the path [m]."""
        return self._length

    def wrap(self, s):
        """Arc length(s) wrapped into [0, length) [m]."""
        return np.mod(s, self._length)

    def position(self, s) -> np.ndarray:
        """Path point(s) c(s) [m; inertial x-y], shape (2,) or (n, 2) for an array s [m]."""
        xy, _, _ = self._evaluate(np.atleast_1d(self.wrap(np.asarray(s, dtype=float))))
        return xy[0] if np.ndim(s) == 0 else xy

    def tangent(self, s) -> np.ndarray:
        """Unit tangent(s) dc/ds, shape (2,) or (n, 2), for arc length(s) s [m]."""
        _, t, _ = self._evaluate(np.atleast_1d(self.wrap(np.asarray(s, dtype=float))))
        return t[0] if np.ndim(s) == 0 else t

    def heading(self, s):
        """Direction of the tangent [rad], atan2(t_y, t_x), for arc length(s) s [m]."""
        t = np.atleast_2d(self.tangent(s))
        psi = np.arctan2(t[:, 1], t[:, 0])
        return float(psi[0]) if np.ndim(s) == 0 else psi

    def curvature(self, s):
        """Signed curvature κ(s) [1/m] (positive turning left) for arc length(s) s [m]."""
        _, _, k = self._evaluate(np.atleast_1d(self.wrap(np.asarray(s, dtype=float))))
        return float(k[0]) if np.ndim(s) == 0 else k

    def project(self, point, s_guess: float | None = None, window: float = 0.5) -> Projection:
        """Nearest point of the path to ``point`` and the signed lateral error.

        Parameters
        ----------
        point : array_like
            Point (x, y) [m; inertial]; a z component, if given, is ignored.
        s_guess : float, optional
            Previous arc length [m]. When given, only s within ±``window`` of it is searched
            (as the authors' projection does, lab §6), which keeps the answer on the right
            branch where the path passes close to itself. Without it the whole path is searched.
        window : float
            Half-width of the search window around ``s_guess`` [m].

        Returns
        -------
        Projection
        """
        p = np.asarray(point, dtype=float).reshape(-1)
        if p.shape[0] not in (2, 3) or not (math.isfinite(p[0]) and math.isfinite(p[1])):
            raise ShapeError(f"point: expected 2 or 3 finite values, got {point!r}")
        if p.shape[0] == 3 and not math.isfinite(p[2]):
            raise ShapeError(f"point: expected 2 or 3 finite values, got {point!r}")
        p = p[:2]
        if s_guess is None:
            d2 = np.sum((self._table_xy - p) ** 2, axis=1)
            s0 = float(self._table_s[int(np.argmin(d2))])
        else:
            if not window > 0:
                raise ConfigError(f"window must be positive, got {window!r}")
            n = len(self._table_s)
            spacing = self._length / n
            centre = round(float(s_guess) % self._length / spacing)
            half = max(math.ceil(window / spacing), 1)
            lo, hi = centre - half, centre + half + 1
            if lo >= 0 and hi <= n:
                window_xy = self._table_xy[lo:hi]
            else:
                window_xy = self._table_xy.take(range(lo, hi), axis=0, mode="wrap")
            d = window_xy - p
            k = lo + int(np.argmin(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]))
            s0 = float(self._table_s[k % n])
        s, x, y, tx, ty, k = self._refine(float(p[0]), float(p[1]), s0)
        return Projection(
            s=s,
            lateral_error=float((p[0] - x) * -ty + (p[1] - y) * tx),
            point=np.array([x, y]),
            tangent=np.array([tx, ty]),
            curvature=k,
        )

    def _refine(self, px: float, py: float, s: float):
        """Newton steps on (c(s) − p)·t(s) = 0 from a table seed s [m].

        Returns s [m] and the point, tangent and curvature there."""
        step_max = 2.0 / _SAMPLES_PER_METRE
        length = self._length
        for _ in range(6):
            x, y, tx, ty, k = self._evaluate_one(s % length)
            rx, ry = x - px, y - py
            g = rx * tx + ry * ty
            h = 1.0 + k * (-rx * ty + ry * tx)
            step = -g / h if h > 1e-6 else -g
            step = min(max(step, -step_max), step_max)
            if abs(step) < 1e-9:
                break
            s += step
        else:
            x, y, tx, ty, k = self._evaluate_one(s % length)
        return float(s % length), x, y, tx, ty, k

    @classmethod
    def from_points(cls, points) -> ClosedPath:
        """Closed path through ``points`` by a periodic cubic spline, re-parametrized by arc length.

        Parameters
        ----------
        points : array_like
            Shape (n, 2), n ≥ 4, distinct consecutive points [m; inertial x-y] in the order of
            travel; the last point joins the first (do not repeat it).

        Returns
        -------
        ClosedPath
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 4:
            raise ShapeError(f"points: expected (n >= 4, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ConfigError("points must be finite")
        closed = np.vstack([pts, pts[:1]])
        chord = np.linalg.norm(np.diff(closed, axis=0), axis=1)
        if np.min(chord) < 1e-9:
            raise ConfigError("points: consecutive points must be distinct")
        u = np.concatenate([[0.0], np.cumsum(chord)])
        spline = CubicSpline(u, closed, bc_type="periodic")
        # Arc length s(u) by Gauss-Legendre quadrature on each of many sub-intervals.
        fine_u = np.linspace(0.0, u[-1], 40 * len(u) + 1)
        nodes, weights = np.polynomial.legendre.leggauss(5)
        a, b = fine_u[:-1], fine_u[1:]
        mid, half = (a + b) / 2, (b - a) / 2
        uq = mid[:, None] + half[:, None] * nodes[None, :]
        speed = np.linalg.norm(spline(uq, 1), axis=-1)
        seg = half * (speed @ weights)
        fine_s = np.concatenate([[0.0], np.cumsum(seg)])
        length = float(fine_s[-1])
        u_of_s = CubicSpline(fine_s, fine_u)
        d1, d2 = spline.derivative(1), spline.derivative(2)

        def evaluate(s):
            uu = u_of_s(s)
            r1, r2 = d1(uu), d2(uu)
            sp = np.linalg.norm(r1, axis=1)
            k = (r1[:, 0] * r2[:, 1] - r1[:, 1] * r2[:, 0]) / sp**3
            return spline(uu), r1 / sp[:, None], k

        return cls(length, evaluate)


def paperclip(
    half_width: float = 0.8, straight_length: float = 1.4, start_s: float = 0.0
) -> ClosedPath:
    """The authors' paperclip track (lab §6), travelled counter-clockwise.

    Two straights at x = ±``half_width`` from y = −``straight_length``/2 to +``straight_length``/2
    joined by semicircles of radius ``half_width`` centred at (0, ±``straight_length``/2).
    With the defaults the perimeter is 2·1.4 + 2π·0.8 ≈ 7.83 m.

    Parameters
    ----------
    half_width : float
        Semicircle radius and half the distance between the straights [m].
    straight_length : float
        Length of each straight [m].
    start_s : float
        Arc length, measured from (``half_width``, −``straight_length``/2) going +y, of the
        point that becomes s = 0 [m].

    Returns
    -------
    ClosedPath
    """
    if not half_width > 0 or not straight_length > 0:
        raise ConfigError(
            f"paperclip: half_width and straight_length must be positive, got "
            f"{half_width!r}, {straight_length!r}"
        )
    R, S = float(half_width), float(straight_length)
    arc = np.pi * R
    length = 2 * S + 2 * arc
    # Segment starts along the base parametrization.
    s1, s2, s3 = S, S + arc, 2 * S + arc

    def evaluate(s):
        s = np.mod(s + start_s, length)
        xy = np.empty((len(s), 2))
        t = np.empty((len(s), 2))
        k = np.zeros(len(s))
        m = s < s1  # right straight, +y
        xy[m] = np.column_stack([np.full(m.sum(), R), -S / 2 + s[m]])
        t[m] = (0.0, 1.0)
        m = (s >= s1) & (s < s2)  # top semicircle centre (0, S/2), from angle 0 to π
        phi = (s[m] - s1) / R
        xy[m] = np.column_stack([R * np.cos(phi), S / 2 + R * np.sin(phi)])
        t[m] = np.column_stack([-np.sin(phi), np.cos(phi)])
        k[m] = 1.0 / R
        m = (s >= s2) & (s < s3)  # left straight, −y
        xy[m] = np.column_stack([np.full(m.sum(), -R), S / 2 - (s[m] - s2)])
        t[m] = (0.0, -1.0)
        m = s >= s3  # bottom semicircle centre (0, −S/2), from angle π to 2π
        phi = np.pi + (s[m] - s3) / R
        xy[m] = np.column_stack([R * np.cos(phi), -S / 2 + R * np.sin(phi)])
        t[m] = np.column_stack([-np.sin(phi), np.cos(phi)])
        k[m] = 1.0 / R
        return xy, t, k

    def evaluate_one(s: float):
        s = (s + start_s) % length
        if s < s1:
            return R, -S / 2 + s, 0.0, 1.0, 0.0
        if s < s2:
            phi = (s - s1) / R
            c, n = math.cos(phi), math.sin(phi)
            return R * c, S / 2 + R * n, -n, c, 1.0 / R
        if s < s3:
            return -R, S / 2 - (s - s2), 0.0, -1.0, 0.0
        phi = math.pi + (s - s3) / R
        c, n = math.cos(phi), math.sin(phi)
        return R * c, -S / 2 + R * n, -n, c, 1.0 / R

    return ClosedPath(length, evaluate, evaluate_one)
