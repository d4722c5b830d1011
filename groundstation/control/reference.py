"""The tracking reference ξ*(t), u*(t) in the drone's representation (paper Sec. IV).

The planner's solution is discrete: hook-form states ξ̃_k (eq. 7) at the nodes t_k = t_0 + k h,
inputs u_k held over the stages [t_k, t_{k+1}), and the lumped load mass m_L per stage, which
switches once, at the grasp index k_g (m_hook before, m_hook + m_load from stage k_g on,
eq. 15f). :func:`reference_from_plan` turns it into a continuous-time :class:`Reference`:

* every node is converted to the drone form ξ_k by eq. (2a) (``HookedQuadrotor.to_drone``);
* the horizon is split at the grasp time t_g = t_{k_g} into two segments, and nothing is
  smoothed across t_g: the state is continuous there (both segments pass through ξ_{k_g}),
  its derivative and the input may jump, since m_L does;
* in each segment the state is a piecewise cubic Hermite spline through the nodes whose slope
  at node k is the model's own ξ̇_k = f(ξ_k, u*(t_k), m_L) (eq. 6): C¹ inside a segment, exact
  at the nodes, and consistent with the dynamics at every node;
* in each segment the input is the piecewise-linear curve through the stage midpoints
  (t_k + h/2, u_k), held at u_first / u_last over the half stages at the segment's ends. It is
  continuous inside a segment (so A(t), B(t) and K(t) jump only at the grasp), reproduces u_k
  at every stage midpoint, and its mean over stage k differs from u_k by
  (u_{k−1} − 2 u_k + u_{k+1}) / 8, an eighth of the second difference.

Evaluation rule, the same for every method: t is clamped to [t_0, t_N] (end values are
held, nothing is extrapolated); the segment is chosen right-continuously, so at t_g the
post-grasp segment applies (as in :func:`drivers.protocol.bundle.load_mass_at`); a
``segment`` argument evaluates one segment's curve instead (for left limits at the break).

The yaw nodes are unwrapped before interpolation (a spline cannot follow a jump of 2π); the
onboard law wraps the yaw error (:mod:`.onboard`).
"""

import bisect
import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from groundstation.checks import as_array
from groundstation.errors import HookgraspError, ShapeError
from groundstation.geometry import hook_positions
from groundstation.model.dynamics import N_INPUT, N_STATE, YAW, HookedQuadrotor

_GRID_TOLERANCE = 1e-9


class ControlError(HookgraspError, ValueError):
    """Data given to the tracking controller is inconsistent (a plan, weights, a schedule)."""


@dataclass(frozen=True)
class ReferenceSegment:
    """One smooth piece of the reference, between two breaks (the grasp is a break)."""

    start: float
    """First time of the segment [s, plan time]."""
    end: float
    """Last time of the segment [s, plan time]."""
    load_mass: float
    """Lumped load mass m_L over the segment [kg] (eq. 15f)."""
    state_spline: CubicHermiteSpline = field(repr=False)
    """ξ*(t) on [start, end], 16 channels (drone form, eq. 1)."""
    input_times: np.ndarray = field(repr=False)
    """Stage midpoints of the segment [s], increasing."""
    input_values: np.ndarray = field(repr=False)
    """u_k at those midpoints, (stages, 4) [N, N m]."""

    def state(self, t: np.ndarray) -> np.ndarray:
        """ξ*(t), (T, 16), at times already clamped to the segment."""
        return self.state_spline(t)

    def state_rate(self, t: np.ndarray) -> np.ndarray:
        """dξ*/dt, (T, 16), at times already clamped to the segment."""
        return self.state_spline(t, 1)

    def input(self, t: np.ndarray) -> np.ndarray:
        """u*(t), (T, 4) or (4,): linear between stage midpoints, held beyond the end ones."""
        mids = self.input_times
        if mids.size == 1:
            return np.broadcast_to(self.input_values[0], (*np.shape(t), N_INPUT)).copy()
        i = np.clip(np.searchsorted(mids, t, side="right") - 1, 0, mids.size - 2)
        w = np.clip((t - mids[i]) / (mids[i + 1] - mids[i]), 0.0, 1.0)[..., None]
        return (1.0 - w) * self.input_values[i] + w * self.input_values[i + 1]


