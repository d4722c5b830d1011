"""The fake firmware's state estimator: IMU prediction, delayed mocap corrections.

A real drone does not know its state; it estimates it. This one runs at the controller's
rate on what a Crazyflie-class drone has (lab §11, protocols §1.10):

- a gyro (body rates ω [rad/s, body frame]) and an accelerometer (specific force
  f = Rᵀ(a − g) [m/s², body frame]), sampled every tick;
- the drone's external pose (position and orientation), arriving over the radio at tens of
  hertz, some milliseconds old;
- the rod's external pose, gated to ≤ 60 Hz by the radio end, just as old.

Prediction: the attitude quaternion integrates the gyro; position and velocity integrate
the accelerometer rotated by the estimated attitude; the rod angles integrate their rates.
Correction (a fixed-gain observer, the steady state of a Kalman filter): each pose is taken
as a measurement of the state ``latency`` seconds ago (the assumed mocap-plus-radio delay,
lab §16 pitfall 20); the innovation against the estimate stored for that time corrects the
estimate now and the stored history after that time, each by the correction carried
forward through the kinematics (a position correction δp, δv made at t − d is δp + d δv,
δv at t). The rod angles are corrected the same way from α = asin(q_y),
β = atan2(−q_x, −q_z) of the rod direction q = −R_rod e3 (eq. 2b).

All times are the drone clock [s]. Quaternions here are (w, x, y, z); mocap quaternions
arrive as (x, y, z, w) and are converted at :meth:`StateEstimator.drone_pose`. The rotations
and rod angles are :mod:`groundstation.geometry`'s.
"""

from collections import deque
from dataclasses import dataclass

import numpy as np

from groundstation.errors import ConfigError
from groundstation.geometry import (
    norm,
    quaternion_from_rotation_vector,
    quaternion_product,
    reorder_quaternion,
    rod_angles,
    rod_direction_from_quaternion,
    roll_pitch_yaw,
    rotation_matrix,
    rotation_vector_between,
    wrap_angle,
)
from groundstation.model.dynamics import N_STATE

GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravitational acceleration [m/s², inertial frame]."""


@dataclass(frozen=True)
class EstimatorGains:
    """Observer gains and the assumed delay of the external poses."""

    latency: float = 0.008
    """Assumed age of an external pose when it arrives [s]."""
    position: float = 0.25
    """Fraction of a position innovation applied to the position [-]."""
    velocity: float = 4.0
    """Velocity correction per metre of position innovation [1/s]."""
    attitude: float = 0.1
    """Fraction of an attitude innovation applied [-]."""
    rod: float = 0.5
    """Fraction of a rod-angle innovation applied to the angles [-]."""
    rod_rate: float = 12.0
    """Rod-rate correction per radian of angle innovation [1/s]."""
    history: float = 0.25
    """How far back estimates are kept to match delayed poses [s]."""

    def __post_init__(self) -> None:
        for name in ("position", "attitude", "rod"):
            if not 0 < getattr(self, name) <= 1:
                raise ConfigError(f"EstimatorGains.{name}: must lie in (0, 1]")
        for name in ("latency", "velocity", "rod_rate"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"EstimatorGains.{name}: must be ≥ 0")
        if not self.history > self.latency:
            raise ConfigError("EstimatorGains.history: must exceed the latency")


class StateEstimator:
    """The drone's own estimate ξ̂ = [r, ṙ, rpy, ω, α, β, α̇, β̇] (module docstring).

    Parameters
    ----------
    gains
        Observer gains and assumed pose latency.
    """

    def __init__(self, gains: EstimatorGains | None = None) -> None:
        self.gains = gains or EstimatorGains()
        self.time: float | None = None
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.quaternion = np.array([1.0, 0.0, 0.0, 0.0])
        self.rate = np.zeros(3)
        self.rod = np.zeros(2)
        self.rod_rate = np.zeros(2)
        self.initialized = False
        """True once a drone pose with orientation has arrived."""
        self.rod_initialized = False
        self._specific_force = -GRAVITY.copy()
        self._history: deque = deque()

    def state(self) -> np.ndarray:
        """ξ̂ (16,), drone form (eq. 1)."""
        xi = np.empty(N_STATE)
        xi[0:3], xi[3:6] = self.position, self.velocity
        xi[6:9], xi[9:12] = roll_pitch_yaw(self.quaternion, "wxyz"), self.rate
        xi[12:14], xi[14:16] = self.rod, self.rod_rate
        return xi

    def imu(self, gyro, accelerometer) -> None:
        """Latest gyro ω [rad/s] and accelerometer f [m/s²], both (3,) in the body frame."""
        self.rate = np.asarray(gyro, dtype=float).copy()
        self._specific_force = np.asarray(accelerometer, dtype=float).copy()

    def predict(self, time: float) -> None:
        """Integrate the IMU from the last prediction up to ``time`` [s]."""
        if self.time is not None and time > self.time:
            dt = time - self.time
            acceleration = rotation_matrix(self.quaternion, "wxyz") @ self._specific_force + GRAVITY
            self.position = self.position + dt * self.velocity + 0.5 * dt * dt * acceleration
            self.velocity = self.velocity + dt * acceleration
            turn = quaternion_from_rotation_vector(self.rate * dt, "wxyz")
            self.quaternion = quaternion_product(self.quaternion, turn, "wxyz")
            self.quaternion /= norm(self.quaternion)
            self.rod = self.rod + dt * self.rod_rate
        self.time = time if self.time is None else max(time, self.time)
        self._history.append(
            (self.time, self.position, self.velocity, self.quaternion, self.rod, self.rod_rate)
        )
        while self._history and self._history[0][0] < self.time - self.gains.history:
            self._history.popleft()

    def _past(self, time: float):
        """The stored estimate nearest before ``time`` (the oldest one if all are later)."""
        chosen = self._history[0] if self._history else None
        for entry in self._history:
            if entry[0] > time:
                break
            chosen = entry
        return chosen

    def drone_pose(self, position, quaternion_xyzw, time: float) -> None:
        """Correct with the drone's external pose (position [m], quaternion x, y, z, w)."""
        position = np.asarray(position, dtype=float)
        if quaternion_xyzw is None:
            if not self.initialized:
                return
            q_meas = None
        else:
            q_meas = reorder_quaternion(quaternion_xyzw, "xyzw", "wxyz")
            q_meas = q_meas / np.linalg.norm(q_meas)
        if not self.initialized:
            self.position, self.quaternion = position.copy(), q_meas
            self.velocity = np.zeros(3)
            self.initialized = True
            self._history.clear()
            return
        g = self.gains
        measured_at = time - g.latency
        past = self._past(measured_at)
        if past is None:
            return
        t_past, p_past, _, q_past, _, _ = past
        innovation = position - p_past
        dp, dv = g.position * innovation, g.velocity * innovation
        turn = None
        if q_meas is not None:
            attitude_error = rotation_vector_between(q_past, q_meas, "wxyz")
            turn = quaternion_from_rotation_vector(g.attitude * attitude_error, "wxyz")
        self.position = self.position + dp + dv * max(self.time - t_past, 0.0)
        self.velocity = self.velocity + dv
        if turn is not None:
            self.quaternion = quaternion_product(turn, self.quaternion, "wxyz")
        self._history = deque(
            (
                t,
                p + dp + dv * (t - t_past),
                v + dv,
                q if turn is None else quaternion_product(turn, q, "wxyz"),
                r,
                rr,
            )
            for t, p, v, q, r, rr in self._history
            if t >= t_past
        )

    def rod_pose(self, quaternion_xyzw, time: float) -> None:
        """Correct the rod angles with the rod's external orientation (x, y, z, w)."""
        direction = rod_direction_from_quaternion(quaternion_xyzw, "xyzw")
        measured = rod_angles(direction)
        if not self.rod_initialized:
            self.rod, self.rod_rate = measured, np.zeros(2)
            self.rod_initialized = True
            return
        g = self.gains
        past = self._past(time - g.latency)
        if past is None:
            return
        t_past, _, _, _, rod_past, _ = past
        innovation = measured - rod_past
        innovation[1] = wrap_angle(innovation[1])
        da, dr = g.rod * innovation, g.rod_rate * innovation
        self.rod = self.rod + da + dr * max(self.time - t_past, 0.0)
        self.rod_rate = self.rod_rate + dr
        self._history = deque(
            (t, p, v, q, r + da + dr * (t - t_past), rr + dr)
            for t, p, v, q, r, rr in self._history
            if t >= t_past
        )
