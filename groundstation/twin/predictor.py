"""The digital twin's payload forecast (paper Sec. III-A, lab §8).

From a measured state of car, dolly, trailer and payload (poses and velocities, as a motion
capture system gives them), the known path and the terrain known so far, the twin runs its
own copy of the world with the UGV's controller in the loop and returns a
:class:`~groundstation.plan.forecast.PayloadForecast` of the loop's ring centre (the point
the hook must hit, lab §3.3) on the planner's time grid.

Restoring the multibody state from poses (lab §16 pitfall 17: nothing frozen, the car not
started from rest):

- chassis and payload free joints: pose and velocity as measured;
- hitch ball joint, dolly pitch hinge and turntable from the car's and the trailer's poses
  alone: the drawbar runs from the hitch on the car to the trailer's origin (which the
  dolly shares), the dolly has the trailer's z axis and the drawbar's y axis; rates from
  the trailer's angular velocity and the hitch's velocity relative to the trailer;
- wheel spin: each wheel rolls without slip at the speed of its centre; steering knuckles at
  the Ackermann angles of the steering in effect (given, or estimated from the yaw rate);
- a vehicle whose wheels would start inside the known ground (terrain the mocap's car has
  not met yet, mocap error) is lifted clear of it
  (:meth:`~groundstation.twin.world.World.lift_clear`).

The twin's model is the world's made lighter (:class:`PredictionModel`: sphere tyres, a
plane while the known ground is all flat), stepped at 25/3 ms.

Optional white Gaussian noise on the measured state (seeded) tests robustness as the paper
does.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from time import perf_counter, process_time

import mujoco
import numpy as np

from groundstation.errors import ConfigError, ShapeError
from groundstation.plan.forecast import PayloadForecast
from groundstation.twin.bodies import Collision
from groundstation.twin.parts_ugv import ackermann, payload_part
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


TYRES = ("sphere", "cylinder")
PAYLOADS = ("fixed", "free")
CONES = ("elliptic", "pyramidal")


@dataclass(frozen=True)
class PredictionModel:
    """How the twin's MuJoCo model is lighter than the world it predicts.

    The twin runs the world's parts (:func:`~groundstation.twin.world.build_spec`) with these
    changes; :meth:`full` keeps the world's model. ``groundstation bench twin`` measures what
    each costs in forecast error against the world and what it saves in time.

    Attributes
    ----------
    tyres : str
        ``"sphere"``: each tyre a sphere of the wheel's radius (one contact point, and a
        cheap collision with the height field's prisms); ``"cylinder"``: the world's tyres.
    payload : str
        ``"free"``: on its free joint, standing on the plate by contact, as in the world;
        ``"fixed"``: riding on the trailer where it was measured, as part of the rear frame
        (six degrees of freedom and the box contacts fewer, 1.3–1.5x faster on rough ground,
        but it cannot slide or rock on the plate, which on some rough terrains it does by
        5–10 cm in 10 s: forecast errors of 8 cm where the free payload gives 3 cm).
    flat_plane : bool
        While no terrain part is known, the tyres roll on a plane at z = 0 instead of the
        flat height field (the same ground, a far cheaper collision).
    cone : str
        Friction cone of the contacts: ``"elliptic"`` (the world's) or ``"pyramidal"``
        (1.3x faster, but on rough ground the forecast errors double).
    tyre_condim : int
        Contact dimensionality of the tyres: 6 (the world's: sliding, torsional and rolling
        friction) or 3 (sliding friction only: 1.3x faster on rough ground, 0.5 cm more
        error there).
    """

    tyres: str = "sphere"
    payload: str = "free"
    flat_plane: bool = True
    cone: str = "elliptic"
    tyre_condim: int = 3

    def __post_init__(self) -> None:
        if self.tyres not in TYRES:
            raise ConfigError(f"PredictionModel.tyres must be one of {TYRES}, got {self.tyres!r}")
        if self.tyre_condim not in (3, 6):
            raise ConfigError(
                f"PredictionModel.tyre_condim must be 3 or 6, got {self.tyre_condim!r}"
            )
        if self.cone not in CONES:
            raise ConfigError(f"PredictionModel.cone must be one of {CONES}, got {self.cone!r}")
        if self.payload not in PAYLOADS:
            raise ConfigError(
                f"PredictionModel.payload must be one of {PAYLOADS}, got {self.payload!r}"
            )

    @classmethod
    def full(cls) -> PredictionModel:
        """The world's own model."""
        return cls(
            tyres="cylinder", payload="free", flat_plane=False, cone="elliptic", tyre_condim=6
        )

    def edit(self, world: WorldConfig):
        """The ``MjSpec`` edit that makes the world's spec this model (for :class:`World`)."""

        def edit(spec: mujoco.MjSpec) -> None:
            if self.cone == "pyramidal":
                spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
            for geom in spec.geoms:
                if geom.name.startswith(UGV + "tyre_"):
                    geom.condim = self.tyre_condim
            if self.tyres == "sphere":
                for geom in spec.geoms:
                    if geom.name.startswith(UGV + "tyre_"):
                        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
                        geom.size = [geom.size[0], 0.0, 0.0]
                        geom.fromto = np.full(6, np.nan)
            if self.payload == "fixed":
                spec.delete(spec.body(LOAD + "body"))
                part = payload_part(world.payload, world.contact)
                part.delete(part.joint("free"))
                shell = part.geom("shell")
                shell.conaffinity = int(shell.conaffinity) & ~int(Collision.TERRAIN)
                frame = spec.body(UGV + "trailer").add_frame()
                spec.attach(part, prefix=LOAD, frame=frame)

        return edit


@dataclass(frozen=True)
class PredictorConfig:
    """How the twin simulates.

    Attributes
    ----------
    timestep : float
        Physics step of the twin [s] (the authors' predictor: 5 ms, lab §8; ours 25/3 ms,
        three steps per 25 ms control period: with the default :class:`PredictionModel` it
        forecasts the world at 1 ms 10 s ahead within 1 cm on flat ground and about 3 cm on
        rough terrain at 0.5 m/s, against 0.4 cm and 1–2.5 cm for the world's own model at
        5 ms, three to four times faster; ``groundstation bench twin`` prints the table).
    grid_step : float
        Spacing of the forecast [s] (the planner's h = 0.05 s).
    smoothing_passes : int
        Passes of a [0.3, 0.4, 0.3] kernel over the velocity (lab §8 uses ten).
    world : WorldConfig
        Parameters of the twin's world (the drone and probe are left out).
    model : PredictionModel
        How the twin's model is lighter than the world's.
    """

    timestep: float = 0.025 / 3
    grid_step: float = 0.05
    smoothing_passes: int = 10
    world: WorldConfig = field(default_factory=WorldConfig)
    model: PredictionModel = field(default_factory=PredictionModel)

    def __post_init__(self) -> None:
        if not 0 < self.timestep <= 0.0125:
            raise ConfigError(
                f"PredictorConfig.timestep must be in (0, 0.0125] s, got {self.timestep!r}"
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
        self.world = World(wc, self.terrain, self.config.model.edit(wc))
        model = self.world.model
        self._terrain_geom = model.geom("terrain").id
        self._ground_geom = model.geom("ground").id
        self._terrain_collision = (
            int(model.geom_contype[self._terrain_geom]),
            int(model.geom_conaffinity[self._terrain_geom]),
        )
        self._ground_z = float(model.geom_pos[self._ground_geom, 2])
        self._load = model.body(LOAD + "body").id
        self._fixed_payload = self.config.model.payload == "fixed"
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
        plane = self.config.model.flat_plane and not self.terrain.revealed
        t = self._terrain_geom
        model.geom_contype[t], model.geom_conaffinity[t] = (
            (0, 0) if plane else self._terrain_collision
        )
        model.geom_pos[self._ground_geom, 2] = 0.0 if plane else self._ground_z

        def set_free(joint: str, b: BodyMeasurement) -> None:
            j = model.joint(joint)
            qa, va = j.qposadr[0], j.dofadr[0]
            quat = np.asarray(b.quaternion, dtype=float)
            data.qpos[qa : qa + 3] = b.position
            data.qpos[qa + 3 : qa + 7] = quat / np.linalg.norm(quat)
            data.qvel[va : va + 3] = b.velocity
            data.qvel[va + 3 : va + 6] = b.rotation.T @ b.angular_velocity

        set_free(UGV + "free", m.car)
        if self._fixed_payload:
            # The payload's pose in the rear frame, as measured; the body is the rear frame's.
            rt = m.trailer.rotation
            model.body_pos[self._load] = rt.T @ (m.payload.position - m.trailer.position)
            quat_t, quat_rel = np.zeros(4), np.zeros(4)
            mujoco.mju_mat2Quat(quat_t, rt.reshape(-1))
            mujoco.mju_negQuat(quat_t, quat_t)
            quat_p = np.asarray(m.payload.quaternion, dtype=float)
            mujoco.mju_mulQuat(quat_rel, quat_t, quat_p / np.linalg.norm(quat_p))
            model.body_quat[self._load] = quat_rel
        else:
            set_free(LOAD + "free", m.payload)
        self._restore_trailer(m)
        # Knuckles at the Ackermann angles of the steering in effect; then each wheel rolls
        # without slip at the speed of its centre along its heading.
        car = self.world.config.car
        left, right = ackermann(self._steer(m), car)
        data.joint(UGV + "steer_fl").qpos[0] = left
        data.joint(UGV + "steer_fr").qpos[0] = right
        mujoco.mj_forward(model, data)
        vel = np.zeros(6)
        for name, radius in self._wheels:
            body = model.body(f"{UGV}wheel_{name}").id
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, body, vel, 0)
            heading = data.xmat[body].reshape(3, 3)[:, 0]  # spin angles are 0 after reset
            data.joint(f"{UGV}spin_{name}").qvel[0] = float(vel[3:] @ heading) / radius
        # Wheels inside the known ground (a terrain part the mocap's car has not met yet,
        # mocap error) would stick or launch the car: lift it clear.
        self.world.lift_clear(tolerance=0.005)

    def _steer(self, m: UgvMeasurement) -> float:
        """The steering in effect: the measurement's, or (``None``) the kinematic bicycle's
        δ = atan(W·r/v) from the car's yaw rate r and speed v."""
        if m.steer is not None:
            return float(m.steer)
        rc = m.car.rotation
        v = float(m.car.velocity @ rc[:, 0])
        if v < 0.05:
            return 0.0
        r = float(m.car.angular_velocity @ rc[:, 2])
        limit = self._controller.gains.steer_max
        return float(np.clip(np.arctan(self.world.config.car.wheelbase * r / v), -limit, limit))

    def _restore_trailer(self, m: UgvMeasurement) -> None:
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
        model, data = self.world.model, self.world.data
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
        controller.reset(world.car_state(), measurement.reference_lead, self._steer(measurement))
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
    cpu_time : float
        Processor time of the same call [s] (less disturbed by other processes on a shared
        machine than the wall clock).
    """

    horizon: float
    wall_time: float
    timestep: float
    cpu_time: float = float("nan")

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.horizon / self.wall_time

    @property
    def cpu_real_time_factor(self) -> float:
        """Simulated seconds per second of processor time."""
        return self.horizon / self.cpu_time


def _driven_world(speed: float, terrain_seed: int | None, settle: float, timestep: float = 0.001):
    """The world with the UGV following the paperclip for ``settle`` seconds, all terrain known."""
    terrain = None if terrain_seed is None else Terrain(seed=terrain_seed)
    world = World(
        WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2, timestep=timestep), terrain
    )
    if terrain is not None:
        for part in range(terrain.n_parts):
            world.reveal(part)
    controller = UgvController(paperclip(), speed)
    _run(world, controller, settle)
    return world, controller


def _run(world: World, controller: UgvController, duration: float, record: list | None = None):
    steps = round(controller.period / world.model.opt.timestep)
    for _ in range(round(duration / controller.period)):
        cmd = controller.update(world.car_state())
        world.set_ugv_command(cmd.steer, cmd.duty)
        world.step(steps)
        if record is not None:
            record.append(world.data.site(LOAD + "ring_centre").xpos.copy())


def benchmark_twin(
    horizon: float = 17.0,
    speed: float = 0.8,
    config: PredictorConfig | None = None,
    terrain_seed: int | None = None,
) -> TwinBenchmark:
    """Time one forecast of ``horizon`` seconds from a UGV driving the paperclip.

    On flat ground, or on the rough terrain of ``terrain_seed`` with every part known. The
    paper's budget is a 17 s horizon; DESIGN.md asks for at least 100x real time."""
    world, controller = _driven_world(speed, terrain_seed, 2.0, timestep=0.0025)
    terrain = None if terrain_seed is None else world.terrain
    twin = PayloadPredictor(paperclip(), speed, config, terrain)
    measurement = measure(world, controller)
    wall, cpu = perf_counter(), process_time()
    twin.predict(measurement, horizon)
    cpu, wall = process_time() - cpu, perf_counter() - wall
    return TwinBenchmark(horizon, wall, twin.config.timestep, cpu)


def forecast_errors(
    configs: dict[str, PredictorConfig],
    speed: float,
    terrain_seed: int | None = None,
    starts: int = 3,
    horizon: float = 10.0,
    settle: float = 6.0,
    spacing: float = 3.0,
) -> dict[str, list[float]]:
    """Largest forecast error of each twin against the world at 1 ms [m], per start.

    The world drives the paperclip at ``speed`` on flat ground or on the rough terrain of
    ``terrain_seed`` (all of it known); after ``settle`` seconds and then every ``spacing``
    seconds each twin forecasts ``horizon`` seconds from the world's true state, and the
    forecast ring centre is compared with the world's over the whole horizon."""
    world, controller = _driven_world(speed, terrain_seed, settle)
    terrain = None if terrain_seed is None else world.terrain
    twins = {name: PayloadPredictor(paperclip(), speed, c, terrain) for name, c in configs.items()}
    errors: dict[str, list[float]] = {name: [] for name in configs}
    for start in range(starts):
        if start:
            _run(world, controller, spacing)
        measurement = measure(world, controller)
        record = [world.data.site(LOAD + "ring_centre").xpos.copy()]
        _run(world, controller, horizon, record)
        for name, twin in twins.items():
            forecast = twin.predict(measurement, horizon)
            truth = np.array(record)[:: round(twin.config.grid_step / controller.period)]
            n = min(len(truth), len(forecast.position))
            errors[name].append(
                float(np.linalg.norm(forecast.position[:n] - truth[:n], axis=1).max())
            )
    return errors