@dataclass(frozen=True)
class Reference:
    """ξ*(t), u*(t) and m_L(t) of one plan, for the LTV-LQR and the onboard law (Sec. IV).

    Build it with :func:`reference_from_plan`. Methods accept a scalar time (returning one
    sample) or a 1-D array of times (one row per time); times are plan times [s].
    """

    times: np.ndarray = field(repr=False)
    """The plan's nodes t_k, (N + 1,) [s]."""
    node_states: np.ndarray = field(repr=False)
    """ξ_k in the drone form, (N + 1, 16) (yaw unwrapped)."""
    segments: tuple[ReferenceSegment, ...]
    """One segment, or two split at the grasp."""
    grasp_index: int | None
    """k_g, the first stage with the post-grasp load mass; None if m_L never switches."""
    rod_length: float
    """L of the model the plan was made with [m] (for the planned hook position)."""

    @property
    def start_time(self) -> float:
        """t_0 [s]."""
        return float(self.times[0])

    @property
    def end_time(self) -> float:
        """t_N [s]."""
        return float(self.times[-1])

    @property
    def duration(self) -> float:
        """t_N − t_0 [s]."""
        return self.end_time - self.start_time

    @property
    def grasp_time(self) -> float | None:
        """t_g = t_{k_g} [s], where m_L switches; None if it never does."""
        return None if self.grasp_index is None else float(self.times[self.grasp_index])

    @property
    def breaks(self) -> tuple[float, ...]:
        """Segment boundaries (t_0, [t_g,] t_N) [s]."""
        return (self.segments[0].start, *(s.end for s in self.segments))

    def _select(self, t, segment: int | None) -> tuple[np.ndarray, bool, np.ndarray]:
        times = np.asarray(t, dtype=float)
        scalar = times.ndim == 0
        times = np.atleast_1d(times)
        if times.ndim != 1 or not np.all(np.isfinite(times)):
            raise ShapeError(f"t: expected a finite scalar or 1-D array, got shape {times.shape}")
        if segment is not None:
            if not 0 <= segment < len(self.segments):
                raise ControlError(f"segment: expected 0 … {len(self.segments) - 1}, got {segment}")
            index = np.full(times.shape, segment)
        else:
            inner = np.asarray(self.breaks[1:-1])
            index = np.searchsorted(inner, times, side="right")
        return times, scalar, index

    def _scalar_segment(self, t, segment: int | None) -> int | None:
        """The segment of a valid scalar time (the common, fast case), else None."""
        count = len(self.segments)
        if not (isinstance(t, float) and math.isfinite(t)):
            return None
        if segment is None:
            return bisect.bisect_right(self.breaks, t, 1, count) - 1
        return segment if 0 <= segment < count else None

    def _evaluate(self, t, segment: int | None, what: str, width: int):
        fast = self._scalar_segment(t, segment)
        if fast is not None:
            seg = self.segments[fast]
            return getattr(seg, what)(min(max(t, seg.start), seg.end))
        times, scalar, index = self._select(t, segment)
        out = np.empty((times.size, width))
        for s in np.unique(index):
            seg = self.segments[s]
            mask = index == s
            out[mask] = getattr(seg, what)(np.clip(times[mask], seg.start, seg.end))
        return out[0] if scalar else out

    def state(self, t, segment: int | None = None) -> np.ndarray:
        """ξ*(t), (16,) or (T, 16), drone form (eq. 1) [m, m/s, rad, rad/s]."""
        return self._evaluate(t, segment, "state", N_STATE)

    def state_rate(self, t, segment: int | None = None) -> np.ndarray:
        """dξ*/dt, (16,) or (T, 16) [unit of each state per s]; at clamped times the end slope."""
        return self._evaluate(t, segment, "state_rate", N_STATE)

    def input(self, t, segment: int | None = None) -> np.ndarray:
        """u*(t) = [F, τ_x, τ_y, τ_z], (4,) or (T, 4) [N, N m, body frame]."""
        return self._evaluate(t, segment, "input", N_INPUT)

    def hook_position(self, t, segment: int | None = None) -> np.ndarray:
        """Planned hook position r* + L q(α*, β*) (eq. 2a), (3,) or (T, 3) [m, inertial]."""
        xi = self.state(t, segment)
        return hook_positions(xi[..., 0:3], xi[..., 12:14], self.rod_length)

    def load_mass(self, t, segment: int | None = None):
        """m_L(t) [kg]: the pre-grasp mass before t_g, the post-grasp mass from t_g on."""
        fast = self._scalar_segment(t, segment)
        if fast is not None:
            return self.segments[fast].load_mass
        _, scalar, index = self._select(t, segment)
        masses = np.array([self.segments[s].load_mass for s in index])
        return float(masses[0]) if scalar else masses


