"""The composed MuJoCo world: terrain, UGV with trailer, payload and (optionally) the drone.

Parts are attached with name prefixes, so every element is addressed by name:

==========  ==========================================================
prefix      part
==========  ==========================================================
``ugv/``    car and trailer (:func:`~.parts_ugv.car_part`)
``load/``   payload (:func:`~.parts_ugv.payload_part`)
``drone/``  quadrotor with hook rod (:func:`~.parts_quadrotor.quadrotor_part`)
``probe/``  a kinematically driven hook head (:func:`~.parts_quadrotor.hook_probe_part`)
==========  ==========================================================

The terrain's height field and geom are both named ``terrain``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from groundstation.errors import ConfigError
from groundstation.geometry import rotation_matrix, yaw_angles, yaw_quaternion
from groundstation.model.params import HookHead, HookRod, Quadrotor
from groundstation.model.rotors import RotorLimits
from groundstation.twin.bodies import Car, Contact, Payload, Trailer
from groundstation.twin.parts_quadrotor import hook_probe_part, quadrotor_part
from groundstation.twin.parts_ugv import ackermann, car_part, payload_part
from groundstation.twin.terrain import Terrain

UGV = "ugv/"
LOAD = "load/"
DRONE = "drone/"
PROBE = "probe/"


@dataclass(frozen=True)
class WorldConfig:
    """What goes into the world and where it starts.

    Attributes
    ----------
    car_position : tuple of float
        Initial (x, y) of the car's chassis origin [m; inertial].
    car_yaw : float
        Initial heading of car and trailer [rad].
    payload_yaw : float
        Payload yaw relative to the trailer [rad], as lab §8 defines it. Lab §15's scenarios
        use 0, 45° and 135°, given there relative to the car (the same at the start, where
        car and trailer are aligned).
    drone_position : tuple of float or None
        Initial position of the drone's CoM [m; inertial]; ``None`` leaves the drone out.
    hook_probe : bool
        Add a kinematically driven hook head ``probe/`` for tests (:meth:`World.set_probe`).
        Its axes are the payload's initial axes (hook x along payload x).
    timestep : float
        Physics step [s] (1–2 ms).
    """

    car_position: tuple[float, float] = (0.8, 0.0)
    car_yaw: float = np.pi / 2
    payload_yaw: float = 0.0
    drone_position: tuple[float, float, float] | None = None
    hook_probe: bool = False
    timestep: float = 0.001
    car: Car = field(default_factory=Car)
    trailer: Trailer = field(default_factory=Trailer)
    payload: Payload = field(default_factory=Payload)
    quadrotor: Quadrotor = field(default_factory=Quadrotor)
    hook: HookRod = field(default_factory=HookRod)
    head: HookHead = field(default_factory=HookHead)
    rotors: RotorLimits = field(default_factory=RotorLimits)
    contact: Contact = field(default_factory=Contact)

    def __post_init__(self) -> None:
        if not 0 < self.timestep <= 0.0125:
            raise ConfigError(f"timestep must be in (0, 0.0125] s, got {self.timestep!r}")
        if self.drone_position is not None and len(self.drone_position) != 3:
            raise ConfigError(f"drone_position needs 3 values, got {self.drone_position!r}")

    def probe_yaw(self) -> float:
        """Yaw of the hook probe's frame [rad]: the payload's initial yaw."""
        return self.car_yaw + self.payload_yaw

    def seat_offset(self) -> np.ndarray:
        """Payload seat in the car frame on flat ground with the trailer straight [m]."""
        x = -self.car.hitch_x - self.trailer.drawbar_length + self.trailer.payload_x
        z = self.trailer.plate_top_height - self.car.wheel_radius
        return np.array([x, 0.0, z])


@dataclass(frozen=True)
class CarState:
    """The car's planar state as a mocap would give it.

    Attributes
    ----------
    position : numpy.ndarray
        Chassis origin (x, y, z) [m; inertial].
    yaw : float
        Heading [rad].
    speed : float
        Longitudinal velocity [m/s; chassis x].
    lateral_speed : float
        Lateral velocity [m/s; chassis y].
    yaw_rate : float
        [rad/s].
    """

    position: np.ndarray
    yaw: float
    speed: float
    lateral_speed: float
    yaw_rate: float

    @classmethod
    def from_velocity(
        cls, position: np.ndarray, yaw: float, vx: float, vy: float, yaw_rate: float
    ) -> CarState:
        """The state from the chassis's horizontal velocity (vx, vy) [m/s; inertial axes]."""
        c, s = math.cos(yaw), math.sin(yaw)
        return cls(position, yaw, c * vx + s * vy, -s * vx + c * vy, yaw_rate)


