"""The measured state of the UGV and its payload, and the twin's multibody state restored
from it (paper Sec. III-A, lab §8).

A motion capture gives poses and velocities of car, trailer and payload (:class:`UgvMeasurement`;
:func:`measure` takes them from a world as a perfect mocap would). :func:`restore_state`
writes them into a twin's MuJoCo data (lab §16 pitfall 17: nothing frozen, the car not
started from rest):

- chassis and payload free joints: pose and velocity as measured;
- hitch ball joint, dolly pitch hinge and turntable from the car's and the trailer's poses
  alone: the drawbar runs from the hitch on the car to the trailer's origin (which the
  dolly shares), the dolly has the trailer's z axis and the drawbar's y axis; rates from
  the trailer's angular velocity and the hitch's velocity relative to the trailer;
- wheel spin: each wheel rolls without slip at the speed of its centre; steering knuckles at
  the Ackermann angles of the steering in effect (given, or estimated from the yaw rate:
  :func:`steer_in_effect`);
- a vehicle whose wheels would start inside the known ground (terrain the mocap's car has
  not met yet, mocap error) is lifted clear of it
  (:meth:`~groundstation.twin.world.World.lift_clear`).

Optional white Gaussian noise on the measured state (:class:`InitialStateNoise`, seeded)
tests robustness as the paper does.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np

from groundstation.errors import ConfigError, ShapeError
from groundstation.twin.parts_ugv import ackermann
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import LOAD, UGV, World

CAR_WHEELS = ("fl", "fr", "rl", "rr")
TRAILER_WHEELS = ("tfl", "tfr", "trl", "trr")


@dataclass(frozen=True)
class BodyMeasurement:
    """Pose and velocity of one rigid body.

    Attributes
    ----------
    position : numpy.ndarray
        Body frame origin [m; inertial], shape (3,).
    quaternion : numpy.ndarray
        Orientation (w, x, y, z), body to inertial, shape (4,).
    velocity : numpy.ndarray
        Velocity of the body frame origin [m/s; inertial], shape (3,).
    angular_velocity : numpy.ndarray
        [rad/s; inertial axes], shape (3,).
    """

    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray

    def __post_init__(self) -> None:
        for name, n in (("position", 3), ("quaternion", 4), ("velocity", 3)):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (n,) or not np.all(np.isfinite(value)):
                raise ShapeError(f"{name}: expected ({n},) finite values, got {value!r}")
        w = np.asarray(self.angular_velocity, dtype=float)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise ShapeError(f"angular_velocity: expected (3,) finite values, got {w!r}")

    @property
    def rotation(self) -> np.ndarray:
        """Rotation matrix, body to inertial, shape (3, 3)."""
        mat = np.zeros(9)
        q = np.asarray(self.quaternion, dtype=float)
        mujoco.mju_quat2Mat(mat, q / np.linalg.norm(q))
        return mat.reshape(3, 3)


@dataclass(frozen=True)
class UgvMeasurement:
    """What the twin is started from.

    Attributes
    ----------
    car, dolly, trailer, payload : BodyMeasurement
        The chassis, the dolly (front axle), the trailer's rear frame and the payload. The
        twin restores the dolly from car and trailer (the joints fix it), so ``dolly`` is
        carried for the record only.
    steer : float or None
        Steering command in effect [rad]; ``None`` (unknown, as from a mocap) estimates it
        from the car's yaw rate and speed (kinematic bicycle).
    reference_lead : float
        The path controller's reference ahead of the car, s_ref − s [m].
    """

    car: BodyMeasurement
    dolly: BodyMeasurement
    trailer: BodyMeasurement
    payload: BodyMeasurement
    steer: float | None = None
    reference_lead: float = 0.0


def _body(world: World, name: str) -> BodyMeasurement:
    model, data = world.model, world.data
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, model.body(name).id, vel, 0)
    b = data.body(name)
    return BodyMeasurement(b.xpos.copy(), b.xquat.copy(), vel[3:].copy(), vel[:3].copy())


def measure(world: World, controller: UgvController | None = None) -> UgvMeasurement:
    """The true state of ``world``'s UGV and payload, as a perfect motion capture gives it.

    Runs ``mj_forward`` on the world first (after ``mj_step`` the body poses in ``data`` are
    one step old); that recomputes derived quantities only, never the state."""
    mujoco.mj_forward(world.model, world.data)
    car = _body(world, UGV + "chassis")
    return UgvMeasurement(
        car=car,
        dolly=_body(world, UGV + "dolly"),
        trailer=_body(world, UGV + "trailer"),
        payload=_body(world, LOAD + "body"),
        steer=None if controller is None else controller.steer,
        reference_lead=0.0 if controller is None else controller.reference_lead(car.position),
    )


@dataclass(frozen=True)
class InitialStateNoise:
    """Standard deviations of white Gaussian noise added to every measured body.

    Attributes
    ----------
    position : float
        [m] on each axis.
    angle : float
        [rad] of a random rotation about each axis.
    velocity : float
        [m/s] on each axis.
    angular_velocity : float
        [rad/s] on each axis.
    """

    position: float = 0.005
    angle: float = 0.01
    velocity: float = 0.02
    angular_velocity: float = 0.05

    def __post_init__(self) -> None:
        for name in ("position", "angle", "velocity", "angular_velocity"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"InitialStateNoise.{name} must be >= 0")

    def corrupt(self, m: UgvMeasurement, rng: np.random.Generator) -> UgvMeasurement:
        """``m`` with noise drawn from ``rng``."""

        def noisy(b: BodyMeasurement) -> BodyMeasurement:
            rotvec = rng.normal(0.0, self.angle, 3)
            quat = np.asarray(b.quaternion, dtype=float).copy()
            mujoco.mju_quatIntegrate(quat, rotvec, 1.0)
            return BodyMeasurement(
                position=b.position + rng.normal(0.0, self.position, 3),
                quaternion=quat,
                velocity=b.velocity + rng.normal(0.0, self.velocity, 3),
                angular_velocity=b.angular_velocity + rng.normal(0.0, self.angular_velocity, 3),
            )

        return replace(
            m,
            car=noisy(m.car),
            dolly=noisy(m.dolly),
            trailer=noisy(m.trailer),
            payload=noisy(m.payload),
        )


def steer_in_effect(m: UgvMeasurement, wheelbase: float, steer_max: float) -> float:
    """The steering in effect [rad]: the measurement's, or (``None``) the kinematic
    bicycle's δ = atan(W·r/v) from the car's yaw rate r and speed v, clamped to ±``steer_max``
    (W the ``wheelbase`` [m])."""
    if m.steer is not None:
        return float(m.steer)
    rc = m.car.rotation
    v = float(m.car.velocity @ rc[:, 0])
    if v < 0.05:
        return 0.0
    r = float(m.car.angular_velocity @ rc[:, 2])
    return float(np.clip(np.arctan(wheelbase * r / v), -steer_max, steer_max))


def restore_state(world: World, m: UgvMeasurement, steer: float, fixed_payload: bool) -> None:
    """Write the measured state into ``world``'s MuJoCo data, just reset (``mj_resetData``:
    wheel spin angles 0).

    Parameters
    ----------
    world : World
        The twin's world.
    m : UgvMeasurement
    steer : float
        Steering in effect [rad] (:func:`steer_in_effect`).
    fixed_payload : bool
        The payload is part of the trailer's rear frame (``PredictionModel(payload="fixed")``):
        its measured pose in the rear frame goes into the model's body pose.
    """
    model, data = world.model, world.data

    def set_free(joint: str, b: BodyMeasurement) -> None:
        j = model.joint(joint)
        qa, va = j.qposadr[0], j.dofadr[0]
        quat = np.asarray(b.quaternion, dtype=float)
        data.qpos[qa : qa + 3] = b.position
        data.qpos[qa + 3 : qa + 7] = quat / np.linalg.norm(quat)
        data.qvel[va : va + 3] = b.velocity
        data.qvel[va + 3 : va + 6] = b.rotation.T @ b.angular_velocity

    set_free(UGV + "free", m.car)
    if fixed_payload:
        load = model.body(LOAD + "body").id
        rt = m.trailer.rotation
        model.body_pos[load] = rt.T @ (m.payload.position - m.trailer.position)
        quat_t, quat_rel = np.zeros(4), np.zeros(4)
        mujoco.mju_mat2Quat(quat_t, rt.reshape(-1))
        mujoco.mju_negQuat(quat_t, quat_t)
        quat_p = np.asarray(m.payload.quaternion, dtype=float)
        mujoco.mju_mulQuat(quat_rel, quat_t, quat_p / np.linalg.norm(quat_p))
        model.body_quat[load] = quat_rel
    else:
        set_free(LOAD + "free", m.payload)
    _restore_trailer(world, m)
    # Knuckles at the Ackermann angles of the steering in effect; then each wheel rolls
    # without slip at the speed of its centre along its heading.
    config = world.config
    left, right = ackermann(steer, config.car)
    data.joint(UGV + "steer_fl").qpos[0] = left
    data.joint(UGV + "steer_fr").qpos[0] = right
    mujoco.mj_forward(model, data)
    vel = np.zeros(6)
    wheels = [(n, config.car.wheel_radius) for n in CAR_WHEELS]
    wheels += [(n, config.trailer.wheel_radius) for n in TRAILER_WHEELS]
    for name, radius in wheels:
        body = model.body(f"{UGV}wheel_{name}").id
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, body, vel, 0)
        heading = data.xmat[body].reshape(3, 3)[:, 0]  # spin angles are 0 after reset
        data.joint(f"{UGV}spin_{name}").qvel[0] = float(vel[3:] @ heading) / radius
    # Wheels inside the known ground (a terrain part the mocap's car has not met yet,
    # mocap error) would stick or launch the car: lift it clear.
    world.lift_clear(tolerance=0.005)


def _restore_trailer(world: World, m: UgvMeasurement) -> None:
    """Hitch ball, dolly pitch and turntable from the car's and the trailer's poses and
    velocities alone.

    The joints fix the dolly: it shares its origin and z axis with the rear frame
    (the turntable turns about that z) and its y axis with the drawbar (the pitch
    hinge), whose x axis runs from the dolly's origin to the hitch on the car. So
    y_dolly ∝ z_trailer × x_bar. The measured dolly is not used: a dolly estimated
    with its x axis along the drawbar (as when the mocap tracks only car and trailer)
    is tilted by the drawbar's pitch on rough ground, and restoring the rear frame from
    it tilts the trailer into the terrain.

    Rates: the drawbar's angular velocity is ω_⊥ (from the hitch's velocity relative to
    the trailer's origin) plus a roll a about x_bar; the trailer's is that plus the
    pitch rate p about y and the turntable rate c about z_trailer, which the measured
    trailer rate fixes (three equations, three unknowns)."""
    model, data = world.model, world.data
    rc = m.car.rotation
    hitch_local = model.body(UGV + "drawbar").pos
    length = -model.body(UGV + "dolly").pos[0]
    arm = rc @ hitch_local
    hitch = m.car.position + arm
    hitch_vel = m.car.velocity + np.cross(m.car.angular_velocity, arm)
    rt = m.trailer.rotation
    x = hitch - m.trailer.position
    x /= np.linalg.norm(x)
    z = rt[:, 2]
    y = np.cross(z, x)
    y /= np.linalg.norm(y)
    rd = np.column_stack([np.cross(y, z), y, z])
    rb = np.column_stack([x, y, np.cross(x, y)])
    omega_perp = np.cross(x, hitch_vel - m.trailer.velocity) / length
    roll, pitch_rate, turn_rate = np.linalg.solve(
        np.column_stack([x, y, z]), m.trailer.angular_velocity - omega_perp
    )
    omega_bar = omega_perp + roll * x
    quat_bar, quat_car = np.zeros(4), np.asarray(m.car.quaternion, dtype=float)
    mujoco.mju_mat2Quat(quat_bar, rb.reshape(-1))
    car_inv, rel = np.zeros(4), np.zeros(4)
    mujoco.mju_negQuat(car_inv, quat_car / np.linalg.norm(quat_car))
    mujoco.mju_mulQuat(rel, car_inv, quat_bar)
    hitch_joint = model.joint(UGV + "hitch")
    qa, va = hitch_joint.qposadr[0], hitch_joint.dofadr[0]
    data.qpos[qa : qa + 4] = rel / np.linalg.norm(rel)
    data.qvel[va : va + 3] = rb.T @ (omega_bar - m.car.angular_velocity)
    pitch = rb.T @ rd
    data.joint(UGV + "dolly_pitch").qpos[0] = np.arctan2(pitch[0, 2], pitch[0, 0])
    data.joint(UGV + "dolly_pitch").qvel[0] = pitch_rate
    turn = rd.T @ rt
    data.joint(UGV + "turntable").qpos[0] = np.arctan2(turn[1, 0], turn[0, 0])
    data.joint(UGV + "turntable").qvel[0] = turn_rate
