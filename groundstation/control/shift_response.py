"""How the hook at the grasp answers a shift of the flying reference (terminal guidance).

The firmware moves its reference positions by a shift s(t) that follows the station's asked
shift a through a critically damped second-order filter of natural frequency ω_s
(:data:`SHIFT_BANDWIDTH_RAD_S`), and adds ṡ to the reference velocity
(:mod:`sim_bridge.firmware`). Along a plan the tracking loop is the LTV system of eq. (16)
with v = −K(t)(η − E s − E' ṡ), so with the filter's states it is linear in
z = [η, s, ṡ] (22,):

    ż = A_cl(t) z + B_a a,   A_cl = [[A − BK, BK E, BK E'], [0, 0, I], [0, −ω_s² I, −2ω_s I]].

The cup's displacement at the planned grasp t_g is y = C z(t_g),
C = [I₃ 0 … (L + c) ∂q/∂(α, β) …]: the cup, c beyond the rod end along the rod, at
r + (L + c) q(α, β) linearized at the planned state (its 1.5 cm forward along the drone's
heading left out). A step of the asked shift at τ, the loop on its plan before (z(τ) = 0),
gives y = M(τ) a, the 3 × 3 *shift response*

    M(τ) = the last three columns of C Φ_aug(t_g, τ),

Φ_aug the transition matrix of the loop with a as three more (constant) states. One backward
pass over the window computes it for every τ, Λ(τ) = Φ_aug(t_g, τ)ᵀ Cᵀ, on a grid of
intervals over each of which A_cl is held at its midpoint value (the interval's exponential by
:func:`_taylor_exponential`; the backward adjoint pass is written here, no library offering
it).

Why it matters: the hook hangs on a 0.4 m rod, a pendulum of ~1.3 s period that the loop
damps only lightly, so a shift asked 1.0–1.3 s before the grasp moves the hook there by ~1.8
times the shift, one asked 0.5 s before by ~0.2 times it horizontally; a guidance law that takes the
shift for the hook's displacement (M = I) overshoots, or cannot move the hook at all.
"""

from dataclasses import dataclass

import casadi as ca
import numpy as np

from groundstation.checks import as_array
from groundstation.control.lqr import (
    GainSchedule,
    Linearization,
    interpolate_samples,
    segment_grid,
)
from groundstation.control.reference import ControlError, Reference
from groundstation.model.dynamics import N_STATE, rod_direction

SHIFT_BANDWIDTH_RAD_S = 12.0
"""ω_s, the natural frequency of the firmware's shift filter [rad/s]. At 12 rather than 6 the
cup answers a shift asked 0.5 s before the grasp by 0.18 rather than 0.07 horizontally (0.69
against 0.46 vertically), one asked 0.8 s before by 1.15 rather than 0.68 (rough-terrain
plan); on the class campaign (100 seeded lockstep runs, with the firmware's shift speed
limit 0.3 → 0.6 m/s) 74 → 78 grasped and delivered, 5 runs won and 1 lost."""

_ROD_ANGLES = slice(12, 14)
_N_AUGMENTED = N_STATE + 9  # η, s, ṡ, a


@dataclass(frozen=True)
class ShiftResponse:
    """M(τ) on a grid of times before the planned grasp (module docstring)."""

    ahead_s: np.ndarray
    """t_g − τ [s], increasing from 0."""
    response: np.ndarray
    """M at those times (n, 3, 3) [m/m]: hook displacement at t_g per unit asked shift."""

    def __post_init__(self) -> None:
        ahead = as_array("ahead_s", self.ahead_s, (np.size(self.ahead_s),))
        as_array("response", self.response, (ahead.size, 3, 3))
        if ahead.size < 2 or ahead[0] != 0 or np.any(np.diff(ahead) <= 0):
            raise ControlError("ahead_s: expected ≥ 2 increasing times from 0")

    @property
    def window_s(self) -> float:
        """How long before the grasp the response is known [s]."""
        return float(self.ahead_s[-1])

    def at(self, ahead: float) -> np.ndarray:
        """M (3, 3) for a shift asked ``ahead`` [s] before the grasp, linearly interpolated;
        zero at or after the grasp, the earliest known value before the window."""
        if ahead <= 0:
            return np.zeros((3, 3))
        ahead = min(ahead, self.window_s)
        i = min(int(np.searchsorted(self.ahead_s, ahead, side="right")) - 1, self.ahead_s.size - 2)
        w = (ahead - self.ahead_s[i]) / (self.ahead_s[i + 1] - self.ahead_s[i])
        return (1 - w) * self.response[i] + w * self.response[i + 1]


