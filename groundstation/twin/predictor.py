"""The digital twin's payload forecast (paper Sec. III-A, lab §8).

From a measured state of car, dolly, trailer and payload (poses and velocities, as a motion
capture system gives them), the known path and the terrain known so far, the twin runs its
own copy of the world with the UGV's controller in the loop and returns a
:class:`~groundstation.plan.forecast.PayloadForecast` of the loop's ring centre (the point
the hook must hit, lab §3.3) on the planner's time grid.

Restoring the multibody state from poses (lab §16 pitfall 17: nothing frozen, the car not
started from rest):

- chassis and payload free joints: pose and velocity as measured;
- hitch ball joint and dolly pitch hinge: the drawbar runs from the hitch on the car to the
  dolly, and shares the dolly's y axis; rates from the relative velocities;
- turntable: the trailer's yaw relative to the dolly, and its rate;
- wheel spin: each wheel rolls without slip at the speed of its centre; steering knuckles at
  the Ackermann angles of the last steering command.

Optional white Gaussian noise on the measured state (seeded) tests robustness as the paper
does.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from time import perf_counter

import mujoco
import numpy as np

from groundstation.errors import ConfigError, ShapeError
from groundstation.plan.forecast import PayloadForecast
from groundstation.twin.parts_ugv import ackermann
from groundstation.twin.path import ClosedPath, paperclip
from groundstation.twin.terrain import Terrain
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import LOAD, UGV, World, WorldConfig, quat_yaw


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
        The chassis, the dolly (front axle), the trailer's rear frame and the payload.
    steer : float
        Steering command in effect [rad].
    reference_lead : float
        The path controller's reference ahead of the car, s_ref − s [m].
    """

    car: BodyMeasurement
    dolly: BodyMeasurement
    trailer: BodyMeasurement
    payload: BodyMeasurement
    steer: float = 0.0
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
        steer=0.0 if controller is None else controller.steer,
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


@dataclass(frozen=True)
class PredictorConfig:
    """How the twin simulates.

    Attributes
    ----------
    timestep : float
        Physics step of the twin [s] (the authors' predictor: 5 ms, lab §8).
    grid_step : float
        Spacing of the forecast [s] (the planner's h = 0.05 s).
    smoothing_passes : int
        Passes of a [0.3, 0.4, 0.3] kernel over the velocity (lab §8 uses ten).
    world : WorldConfig
        Parameters of the twin's world (the drone and probe are left out).
    """

    timestep: float = 0.005
    grid_step: float = 0.05
    smoothing_passes: int = 10
    world: WorldConfig = field(default_factory=WorldConfig)

    def __post_init__(self) -> None:
        if not 0 < self.timestep <= 0.005:
            raise ConfigError(
                f"PredictorConfig.timestep must be in (0, 0.005] s, got {self.timestep!r}"
            )
        if not self.grid_step > 0 or self.smoothing_passes < 0:
            raise ConfigError("PredictorConfig: grid_step > 0 and smoothing_passes >= 0")


