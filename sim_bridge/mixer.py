"""The fake firmware's mixer priorities and its hover gain (split off :mod:`.firmware`).

:func:`prioritize` runs every tick (500 Hz): the allocation inverse is computed once by the
caller (:class:`~sim_bridge.firmware.DroneFirmware`) and passed in, and the common case (the
rotor thrusts already in range) is decided on the four thrusts as Python floats, without
numpy's reductions, whose call overhead is larger than the work on four numbers.
"""

import numpy as np
from scipy.linalg import solve_continuous_are

from groundstation.control.lqr import Linearization, LqrWeights
from groundstation.model.dynamics import HookedQuadrotor


def hover_gain(
    model: HookedQuadrotor, load_mass: float, yaw: float = 0.0, weights: LqrWeights | None = None
) -> np.ndarray:
    """Constant LQR gain K (4, 16) of the drone-form model linearized at hover with ``yaw``.

    The continuous ARE with 𝒲_Q and 𝒲_R (the paper's weights by default).
    """
    weights = weights or LqrWeights()
    xi = np.zeros(16)
    xi[8] = yaw
    u = np.array([model.params.hover_thrust(load_mass), 0.0, 0.0, 0.0])
    a, b = Linearization(model).jacobians(xi, u, load_mass)
    p = solve_continuous_are(a, b, weights.Q, weights.R)
    return np.linalg.solve(weights.R, b.T @ p)


def _largest_scale(base: np.ndarray, direction: np.ndarray, high: float) -> float:
    """Largest s in [0, 1] with 0 ≤ base + s·direction ≤ high on every rotor (base inside)."""
    scale = 1.0
    for f0, d in zip(base.tolist(), direction.tolist(), strict=True):
        if d > 0 and f0 + d > high:
            scale = min(scale, (high - f0) / d)
        elif d < 0 and f0 + d < 0:
            scale = min(scale, -f0 / d)
    return max(scale, 0.0)


def prioritize(u: np.ndarray, inverse: np.ndarray, thrust_max: float) -> np.ndarray:
    """The rotor thrusts nearest u = [F, τ] the rotors can produce: yaw torque given up
    first, then roll and pitch.

    The rotor thrusts f = A⁻¹u must lie in [0, ``thrust_max``]; a naive per-rotor clip of
    an unreachable yaw torque would change the total thrust (with this frame's yaw
    coefficient a 0.3 N m yaw demand asks for ±12 N of differential thrust). So: the
    total thrust is clipped to [0, 4 f_max]; τ_z is scaled down until the rotors fit; if
    F and τ_z = 0 alone do not fit, τ_x, τ_y are scaled likewise. Returns the rotor
    thrusts f [N] (4,), mixer order: what the firmware sends its motors.

    ``inverse`` is A⁻¹, the inverse of the allocation matrix.
    """
    u = np.array(u, dtype=float)
    u[0] = min(max(u[0], 0.0), 4 * thrust_max)
    wanted = inverse @ u
    # Each comparison is False for NaN, as numpy's elementwise ones are.
    if all(0.0 <= f <= thrust_max for f in wanted.tolist()):
        return wanted  # reachable as it is (yaw may be what keeps a rotor above zero)
    thrust_only = inverse @ np.array([u[0], 0.0, 0.0, 0.0])
    tilt = inverse @ np.array([0.0, u[1], u[2], 0.0])
    s_tilt = _largest_scale(thrust_only, tilt, thrust_max)
    base = thrust_only + s_tilt * tilt
    yaw = inverse @ np.array([0.0, 0.0, 0.0, u[3]])
    s_yaw = _largest_scale(base, yaw, thrust_max) if s_tilt == 1.0 else 0.0
    return np.clip(base + s_yaw * yaw, 0.0, thrust_max)