class World:
    """The compiled world with its data, terrain and named accessors.

    Parameters
    ----------
    config : WorldConfig
    terrain : Terrain or None
        Terrain of the scenario; ``None`` makes flat ground (a height field at 0).
    edit : callable, optional
        Called with the composed ``MjSpec`` before it is compiled (the twin's lighter
        prediction model, :class:`~groundstation.twin.predictor.PredictionModel`).
    """

    def __init__(
        self,
        config: WorldConfig | None = None,
        terrain: Terrain | None = None,
        edit: Callable[[mujoco.MjSpec], None] | None = None,
    ) -> None:
        self.config = config or WorldConfig()
        self.terrain = terrain or Terrain(seed=None)
        spec = build_spec(self.config, self.terrain)
        if edit is not None:
            edit(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.terrain.apply(self.model)
        self._wheels = [
            self.model.body(i).name
            for i in range(self.model.nbody)
            if self.model.body(i).name.startswith(UGV + "wheel_")
        ]
        model = self.model
        self._chassis = model.body(UGV + "chassis").id
        self._velocity = np.zeros(6)
        self._steer_left = model.actuator(UGV + "steer_left").id
        self._steer_right = model.actuator(UGV + "steer_right").id
        self._throttle = model.actuator(UGV + "throttle").id
        self._tyre_geoms = np.array(
            [g for g in range(model.ngeom) if model.geom(g).name.startswith(UGV + "tyre_")]
        )
        self._ground_geoms = np.array([model.geom("terrain").id, model.geom("ground").id])
        self._free_z = [  # the payload's free joint is missing in a twin that fixes it
            int(model.jnt_qposadr[model.joint(name).id]) + 2
            for name in (UGV + "free", LOAD + "free")
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0
        ]
        mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps."""
        mujoco.mj_step(self.model, self.data, nstep=n)

    def reveal(self, part: int) -> float:
        """Reveal terrain part ``part`` now; return how far the vehicle was lifted [m].

        New ground under a standing wheel would put the wheel inside the height field,
        where MuJoCo pushes it out along the normals of the field's prisms: the car sticks
        (a few cm in 5 s) or is launched. So when a wheel stands on ``part`` the vehicle and
        its payload are lifted straight up until no wheel is inside the ground
        (:meth:`lift_clear`), and they drop the last millimetres onto it."""
        under = int(part) in self.parts_under_wheels()
        self.terrain.reveal(part, self.model)
        return self.lift_clear() if under else 0.0

    def parts_under_wheels(self) -> set[int]:
        """Terrain parts whose nodes shape the ground under some wheel's footprint."""
        margin = max(self.config.car.wheel_radius, self.config.trailer.wheel_radius)
        under: set[int] = set()
        for x, y, _ in self.wheel_positions():
            under |= self.terrain.parts_under(x, y, margin)
        return under

    def terrain_penetration(self) -> float:
        """Deepest penetration of a tyre into the ground now [m] (0 if none touches).

        Runs ``mj_forward`` (derived quantities only)."""
        mujoco.mj_forward(self.model, self.data)
        contact = self.data.contact[: self.data.ncon]
        if len(contact) == 0:
            return 0.0
        g1, g2 = contact.geom1, contact.geom2
        tyre = self._tyre_geoms
        mask = (np.isin(g1, tyre) & np.isin(g2, self._ground_geoms)) | (
            np.isin(g2, tyre) & np.isin(g1, self._ground_geoms)
        )
        return float(max(0.0, -contact.dist[mask].min())) if mask.any() else 0.0

    def lift_clear(self, tolerance: float = 0.003, rounds: int = 20) -> float:
        """Raise the vehicle and its payload until no tyre is deeper than ``tolerance`` in
        the ground [m]; return the total lift [m].

        A contact's depth is measured along its normal, so each round lifts by the depth
        over cos 45° (facets are far less steep) and looks again. Velocities are kept; the
        lift is the smallest that clears every wheel, so the highest wheel drops at most a
        few millimetres."""
        total = 0.0
        for _ in range(rounds):
            depth = self.terrain_penetration()
            if depth <= tolerance:
                break
            lift = depth * np.sqrt(2.0)
            for adr in self._free_z:
                self.data.qpos[adr] += lift
            total += lift
        else:
            raise ConfigError(f"could not lift the vehicle clear of the ground ({total:.3f} m)")
        # Let it down again to the least clearance: a bisection on the last lift.
        low, high = total - lift if total else 0.0, total
        if total:
            for _ in range(8):
                mid = 0.5 * (low + high)
                for adr in self._free_z:
                    self.data.qpos[adr] += mid - high
                if self.terrain_penetration() <= tolerance:
                    high = mid
                else:
                    for adr in self._free_z:
                        self.data.qpos[adr] += high - mid
                    low = mid
            total = high
        mujoco.mj_forward(self.model, self.data)
        return total

    def body_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Position [m; inertial] and quaternion (w, x, y, z) of body ``name``."""
        b = self.data.body(name)
        return b.xpos.copy(), b.xquat.copy()

    def body_velocity(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Linear velocity of the body's centre of mass and its angular velocity
        [m/s, rad/s; inertial axes] (MuJoCo's ``mj_objectVelocity``)."""
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(
            self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self.model.body(name).id, vel, 0
        )
        return vel[3:].copy(), vel[:3].copy()

    def car_state(self) -> CarState:
        """Pose and velocity of the car's chassis."""
        chassis = self._chassis
        pos = self.data.xpos[chassis].copy()
        vel = self._velocity
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, chassis, vel, 0)
        yaw = float(yaw_angles(self.data.xquat[chassis], "wxyz"))
        return CarState.from_velocity(pos, yaw, float(vel[3]), float(vel[4]), float(vel[2]))

    def set_ugv_command(self, steer: float, duty: float) -> None:
        """Command the car: bicycle steering angle [rad] (split by Ackermann) and duty [-]."""
        left, right = ackermann(steer, self.config.car)
        ctrl = self.data.ctrl
        ctrl[self._steer_left] = left
        ctrl[self._steer_right] = right
        ctrl[self._throttle] = duty

    def set_probe(self, position, velocity) -> None:
        """Place the hook probe's frame origin (the rod end) and set its velocity.

        Parameters
        ----------
        position, velocity : array_like
            Shape (3,) [m, m/s; inertial frame]. Call before every step to drive the probe
            along a prescribed path.
        """
        if not self.config.hook_probe:
            raise ConfigError("this world has no hook probe (WorldConfig.hook_probe=False)")
        yaw = self.config.probe_yaw()
        c, s = np.cos(yaw), np.sin(yaw)
        rot_t = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        local_p = rot_t @ np.asarray(position, dtype=float)
        local_v = rot_t @ np.asarray(velocity, dtype=float)
        for k, axis in enumerate("xyz"):
            joint = self.model.joint(f"{PROBE}probe_{axis}")
            self.data.qpos[joint.qposadr[0]] = local_p[k]
            self.data.qvel[joint.dofadr[0]] = local_v[k]

    def wheel_positions(self) -> np.ndarray:
        """Centres of all car and trailer wheels [m; inertial], shape (8, 3)."""
        return np.array([self.data.body(name).xpos for name in self._wheels])

    def payload_tilt(self) -> float:
        """Angle between the payload's z axis and the inertial z axis [rad]."""
        _, q = self.body_pose(LOAD + "body")
        return float(np.arccos(np.clip(rotation_matrix(q, "wxyz")[2, 2], -1.0, 1.0)))

    def payload_tilt_on_plate(self) -> float:
        """Angle between the payload's z axis and the trailer plate's normal [rad]."""
        z_load = self.data.body(LOAD + "body").xmat.reshape(3, 3)[:, 2]
        z_plate = self.data.body(UGV + "trailer").xmat.reshape(3, 3)[:, 2]
        return float(np.arccos(np.clip(z_load @ z_plate, -1.0, 1.0)))