class PayloadPredictor:
    """The digital twin: forecasts the payload from a measured UGV state.

    Parameters
    ----------
    path : ClosedPath
        The UGV's reference path.
    speed : float
        Its reference speed [m/s].
    config : PredictorConfig
    terrain : Terrain or None
        The scenario's terrain (only its revealed parts are ever used); ``None`` is flat.
    """

    def __init__(
        self,
        path: ClosedPath,
        speed: float,
        config: PredictorConfig | None = None,
        terrain: Terrain | None = None,
    ) -> None:
        self.path = path
        self.speed = float(speed)
        self.config = config or PredictorConfig()
        wc = replace(
            self.config.world, drone_position=None, hook_probe=False, timestep=self.config.timestep
        )
        self.terrain = terrain or Terrain(seed=None)
        self.world = World(wc, self.terrain)
        self._controller = UgvController(path, speed, wc.car)
        period = self._controller.period
        self._substeps = round(period / self.config.timestep)
        if abs(self._substeps * self.config.timestep - period) > 1e-9:
            raise ConfigError(f"timestep must divide the control period {period} s")
        ratio = self.config.grid_step / period
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(f"grid_step must be a multiple of the control period {period} s")
        self._per_grid = round(ratio)
        r_car, r_trailer = wc.car.wheel_radius, wc.trailer.wheel_radius
        self._wheels = [(n, r_car) for n in ("fl", "fr", "rl", "rr")] + [
            (n, r_trailer) for n in ("tfl", "tfr", "trl", "trr")
        ]

    def _restore(self, m: UgvMeasurement) -> None:
        """Write the measured state into the twin's MuJoCo data."""
        model, data = self.world.model, self.world.data
        mujoco.mj_resetData(model, data)
        self.terrain.apply(model)

        def set_free(joint: str, b: BodyMeasurement) -> None:
            j = model.joint(joint)
            qa, va = j.qposadr[0], j.dofadr[0]
            quat = np.asarray(b.quaternion, dtype=float)
            data.qpos[qa : qa + 3] = b.position
            data.qpos[qa + 3 : qa + 7] = quat / np.linalg.norm(quat)
            data.qvel[va : va + 3] = b.velocity
            data.qvel[va + 3 : va + 6] = b.rotation.T @ b.angular_velocity

        set_free(UGV + "free", m.car)
        set_free(LOAD + "free", m.payload)
        self._restore_drawbar(m)
        # Turntable: trailer yaw relative to the dolly.
        rd = m.dolly.rotation
        rt = rd.T @ m.trailer.rotation
        data.joint(UGV + "turntable").qpos[0] = np.arctan2(rt[1, 0], rt[0, 0])
        data.joint(UGV + "turntable").qvel[0] = (
            rd.T @ (m.trailer.angular_velocity - m.dolly.angular_velocity)
        )[2]
        # Knuckles at the Ackermann angles of the last command; then each wheel rolls without
        # slip at the speed of its centre along its heading.
        car = self.world.config.car
        left, right = ackermann(m.steer, car)
        data.joint(UGV + "steer_fl").qpos[0] = left
        data.joint(UGV + "steer_fr").qpos[0] = right
        mujoco.mj_forward(model, data)
        vel = np.zeros(6)
        for name, radius in self._wheels:
            body = model.body(f"{UGV}wheel_{name}").id
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, body, vel, 0)
            heading = data.xmat[body].reshape(3, 3)[:, 0]  # spin angles are 0 after reset
            data.joint(f"{UGV}spin_{name}").qvel[0] = float(vel[3:] @ heading) / radius
        mujoco.mj_forward(model, data)

    def _restore_drawbar(self, m: UgvMeasurement) -> None:
        """Hitch ball and dolly pitch from the car's and the dolly's poses and velocities.

        The drawbar runs from the hitch on the car to the dolly's origin, so its x axis is
        fixed by those two points; it shares its y axis with the dolly (the pitch hinge's
        axis). Its angular velocity is the part of the dolly's roll rate along x plus the
        rate that turns x, from the two points' relative velocity."""
        model, data = self.world.model, self.world.data
        rc = m.car.rotation
        hitch_local = model.body(UGV + "drawbar").pos
        length = -model.body(UGV + "dolly").pos[0]
        arm = rc @ hitch_local
        hitch = m.car.position + arm
        hitch_vel = m.car.velocity + np.cross(m.car.angular_velocity, arm)
        x = hitch - m.dolly.position
        x /= np.linalg.norm(x)
        rd = m.dolly.rotation
        y = rd[:, 1] - (rd[:, 1] @ x) * x
        y /= np.linalg.norm(y)
        rb = np.column_stack([x, y, np.cross(x, y)])
        omega_perp = np.cross(x, hitch_vel - m.dolly.velocity) / length
        omega_bar = (m.dolly.angular_velocity @ x) * x + omega_perp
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
        data.joint(UGV + "dolly_pitch").qvel[0] = (m.dolly.angular_velocity - omega_bar) @ y

    def predict(
        self,
        measurement: UgvMeasurement,
        horizon: float,
        noise: InitialStateNoise | None = None,
        rng: np.random.Generator | None = None,
    ) -> PayloadForecast:
        """Forecast the ring centre for ``horizon`` seconds on the planner's grid.

        Parameters
        ----------
        measurement : UgvMeasurement
            The state now (forecast time 0).
        horizon : float
            Length of the forecast [s] (rounded up to whole grid steps).
        noise : InitialStateNoise, optional
            Noise added to ``measurement`` first (needs ``rng``).
        rng : numpy.random.Generator, optional

        Returns
        -------
        PayloadForecast
            Times 0, h, 2h, … [s]; ring-centre position [m] and velocity [m/s]; payload
            yaw [rad], unwrapped.
        """
        if not horizon > 0:
            raise ConfigError(f"horizon must be positive, got {horizon!r}")
        if noise is not None:
            if rng is None:
                raise ConfigError("noise needs a seeded rng (numpy.random.Generator)")
            measurement = noise.corrupt(measurement, rng)
        self._restore(measurement)
        world, controller = self.world, self._controller
        controller.reset(world.car_state(), measurement.reference_lead, measurement.steer)
        n_grid = int(np.ceil(horizon / self.config.grid_step - 1e-9))
        ring = world.data.site(LOAD + "ring_centre")
        load = world.data.body(LOAD + "body")
        positions, yaws = [ring.xpos.copy()], [quat_yaw(load.xquat)]
        for _ in range(n_grid * self._per_grid):
            cmd = controller.update(world.car_state())
            world.set_ugv_command(cmd.steer, cmd.duty)
            world.step(self._substeps)
            positions.append(ring.xpos.copy())
            yaws.append(quat_yaw(load.xquat))
        pos = np.array(positions)
        vel = np.gradient(pos, controller.period, axis=0)
        for _ in range(self.config.smoothing_passes):
            inner = 0.3 * vel[:-2] + 0.4 * vel[1:-1] + 0.3 * vel[2:]
            vel = np.vstack([vel[:1], inner, vel[-1:]])
        k = slice(None, None, self._per_grid)
        return PayloadForecast(
            times=np.arange(n_grid + 1) * self.config.grid_step,
            position=pos[k],
            velocity=vel[k],
            yaw=np.unwrap(np.array(yaws))[k],
        )


