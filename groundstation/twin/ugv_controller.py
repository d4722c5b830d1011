"""Path-following controller of the UGV, after the authors' LPV controller (lab §7).

Decoupled lateral and longitudinal laws with gains scheduled on the speed, run at a fixed rate
(40 Hz in the authors' sim). With e = −z1 the signed lateral error (lab §7; z1 is the deviation
along the path normal, whose side lab §7 leaves open: we take the left, so e > 0 with the car
to the **right** of the path), q its integral, ė its smoothed rate, θ_e the course error
(heading + kinematic slip angle β = atan(tan δ/2) − path heading) and κ the path curvature:

- steering δ = atan(W·κ) − θ_e + k1(v)·q + k2(v)·e + k3(v)·ė, clamped to ±δ_max;
- duty d = (C_m2·v_c/p + C_m3)/C_m1 − k_l1(p)·(s − s_ref) − k_l2(p)·(v − v_c/p),
  clamped to [0, d_max], with s − s_ref clamped to ±``arc_error_limit``,
  p = |cos θ_e / cos β / (1 − κ·z1)| (z1 the left deviation) and v_c the commanded path
  speed, which ramps to v_ref at ``accel``; s_ref advances at v_c; the target speed v_c/p
  is divided by 1 + k_s·max(0, |e| − e_s) (``slow_down``), so a car thrown off the path
  slows down until it regains it.

Changes from lab §7: that speed reduction (ours); the curvature feedforward is the kinematic
atan(W·κ) (W the wheelbase) instead of the bicycle-model term of the authors' code, because
the tyres of the MuJoCo car hardly slip (friction 2.5, lab §4.1); and the heading error
includes the slip angle of the chassis origin (which lies between the axles), without which
the car settles 2.6 cm inside every curve of the paperclip. β is computed from the last
steering command rather than measured, which halves the worst lateral error on rough terrain
at 1 m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation.errors import ConfigError
from groundstation.twin.bodies import Car
from groundstation.twin.path import ClosedPath
from groundstation.twin.world import CarState


def _wrap_angle(a: float) -> float:
    """``a`` [rad] wrapped to [−π, π) by the UGV controller's own arithmetic, not
    :func:`groundstation.geometry.wrap_angle`'s: the twin's forecasts follow it to the bit."""
    return float((a + math.pi) % (2 * math.pi) - math.pi)


def _clip(x: float, limit: float) -> float:
    """``x`` clamped to ±``limit``, as a float."""
    return float(min(max(x, -limit), limit))


def _horner(coefficients: tuple[float, ...], x: float) -> float:
    """The polynomial ``coefficients`` (highest power first, as ``numpy.polyval``) at ``x``."""
    value = 0.0
    for c in coefficients:
        value = value * x + c
    return value


@dataclass(frozen=True)
class LpvGains:
    """Gain polynomials (highest power first, numpy ``polyval`` order) and limits (lab §7)."""

    k1: tuple[float, ...] = (0.00127, -0.00864, 0.0192, 0.0159)
    """Integral gain of the lateral error, in v [rad/(m s)]."""
    k2: tuple[float, ...] = (0.172, -1.17, 2.59, 5.14)
    """Lateral error gain, in v [rad/m] (the authors' sim value)."""
    k3: tuple[float, ...] = (0.00423, 0.0948, 0.463, 0.00936)
    """Lateral error rate gain, in v [rad s/m]."""
    kl1: tuple[float, ...] = (0.0010, -0.0132, 0.4243)
    """Arc-length error gain, in p [1/m]."""
    kl2: tuple[float, ...] = (-0.0044, 0.0563, 0.0959)
    """Speed error gain, in p [s/m]."""
    integral_limit: float = 0.1
    """Clamp of the lateral error integral q [m s]."""
    rate_smoothing: float = 0.5
    """Weight of the new finite difference in the smoothed ė [-]."""
    steer_max: float = 0.5
    """Steering limit [rad]."""
    duty_max: float = 0.25
    """Duty limit [-]; the duty is never negative."""
    slow_down: float = 40.0
    """Speed reduction with the lateral error [1/m] (ours): the duty law aims at
    v_c / p / (1 + slow_down·max(0, |e| − slow_down_from)), so a car thrown off the path by
    bumps in a curve slows down and regains it (the reference keeps going; the arc-length
    clamp bounds the catch-up afterwards). At 1 m/s on rough terrain (16 seeds, one lap
    each) it brings the worst lateral error from 10.3 to 5.3 cm, the mean speed from 1.000 to
    0.989 m/s; at 0.5 and 0.8 m/s it changes nothing measurable (2.8 and 4.7 cm)."""
    slow_down_from: float = 0.04
    """Lateral error below which the speed is not reduced [m] (flat ground stays below it)."""
    arc_error_limit: float = 0.05
    """Clamp of the arc-length error s − s_ref in the duty law [m] (ours: after the car has
    been held back, e.g. by a bump, it catches up by at most k_l1·0.05 duty, about 0.2 m/s,
    instead of racing over rough ground)."""

    def __post_init__(self) -> None:
        if not 0 < self.rate_smoothing <= 1:
            raise ConfigError(f"rate_smoothing must be in (0, 1], got {self.rate_smoothing!r}")
        if not self.steer_max > 0 or not self.duty_max > 0 or not self.integral_limit >= 0:
            raise ConfigError("LpvGains: steer_max, duty_max > 0 and integral_limit >= 0")


@dataclass(frozen=True)
class UgvCommand:
    """One output of the controller.

    Attributes
    ----------
    steer : float
        Bicycle steering angle δ [rad] (positive turns left).
    duty : float
        Drive duty d [-].
    s : float
        Arc length of the car on the path [m].
    lateral_error : float
        Signed lateral error, positive to the left of the path [m].
    """

    steer: float
    duty: float
    s: float
    lateral_error: float


class UgvController:
    """Follow a closed path at a reference speed.

    Parameters
    ----------
    path : ClosedPath
        Reference path.
    speed : float
        Reference path speed v_ref [m/s], > 0.
    car : Car
        Car parameters (wheelbase and drive coefficients).
    gains : LpvGains
    period : float
        Control period [s] (the caller must call :meth:`update` at this rate).
    accel : float
        Ramp rate of the commanded speed from the car's speed at :meth:`reset` to v_ref
        [m/s²].
    """

    def __init__(
        self,
        path: ClosedPath,
        speed: float,
        car: Car | None = None,
        gains: LpvGains | None = None,
        period: float = 1 / 40,
        accel: float = 1.0,
    ) -> None:
        if not speed > 0:
            raise ConfigError(f"reference speed must be positive, got {speed!r}")
        if not period > 0 or not accel > 0:
            raise ConfigError(f"period and accel must be positive, got {period!r}, {accel!r}")
        self.path = path
        self.speed = float(speed)
        self.car = car or Car()
        self.gains = gains or LpvGains()
        self.period = float(period)
        self.accel = float(accel)
        self._s: float | None = None

    def reset(self, state: CarState, reference_lead: float = 0.0, steer: float = 0.0) -> None:
        """Start from ``state``.

        Parameters
        ----------
        state : CarState
        reference_lead : float
            Where the reference starts, ahead of the car's own arc length [m] (0: at the
            car; a twin continuing a running controller passes its :attr:`reference_lead`).
        steer : float
            Steering angle in effect [rad] (for the slip angle of the first step).

        The commanded speed starts at the car's speed (clamped to [0, v_ref]).
        """
        proj = self.path.project(state.position)
        self._s = proj.s
        self._s_ref = proj.s + float(reference_lead)
        self._v_cmd = float(np.clip(state.speed, 0.0, self.speed))
        self._integral = 0.0
        self._e_prev = -proj.lateral_error
        self._e_rate = 0.0
        self._steer = float(steer)

    def update(self, state: CarState) -> UgvCommand:
        """One control step from the car's measured state (call every ``period`` seconds)."""
        if self._s is None:
            self.reset(state)
        g, dt = self.gains, self.period
        proj = self.path.project(state.position, s_guess=self._s)
        self._s = proj.s
        z1 = proj.lateral_error
        e = -z1
        speed = float(state.speed)
        v = max(speed, 1e-3)
        tx, ty = float(proj.tangent[0]), float(proj.tangent[1])
        path_heading = math.atan2(ty, tx)
        # Slip angle of the chassis origin: midway between the axles it is atan(tan δ / 2)
        # even without tyre slip, so the course (heading + slip) must follow the tangent. The
        # kinematic value from the last command is used: a measured one is noisy on bumps.
        slip = math.atan(math.tan(self._steer) / 2)
        theta_e = _wrap_angle(state.yaw + slip - path_heading)
        kappa = proj.curvature

        self._integral = _clip(self._integral + e * dt, g.integral_limit)
        rate = (e - self._e_prev) / dt
        self._e_prev = e
        self._e_rate = g.rate_smoothing * rate + (1 - g.rate_smoothing) * self._e_rate
        steer = (
            math.atan(self.car.wheelbase * kappa)
            - theta_e
            + _horner(g.k1, v) * self._integral
            + _horner(g.k2, v) * e
            + _horner(g.k3, v) * self._e_rate
        )
        steer = _clip(steer, g.steer_max)
        self._steer = steer

        self._v_cmd = min(self.speed, self._v_cmd + self.accel * dt)
        self._s_ref += self._v_cmd * dt
        p = abs(math.cos(theta_e) / math.cos(slip) / (1 - kappa * z1))
        p = min(max(p, 0.5), 1.5)
        length = self.path.length
        ds = (proj.s - self._s_ref + length / 2) % length
        ds = _clip(ds - length / 2, g.arc_error_limit)
        drive = self.car.drive
        v_target = self._v_cmd / p / (1.0 + g.slow_down * max(0.0, abs(e) - g.slow_down_from))
        duty = (
            (drive.c_m2 * v_target + drive.c_m3) / drive.c_m1
            - _horner(g.kl1, p) * ds
            - _horner(g.kl2, p) * (speed - v_target)
        )
        duty = min(max(duty, 0.0), g.duty_max)
        return UgvCommand(steer=steer, duty=duty, s=proj.s, lateral_error=z1)

    def reference_lead(self, position) -> float:
        """s_ref − s(position), the reference's lead over a car at ``position`` [m].

        Parameters
        ----------
        position : array_like
            The car's position now [m; inertial] (the controller's own last projection is up
            to one control period old).
        """
        if self._s is None:
            raise ConfigError("controller not started: call reset() or update() first")
        s = self.path.project(position, s_guess=self._s).s
        half = self.path.length / 2
        return float((self._s_ref - s + half) % self.path.length - half)

    @property
    def steer(self) -> float:
        """The last steering command [rad]."""
        return self._steer if self._s is not None else 0.0

    @property
    def reference_arc_length(self) -> float:
        """Arc length s_ref the reference has reached [m] (not wrapped)."""
        if self._s is None:
            raise ConfigError("controller not started: call reset() or update() first")
        return self._s_ref


@dataclass(frozen=True)
class DriveLog:
    """Samples of a closed-loop drive, one per control step.

    Attributes
    ----------
    time : numpy.ndarray
        [s].
    s : numpy.ndarray
        Arc length of the car on the path [m].
    lateral_error : numpy.ndarray
        Signed lateral error of the chassis origin, positive left [m].
    speed : numpy.ndarray
        Longitudinal speed [m/s].
    payload_tilt : numpy.ndarray
        Angle of the payload's z axis from vertical [rad].
    """

    time: np.ndarray
    s: np.ndarray
    lateral_error: np.ndarray
    speed: np.ndarray
    payload_tilt: np.ndarray


def drive(world, controller: UgvController, duration: float, on_control=None) -> DriveLog:
    """Run ``world`` for ``duration`` [s] with ``controller`` closing the loop.

    The controller runs every ``controller.period`` seconds (a whole number of physics
    steps); ``on_control(world)``, if given, is called before each control step (e.g. to
    reveal terrain).
    """
    steps = round(controller.period / world.model.opt.timestep)
    if steps < 1 or abs(steps * world.model.opt.timestep - controller.period) > 1e-9:
        raise ConfigError(
            f"control period {controller.period} s is not a multiple of the physics step "
            f"{world.model.opt.timestep} s"
        )
    rows = []
    for _ in range(round(duration / controller.period)):
        if on_control is not None:
            on_control(world)
        state = world.car_state()
        cmd = controller.update(state)
        world.set_ugv_command(cmd.steer, cmd.duty)
        rows.append((world.time, cmd.s, cmd.lateral_error, state.speed, world.payload_tilt()))
        world.step(steps)
    a = np.array(rows).reshape(-1, 5)
    return DriveLog(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])
