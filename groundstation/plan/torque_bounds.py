"""The planner's bounds on the body torque τ: what the four rotors give about each axis
around the unloaded hover (:func:`torque_limits`), the torque inputs' bounds of the OCP
(:mod:`groundstation.plan.transcription`)."""

from functools import lru_cache

import numpy as np

from groundstation.model.params import AerialManipulator
from groundstation.model.rotors import RotorLimits, allocation_matrix


@lru_cache(maxsize=16)
def torque_limits(
    params: AerialManipulator, rotor_thrust_max: float = RotorLimits().thrust_max
) -> tuple[float, float, float]:
    """Per-axis bounds on |τ| [N m] for the planner: what the rotors give around hover.

    For each body axis, the largest torque the four rotors can produce about it alone while
    they still carry the unloaded hover thrust F_h = (m + m_hook)·g, each rotor within
    [0, ``rotor_thrust_max``] (a linear program in the rotor thrusts, through the mixer's
    allocation matrix :func:`~groundstation.model.rotors.allocation_matrix`: arm
    lengths 0.074/0.091 m in x and 0.087 m in y, yaw torque 0.005954 m per newton, lab §1),
    the smaller of its two directions, and never more than ``params.limits.torque_max``
    (0.3 N m, the torque range of the authors' 1-DoF model, lab §1). The unloaded hover is
    the smaller thrust, so the bound holds with the payload too. With the default
    parameters: roll ≈ 0.47 → 0.3, pitch ≈ 0.45 → 0.3, and yaw ≈ 0.032 N m, the one that
    binds: a yaw torque moves thrust from one diagonal pair to the other, no rotor can go
    below zero, and the asymmetric frame keeps the pairs from carrying it all (k·F_h would be
    0.036 N m). Each bound is for that axis alone (roll and yaw at
    their bounds together may exceed what the rotors give); the firmware saturates the rest.
    """
    from scipy.optimize import linprog

    allocation = allocation_matrix(params.quadrotor)
    hover = params.hover_thrust(params.hook.hook_mass)
    limits = []
    for axis in range(1, 4):
        others = [row for row in range(1, 4) if row != axis]
        equality = allocation[[0, *others]]
        target = np.array([hover, 0.0, 0.0])
        reach = []
        for sign in (1.0, -1.0):
            result = linprog(
                -sign * allocation[axis],
                A_eq=equality,
                b_eq=target,
                bounds=[(0.0, rotor_thrust_max)] * 4,
                method="highs",
            )
            reach.append(-result.fun if result.success else 0.0)
        limits.append(min(min(reach), params.limits.torque_max[axis - 1]))
    return tuple(float(v) for v in limits)