class TerrainRevealer:
    """Reveal the terrain's parts one by one while the world runs (paper Sec. VI).

    A part is revealed when at least ``interval`` seconds have passed since the last one and
    no wheel stands on a grid cell the part changes; parts are taken in ``order``, skipping
    (for now) any that is under a wheel.

    Parameters
    ----------
    order : sequence of int or None
        Order of the parts; ``None`` is 0, 1, 2, ...
    interval : float
        Least time between two reveals [s] (the paper: 1.4 s, the replanning time).
    start : float
        Earliest time of the first reveal [s].
    """

    def __init__(self, order=None, interval: float = 1.4, start: float = 0.0) -> None:
        if not interval >= 0:
            raise ConfigError(f"interval must be >= 0, got {interval!r}")
        self._order = None if order is None else [int(k) for k in order]
        self.interval = float(interval)
        self._next_time = float(start)
        self.log: list[tuple[float, int]] = []
        """(time [s], part) of every reveal so far."""

    def __call__(self, world: World) -> int | None:
        """Reveal the next part if it is due and clear of the wheels; return it or ``None``."""
        terrain = world.terrain
        order = self._order if self._order is not None else range(terrain.n_parts)
        if world.time < self._next_time or len(terrain.revealed) == terrain.n_parts:
            return None
        under = world.parts_under_wheels()
        for part in order:
            if part not in terrain.revealed and part not in under:
                world.reveal(part)
                self.log.append((world.time, part))
                self._next_time = world.time + self.interval
                return part
        return None


