"""The quadrotor's four rotors: their thrust limit, where they sit, and the allocation.

The allocation maps the rotor thrusts f [N] to the body wrench u = [F, τ_x, τ_y, τ_z] the
model's dynamics take (eq. 1); the firmware's mixer inverts it (``hg_mix`` of the onboard
core, :class:`sim_bridge.onboard_core.CoreMixer`). Rotors in mixer order, with
x_front, x_rear, y, z from :class:`~groundstation.model.params.Quadrotor` (lab §1):

====  ===========  ==================================  ==========
index name         position [m; body]                  yaw sign
====  ===========  ==================================  ==========
0     ``fl``       (+x_front, +y, z)                   −1
1     ``fr``       (+x_front, −y, z)                   +1
2     ``rr``       (−x_rear, −y, z)                    −1
3     ``rl``       (−x_rear, +y, z)                    +1
====  ===========  ==================================  ==========
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.errors import ConfigError
from groundstation.model.params import Quadrotor


@dataclass(frozen=True)
class RotorLimits:
    """Thrust range of each of the four rotors (lab §1)."""

    thrust_max: float = 15.0
    """Greatest thrust of one rotor [N] (lab §1, the authors' sim)."""

    def __post_init__(self) -> None:
        if not self.thrust_max > 0:
            raise ConfigError(f"RotorLimits.thrust_max must be positive, got {self.thrust_max!r}")


ROTOR_NAMES = ("fl", "fr", "rr", "rl")
"""Rotor names in mixer order."""
YAW_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])
"""Sign of each rotor's reaction yaw torque per unit thrust."""


def rotor_positions(quad: Quadrotor) -> np.ndarray:
    """Rotor positions in the body frame [m], shape (4, 3), in mixer order (lab §1)."""
    xf, xr, y, z = quad.rotor_x_front, quad.rotor_x_rear, quad.rotor_y, quad.rotor_z
    return np.array([[xf, y, z], [xf, -y, z], [-xr, -y, z], [-xr, y, z]])


def allocation_matrix(quad: Quadrotor) -> np.ndarray:
    """Map from rotor thrusts f [N] to u = [F, τ_x, τ_y, τ_z] [N, N m], shape (4, 4).

    F = Σ f_i, τ_x = Σ y_i f_i, τ_y = −Σ x_i f_i, τ_z = Σ s_i k f_i, with (x_i, y_i) the rotor
    positions, s_i the yaw signs and k = ``quad.yaw_torque_per_thrust``. The rotors' height
    above the CoM adds no torque because each thrust is parallel to body z.
    """
    p = rotor_positions(quad)
    return np.vstack([np.ones(4), p[:, 1], -p[:, 0], YAW_SIGNS * quad.yaw_torque_per_thrust])