@dataclass(frozen=True)
class TwinBenchmark:
    """Speed of one forecast (for ``groundstation bench twin``).

    Attributes
    ----------
    horizon : float
        Forecast length [s].
    wall_time : float
        Wall-clock time of :meth:`PayloadPredictor.predict` [s].
    timestep : float
        The twin's physics step [s].
    """

    horizon: float
    wall_time: float
    timestep: float

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.horizon / self.wall_time


def benchmark_twin(
    horizon: float = 17.0, speed: float = 0.8, config: PredictorConfig | None = None
) -> TwinBenchmark:
    """Time one forecast of ``horizon`` seconds from a UGV driving the paperclip on flat ground.

    The paper's budget is a 17 s horizon; DESIGN.md asks for at least 100x real time."""
    path = paperclip()
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2))
    controller = UgvController(path, speed)
    for _ in range(round(2.0 / controller.period)):
        cmd = controller.update(world.car_state())
        world.set_ugv_command(cmd.steer, cmd.duty)
        world.step(round(controller.period / world.model.opt.timestep))
    twin = PayloadPredictor(path, speed, config)
    measurement = measure(world, controller)
    start = perf_counter()
    twin.predict(measurement, horizon)
    return TwinBenchmark(horizon, perf_counter() - start, twin.config.timestep)
