"""Rotor thrusts for a wrench, for tests that drive the world's actuators directly."""

import numpy as np

from groundstation.model.params import Quadrotor
from groundstation.model.rotors import allocation_matrix


def thrusts_for(u, quad: Quadrotor) -> np.ndarray:
    """The rotor thrusts [N], (4,) or (n, 4), that produce u = [F, τ] (4,) or (n, 4) exactly."""
    return np.linalg.solve(allocation_matrix(quad), np.asarray(u, dtype=float).T).T