def _rod_end_jacobian() -> ca.Function:
    angles = ca.SX.sym("angles", 2)
    return ca.Function("dq", [angles], [ca.jacobian(rod_direction(angles[0], angles[1]), angles)])


_DQ = _rod_end_jacobian()


def _taylor_exponential(matrices: np.ndarray) -> np.ndarray:
    """exp(X) ≈ I + X + X²/2 + X³/6 + X⁴/24 for a batch (n, m, m) of X of norm ≲ 0.5.

    SciPy's ``expm`` is exact but takes ~8 ms per interval here (the loop's fast modes force a
    high Padé degree with squaring). On 5 ms intervals the fastest closed-loop mode,
    ~100 rad/s, gives ‖X‖ ≈ 0.5, inside the polynomial's region of stability, and the
    response agrees with the one on the controller's 2 ms ticks to ~1e-5.
    """
    identity = np.eye(matrices.shape[-1])
    result = identity + matrices / 4
    for order in (3, 2, 1):
        result = identity + matrices @ result / order
    return result


def shift_response(
    reference: Reference,
    schedule: GainSchedule,
    linearization: Linearization,
    *,
    grasp_time: float,
    cup_along_rod_m: float = 0.0,
    window_s: float = 2.5,
    step_s: float = 0.005,
    bandwidth: float = SHIFT_BANDWIDTH_RAD_S,
) -> ShiftResponse:
    """M(τ) over the last ``window_s`` [s] before the grasp at ``grasp_time`` [s] (module
    docstring) for the point ``cup_along_rod_m`` [m] beyond the rod end along the rod (c),
    on a grid of at most ``step_s`` [s], for a filter of natural frequency ``bandwidth``.

    ``grasp_time`` is the plan's grasp node, where the cup must be at the loop: at or before
    the reference's mass switch, which a plan puts one stage later (m_L follows κ at a
    stage's start, and κ falls after the grasp node).

    Raises
    ------
    ControlError
        If the reference has no grasp, the grasp lies after its mass switch, or the window
        or step is not positive.
    """
    switch = reference.grasp_time
    if switch is None:
        raise ControlError("shift_response: the reference has no grasp")
    grasp = float(grasp_time)
    if not reference.start_time < grasp <= switch:
        raise ControlError(
            f"shift_response: grasp at {grasp} s outside the reference's first segment "
            f"({reference.start_time}, {switch}] s"
        )
    if not (window_s > 0 and step_s > 0 and bandwidth > 0):
        raise ControlError("shift_response: window_s, step_s and bandwidth must be > 0")
    start = max(reference.start_time, grasp - window_s)
    grid = segment_grid(start, grasp, step_s)
    midpoints = 0.5 * (grid[:-1] + grid[1:])
    a, b = linearization.along_many(reference, midpoints, 0)
    before = schedule.times < switch  # the schedule's samples of the first segment
    before[np.flatnonzero(schedule.times == switch)[:1]] = True  # K at the switch's left
    bk = b @ interpolate_samples(schedule.times[before], schedule.gains[before], midpoints)
    closed = np.zeros((midpoints.size, _N_AUGMENTED, _N_AUGMENTED))
    closed[:, :N_STATE, :N_STATE] = a - bk
    closed[:, :N_STATE, N_STATE : N_STATE + 3] = bk[:, :, 0:3]
    closed[:, :N_STATE, N_STATE + 3 : N_STATE + 6] = bk[:, :, 3:6]
    shift, rate, asked = (slice(N_STATE + 3 * i, N_STATE + 3 * i + 3) for i in range(3))
    closed[:, shift, rate] = np.eye(3)
    closed[:, rate, shift] = -(bandwidth**2) * np.eye(3)
    closed[:, rate, rate] = -2 * bandwidth * np.eye(3)
    closed[:, rate, asked] = bandwidth**2 * np.eye(3)
    steps = _taylor_exponential(closed * np.diff(grid)[:, None, None])
    at_grasp = reference.state(np.nextafter(grasp, -np.inf), 0)
    adjoint = np.zeros((_N_AUGMENTED, 3))
    adjoint[0:3] = np.eye(3)
    lever = reference.rod_length + cup_along_rod_m
    adjoint[_ROD_ANGLES] = lever * np.asarray(_DQ(at_grasp[_ROD_ANGLES])).T
    response = [adjoint[asked].T.copy()]
    for transition in steps[::-1]:
        adjoint = transition.T @ adjoint
        response.append(adjoint[asked].T.copy())
    return ShiftResponse(grasp - grid[::-1], np.array(response))
