"""The fake firmware's hover gain (for :mod:`.firmware`): the constant LQR gain that
holds HOVER and LAND set points, one continuous ARE per load mass and yaw."""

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