def _check_grid(times: np.ndarray) -> float:
    steps = np.diff(times)
    step = float(np.mean(steps))
    if step <= 0 or np.max(np.abs(steps - step)) > _GRID_TOLERANCE * max(1.0, abs(times[-1])):
        raise ControlError("times: the plan's nodes must lie on a uniform, increasing grid")
    return step


def _grasp_index(load_masses: np.ndarray) -> int | None:
    if np.any(load_masses <= 0):
        raise ControlError("load_masses: every m_L must be a positive mass [kg]")
    changes = np.flatnonzero(np.diff(load_masses) != 0) + 1
    if changes.size == 0:
        return None
    if changes.size > 1:
        raise ControlError(
            f"load_masses: m_L must switch at most once (at the grasp); it changes at stages "
            f"{changes.tolist()}"
        )
    return int(changes[0])


def _segment(
    model: HookedQuadrotor,
    times: np.ndarray,
    states: np.ndarray,
    inputs: np.ndarray,
    load_mass: float,
) -> ReferenceSegment:
    """The segment over nodes ``times`` (n + 1,) with stage inputs ``inputs`` (n, 4)."""
    midpoints = 0.5 * (times[:-1] + times[1:])
    node_inputs = np.vstack([inputs[0], 0.5 * (inputs[:-1] + inputs[1:]), inputs[-1]])
    slopes = np.asarray(model.drone_dynamics.map(len(times))(states.T, node_inputs.T, load_mass)).T
    return ReferenceSegment(
        start=float(times[0]),
        end=float(times[-1]),
        load_mass=float(load_mass),
        state_spline=CubicHermiteSpline(times, states, slopes, axis=0, extrapolate=False),
        input_times=midpoints,
        input_values=inputs.copy(),
    )


def reference_from_plan(
    model: HookedQuadrotor,
    times,
    hook_states,
    inputs,
    load_masses,
) -> Reference:
    """Build the continuous reference from a discrete plan (paper Sec. IV, eq. 2a).

    Parameters
    ----------
    model
        The nominal model: its rod length converts ξ̃ → ξ, its dynamics give the node slopes.
    times
        Nodes t_k, (N + 1,) [s], uniform step h (the planner's 0.05 s).
    hook_states
        ξ̃_k = [r_L, ṙ_L, λ, ω, α, β, α̇, β̇], (N + 1, 16), hook form (eq. 7).
    inputs
        u_k = [F, τ_x, τ_y, τ_z], (N, 4) [N, N m], each held over [t_k, t_{k+1}).
    load_masses
        m_L per stage, (N,) [kg]; constant, or switching once at the grasp index k_g.

    Returns
    -------
    Reference
        Splines split at t_g = t_{k_g} (module docstring for the interpolation).

    Raises
    ------
    ShapeError
        If an array has the wrong shape or is not finite.
    ControlError
        If the grid is not uniform or m_L is not positive or switches more than once.
    ModelDomainError
        If a node lies outside the model's valid domain.
    """
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ShapeError(f"times: expected (N + 1,) with N ≥ 1, got {t.shape}")
    stages = t.size - 1
    xi_tilde = as_array("hook_states", hook_states, (stages + 1, N_STATE))
    u = as_array("inputs", inputs, (stages, N_INPUT))
    masses = as_array("load_masses", load_masses, (stages,))
    as_array("times", t, (stages + 1,))
    _check_grid(t)
    k_g = _grasp_index(masses)
    for k, node in enumerate(xi_tilde):
        model.check_state(f"hook_states[{k}]", node)
    xi = np.asarray(model.to_drone.map(stages + 1)(xi_tilde.T)).T
    xi[:, YAW] = np.unwrap(xi[:, YAW])
    cuts = [0, stages] if k_g is None else [0, k_g, stages]
    segments = tuple(
        _segment(model, t[a : b + 1], xi[a : b + 1], u[a:b], float(masses[a]))
        for a, b in itertools.pairwise(cuts)
    )
    t = t.copy()
    for array in (t, xi):
        array.setflags(write=False)
    return Reference(
        times=t,
        node_states=xi,
        segments=segments,
        grasp_index=k_g,
        rod_length=model.params.hook.length,
    )
