"""Rotations, angles and the rod's geometry on numbers, for the station and the simulator.

Conventions:

- a quaternion is the unit quaternion of the rotation from body to world; every function
  that takes or returns one is told its component ``order``: ``"xyzw"`` (NatNet and
  OptiTrack, the station's tracks) or ``"wxyz"`` (MuJoCo, the fake firmware's estimator);
- roll, pitch, yaw φ, θ, ψ [rad] are the model's, R = R_z(ψ) R_y(θ) R_x(φ) (the symbolic
  form is :func:`groundstation.model.dynamics.rotation_matrix`);
- wrapped angles lie in (−π, π];
- the rod (paper eq. 2): its direction from the joint to the hook is
  q(α, β) = [−cos α sin β, sin α, −cos α cos β] with α, β absolute angles, and the hook is at
  r_L = r + L q. The rod's body z axis points from the hook to the joint, so q = −R_rod e3.
  The planner's CasADi forms are in :mod:`groundstation.model.dynamics`.

These run for every body of every mocap frame and several times per tick of the fake
firmware's 500 Hz loop, on 3- and 4-vectors: components are taken as Python floats and the
arithmetic is written out, because numpy's per-call cost is far above the work. Python's
float operations are the IEEE operations numpy applies element-wise, and norms are
``sqrt(v·v)``, which is what ``np.linalg.norm`` computes, so the written-out arithmetic gives
the bits of the array forms.

``drivers`` imports nothing from ``groundstation`` (it must run without the station) and
needs none of this: its only quaternion code, the MAVLink frame change in
:mod:`drivers.mavlink.protocol`, reorders components and flips their signs. So the module
lives in the station, and ``sim_bridge``, which is built on the station, imports it here.
"""

import math
from typing import Literal

import numpy as np

from groundstation.errors import ConfigError, ModelDomainError, ShapeError

Order = Literal["xyzw", "wxyz"]
"""Component order of a quaternion: scalar last (NatNet) or first (MuJoCo)."""

_TWO_PI = 2 * math.pi


def norm(vector: np.ndarray) -> float:
    """Euclidean length of a float vector, ``sqrt(v·v)`` (``np.linalg.norm``'s value)."""
    return math.sqrt(vector.dot(vector))


def _order_error(order) -> ConfigError:
    return ConfigError(f"quaternion order: expected 'xyzw' or 'wxyz', got {order!r}")


def _xyzw(quaternion, order: Order) -> tuple[float, float, float, float]:
    """x, y, z, w of ``quaternion`` (given in ``order``) as Python floats."""
    a, b, c, d = np.asarray(quaternion, dtype=float).tolist()
    if order == "xyzw":
        return a, b, c, d
    if order == "wxyz":
        return b, c, d, a
    raise _order_error(order)


def _ordered(x: float, y: float, z: float, w: float, order: Order) -> np.ndarray:
    """The quaternion x, y, z, w as an array in ``order``."""
    if order == "xyzw":
        return np.array([x, y, z, w])
    if order == "wxyz":
        return np.array([w, x, y, z])
    raise _order_error(order)


def reorder_quaternion(quaternion, given: Order, wanted: Order) -> np.ndarray:
    """``quaternion`` (4,) with its components put from the ``given`` order into ``wanted``."""
    return _ordered(*_xyzw(quaternion, given), wanted)