def build_spec(config: WorldConfig, terrain: Terrain) -> mujoco.MjSpec:
    """Compose the world's ``MjSpec`` from its parts (see the module docstring for names)."""
    spec = mujoco.MjSpec()
    spec.modelname = "hookgrasp_world"
    spec.compiler.degree = False  # every angle here is in radians
    spec.option.timestep = config.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.worldbody.add_light(name="sun", pos=[0, 0, 4], dir=[0, 0, -1])
    terrain.add_to(spec, config.contact)

    car = config.car
    x, y = config.car_position
    car_frame = spec.worldbody.add_frame(
        pos=[x, y, car.wheel_radius + 1e-3], quat=yaw_quaternion(config.car_yaw, "wxyz")
    )
    spec.attach(car_part(car, config.trailer, config.contact), prefix=UGV, frame=car_frame)

    c, s = np.cos(config.car_yaw), np.sin(config.car_yaw)
    seat = config.seat_offset()
    seat_world = np.array([x + c * seat[0], y + s * seat[0], car.wheel_radius + seat[2] + 2e-3])
    load_frame = spec.worldbody.add_frame(
        pos=seat_world, quat=yaw_quaternion(config.car_yaw + config.payload_yaw, "wxyz")
    )
    spec.attach(payload_part(config.payload, config.contact), prefix=LOAD, frame=load_frame)

    if config.drone_position is not None:
        drone_frame = spec.worldbody.add_frame(pos=list(config.drone_position))
        part = quadrotor_part(
            config.quadrotor, config.hook, config.head, config.rotors, config.contact
        )
        spec.attach(part, prefix=DRONE, frame=drone_frame)
    if config.hook_probe:
        probe_frame = spec.worldbody.add_frame(quat=yaw_quaternion(config.probe_yaw(), "wxyz"))
        spec.attach(hook_probe_part(config.head, config.contact), prefix=PROBE, frame=probe_frame)
    return spec