def rotation_matrix(quaternion, order: Order) -> np.ndarray:
    """Body-to-world rotation matrix (3, 3) of a unit quaternion."""
    x, y, z, w = _xyzw(quaternion, order)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def roll_pitch_yaw(quaternion, order: Order) -> np.ndarray:
    """(φ, θ, ψ) [rad] of a unit quaternion, R = R_z(ψ) R_y(θ) R_x(φ); θ ∈ [−π/2, π/2]."""
    x, y, z, w = _xyzw(quaternion, order)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(min(max(2 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def yaw_angles(quaternions, order: Order) -> np.ndarray:
    """ψ [rad] of :func:`roll_pitch_yaw` for quaternions (..., 4), element-wise, shape (...)."""
    q = np.asarray(quaternions, dtype=float)
    if order == "xyzw":
        x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    elif order == "wxyz":
        w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    else:
        raise _order_error(order)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def yaw_quaternion(yaw: float, order: Order) -> np.ndarray:
    """The quaternion of a rotation by ``yaw`` [rad] about the world's z axis."""
    return _ordered(0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2), order)


def _product(a, b) -> tuple[float, float, float, float]:
    """Hamilton product a ⊗ b of two x, y, z, w tuples of floats."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quaternion_product(a, b, order: Order) -> np.ndarray:
    """Hamilton product a ⊗ b: the rotation b, then a (both and the result in ``order``)."""
    return _ordered(*_product(_xyzw(a, order), _xyzw(b, order)), order)


def rotation_vector_between(earlier, later, order: Order) -> np.ndarray:
    """Axis times angle [rad, world axes] of the turn from ``earlier`` to ``later``.

    The rotation vector of later ⊗ earlier⁻¹, the shorter way round (an angle ≤ π).
    """
    x, y, z, w = _xyzw(earlier, order)
    x, y, z, w = _product(_xyzw(later, order), (-x, -y, -z, w))
    if not w >= 0:
        x, y, z, w = -x, -y, -z, -w
    axis = np.array([x, y, z])
    sine = norm(axis)
    if sine < 1e-12:
        return 2.0 * axis
    return axis / sine * 2.0 * math.atan2(sine, w)


def quaternion_from_rotation_vector(vector: np.ndarray, order: Order) -> np.ndarray:
    """The unit quaternion of a turn by |v| [rad] about v (3,), world axes."""
    vector = np.asarray(vector, dtype=float)
    angle = norm(vector)
    x, y, z = vector.tolist()
    if angle < 1e-12:
        return _ordered(0.5 * x, 0.5 * y, 0.5 * z, 1.0, order)
    s = math.sin(angle / 2)
    return _ordered(s * x / angle, s * y / angle, s * z / angle, math.cos(angle / 2), order)


def quaternion_from_matrix(matrix: np.ndarray, order: Order) -> np.ndarray:
    """The unit quaternion of a rotation matrix (3, 3) (Shepperd's method)."""
    m = matrix
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = s / 4
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    q = np.array(q)
    q = q / np.linalg.norm(q)
    return q if order == "xyzw" else reorder_quaternion(q, "xyzw", order)


def wrap_angle(angle):
    """``angle`` [rad] wrapped to (−π, π]: a float for a float, else an array of the shape.

    π − ((π − a) mod 2π). Python's float ``%`` is numpy's ``mod`` (``fmod``, then the
    divisor's sign), so a float gives the bits the array form gives, without its ufunc calls.
    """
    if isinstance(angle, float):
        return math.pi - (math.pi - angle) % _TWO_PI
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2 * np.pi)


def rod_direction(alpha: float, beta: float) -> np.ndarray:
    """q = [−cos α sin β, sin α, −cos α cos β] (eq. 2b), the unit vector from the joint to
    the hook [world frame] for the rod angles α, β [rad]."""
    return np.array(
        [-math.cos(alpha) * math.sin(beta), math.sin(alpha), -math.cos(alpha) * math.cos(beta)]
    )


def rod_direction_from_quaternion(quaternion, order: Order) -> np.ndarray:
    """q = −R e3 [world frame] from the rod's orientation (4,), which need not be normalized."""
    q = np.asarray(quaternion, dtype=float)
    if q.shape != (4,) or not np.isfinite(q).all():
        raise ShapeError(f"quaternion: expected (4,) finite values, got {q!r}")
    x, y, z, w = _xyzw(q, order)
    norm2 = w * w + x * x + y * y + z * z
    if not norm2 > 0:
        raise ModelDomainError("quaternion: zero norm, no rotation")
    s = 2.0 / norm2
    third_column = np.array([s * (x * z + w * y), s * (y * z - w * x), 1.0 - s * (x * x + y * y)])
    return -third_column


def rod_angles(direction) -> np.ndarray:
    """[α, β] [rad] of eq. (2b) from the rod direction q (3,) [world frame, any length].

    α = asin(q_y) ∈ [−π/2, π/2], β = atan2(−q_x, −q_z) ∈ (−π, π], with q normalized: the
    inverse of :func:`rod_direction` for |α| < π/2.
    """
    q = np.asarray(direction, dtype=float)
    if q.shape != (3,) or not np.isfinite(q).all():
        raise ShapeError(f"direction: expected (3,) finite values, got {q!r}")
    length = norm(q)
    if not length > 0:
        raise ModelDomainError("direction: zero vector, no rod angles")
    x, y, z = (q / length).tolist()
    return np.array([math.asin(min(max(y, -1.0), 1.0)), math.atan2(-x, -z)])


def hook_position(drone_position, rod_angles_rad, rod_length: float) -> np.ndarray:
    """r_L = r + L q(α, β) (eq. 2a) [m, world] of the drone's position r and [α, β] [rad]."""
    alpha, beta = rod_angles_rad
    return np.asarray(drone_position, dtype=float) + rod_length * rod_direction(alpha, beta)


def hook_positions(drone_positions, rod_angles_rad, rod_length: float) -> np.ndarray:
    """:func:`hook_position` element-wise: r_L = r + L q(α, β) (eq. 2a) of drone positions
    (..., 3) [m, world] and rod angles [α, β] (..., 2) [rad], shape (..., 3).

    The array form for a plan's or a flight's many points (numpy's ``cos`` and ``sin``, so
    not bit for bit :func:`hook_position`'s ``math`` ones).
    """
    angles = np.asarray(rod_angles_rad, dtype=float)
    alpha, beta = angles[..., 0], angles[..., 1]
    q = np.stack(
        [-np.cos(alpha) * np.sin(beta), np.sin(alpha), -np.cos(alpha) * np.cos(beta)], axis=-1
    )
    return np.asarray(drone_positions, dtype=float) + rod_length * q


def hook_cup_position(hook, rod_angles_rad, yaw_rad: float, cup) -> np.ndarray:
    """The hook's cup [m, world] from the rod end ``hook`` [m, world], the rod angles
    [α, β] [rad], the drone's yaw ψ [rad] and the cup's place ``cup`` [m, hook frame]
    (``GraspTask.hook_cup_m``): ``cup[2]`` along the rod from its end, ``cup[0]`` forward
    along the level heading. The numbers-only twin of
    :func:`groundstation.plan.problem.cup_position` (same geometry, no CasADi on the
    mocap path, where it cost 0.2 ms a frame)."""
    heading = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    alpha, beta = rod_angles_rad
    return np.asarray(hook, dtype=float) - cup[2] * rod_direction(alpha, beta) + (cup[0] * heading)
