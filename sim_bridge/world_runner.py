"""The MuJoCo world driven in time: UGV controller, drone firmware, sensors, terrain, grasp.

:class:`WorldRunner` advances the world one controller period (2 ms at 500 Hz; one or two
physics steps of 1–2 ms) at a time. Each period, in order:

1. the drone's IMU is sampled from the truth (gyro: body rates; accelerometer: specific force
   from the CoM's acceleration over the last period), with seeded white noise, and handed
   to the firmware, which computes u = [F, τ] from its own estimate and mixes it into the
   four rotor thrusts it commands;
2. the thrusts go to the four thrust actuators (their first-order lag and range are the
   world's);
3. the UGV controller runs at its own period; the world steps;
4. the grasp detector reads the state (no weld, no attach: contact only), the contact
   recorder notes what the drone's geoms touch
   (:class:`~groundstation.twin.contacts.ContactRecorder`), the terrain revealer may reveal
   a part (listeners are told, e.g. the terrain news server);
5. in the radio-less set-up a :class:`MocapFeed` samples the drone and rod poses at its
   rates, adds noise and delivers them to the firmware ``latency`` later, as the chain
   NatNet → station → radio would; with the radio the station sends them instead.

Until the rotors first lift the drone's weight it stands still at its start pose (on a
stand: the world's drone has no legs), so the UGV can be driven up to speed first.

:meth:`WorldRunner.poses` is the NatNet pose source: truth poses of ``drone``, ``rod``,
``ugv``, ``trailer`` and ``payload``, quaternions (x, y, z, w).
"""

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from groundstation.config.mission_file import Mission
from groundstation.errors import ConfigError
from groundstation.geometry import (
    quaternion_product,
    reorder_quaternion,
    rod_angles,
    rod_direction_from_quaternion,
    roll_pitch_yaw,
    rotation_matrix,
)
from groundstation.model.params import AerialManipulator
from groundstation.scenario import Scenario, mission_path, mission_payload, mission_terrain
from groundstation.twin.contacts import ContactRecorder
from groundstation.twin.grasp_detector import GraspDetector, GraspStatus
from groundstation.twin.predictor import PayloadPredictor, PredictorConfig
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import DRONE, LOAD, UGV, TerrainRevealer, World, WorldConfig
from sim_bridge.estimator import GRAVITY
from sim_bridge.firmware import DroneFirmware

logger = logging.getLogger(__name__)

RIGID_BODIES = {
    "drone": DRONE + "body",
    "rod": DRONE + "rod",
    "ugv": UGV + "chassis",
    "trailer": UGV + "trailer",
    "payload": LOAD + "body",
}
"""Mocap rigid-body name → world body."""


@dataclass(frozen=True)
class ImuNoise:
    """Standard deviations of the IMU's white noise."""

    gyro: float = 0.005
    """[rad/s] per axis."""
    accelerometer: float = 0.05
    """[m/s²] per axis."""


@dataclass(frozen=True)
class MocapFeed:
    """Drone and rod poses as they reach the firmware without a radio in between."""

    drone_rate: float = 100.0
    """Drone poses per second [Hz]."""
    rod_rate: float = 60.0
    """Rod poses per second [Hz] (the firmware's gate, lab §11)."""
    latency: float = 0.008
    """Exposure → arrival at the firmware [s] (mocap, station, radio)."""
    position_noise: float = 0.0005
    """[m] per axis."""
    angle_noise: float = 0.002
    """[rad] of a random rotation about each axis."""
    blackouts: tuple[tuple[float, float], ...] = ()
    """(start, duration) [s, world time] during which no pose is taken."""


def scenario_with_drone(
    mission: Mission, timestep: float = 0.002, truth: AerialManipulator | None = None
) -> Scenario:
    """The mission's :class:`~groundstation.scenario.Scenario` with the drone in the world.

    As :meth:`Scenario.from_mission`, with the drone's CoM at the mission's start position;
    ``truth`` gives the world's drone and rod parameters (nominal by default), which may
    differ from those the firmware and the planner believe.
    """
    truth = truth or AerialManipulator()
    path = mission_path(mission)
    terrain = mission_terrain(mission)
    start = path.position(0.0)
    config = WorldConfig(
        car_position=(float(start[0]), float(start[1])),
        car_yaw=float(path.heading(0.0)),
        payload_yaw=mission.ugv.payload_yaw_on_trailer_rad,
        payload=mission_payload(mission),
        drone_position=tuple(float(v) for v in mission.drone_start.position_m),
        timestep=timestep,
        quadrotor=truth.quadrotor,
        hook=truth.hook,
    )
    world = World(config, terrain)
    speed = mission.ugv.speed_m_s
    controller = UgvController(path, speed, config.car)
    predictor_config = PredictorConfig(world=replace(config, drone_position=None, timestep=0.005))
    predictor = PayloadPredictor(path, speed, predictor_config, terrain)
    return Scenario(mission, path, terrain, world, controller, predictor)


@dataclass
class _Delayed:
    due: float
    body: str
    position: np.ndarray
    quaternion: np.ndarray


class WorldRunner:
    """Step the scenario's world with the drone under ``firmware`` (module docstring).

    Parameters
    ----------
    scenario
        A scenario whose world includes the drone (:func:`scenario_with_drone`).
    firmware
        The drone's firmware.
    imu
        IMU noise.
    mocap
        The radio-less pose feed, or None when poses come over the radio.
    revealer
        Reveals the terrain over time from the take-off on, or None (terrain as built).
    clock_offset
        Firmware clock minus world time [s] (the drone clock of the fake radio end).
    seed
        Seed of every noise here.

    Between steps the world's state is the runner's: :meth:`step` reuses what the last one
    computed (:meth:`_physics`), so anything else that moves the world's state must go
    through the runner.
    """

    def __init__(
        self,
        scenario: Scenario,
        firmware: DroneFirmware,
        *,
        imu: ImuNoise | None = None,
        mocap: MocapFeed | None = None,
        revealer: TerrainRevealer | None = None,
        clock_offset: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.scenario = scenario
        self.world: World = scenario.world
        self.firmware = firmware
        self.imu = imu or ImuNoise()
        self.mocap = mocap
        self.revealer = revealer
        self.clock_offset = float(clock_offset)
        self.rng = np.random.default_rng(seed)
        self.period = 1.0 / firmware.config.rate_hz
        step = self.world.model.opt.timestep
        self.substeps = round(self.period / step)
        if self.substeps < 1 or abs(self.substeps * step - self.period) > 1e-9:
            raise ConfigError(f"physics step {step} s must divide the period {self.period} s")
        self.detector = GraspDetector(self.world, DRONE)
        self.contacts = ContactRecorder(self.world)
        """What the drone's geoms touched, and when (read, like the detector, after each period)."""
        self.reveal_listeners: list[Callable[[int, float], None]] = []
        """Called with (part, world time) after each reveal."""
        self.released = False
        """True once the rotors lifted the drone's weight (the drone left its stand)."""
        model = self.world.model
        self._free = model.joint(DRONE + "free")
        self._rod_joints = [model.joint(DRONE + n) for n in ("hook_y", "hook_x")]
        self._stand = self.world.data.qpos[self._free.qposadr[0] : self._free.qposadr[0] + 7].copy()
        self._actuators = [
            model.actuator(f"{DRONE}thrust_{n}").id for n in ("fl", "fr", "rr", "rl")
        ]
        self._weight = float(
            model.body_subtreemass[model.body(DRONE + "body").id] * -model.opt.gravity[2]
        )
        self._next_ugv = self.world.time
        self._next_pose = {"drone": self.world.time, "rod": self.world.time}
        self._in_flight: list[_Delayed] = []
        self._body = model.body(DRONE + "body").id
        self._vel6 = np.zeros(6)
        self._velocity = self.world.body_velocity(DRONE + "body")[0]
        self._acceleration = np.zeros(3)
        self._fresh = False
        """True when mj_step1 of the current state is all the next step needs (_physics)."""
        self.worst_lag_s = 0.0
        """How far world time fell behind real time × speed at worst in :meth:`run` [s]."""

    @property
    def time(self) -> float:
        """World time [s]."""
        return self.world.time

    @property
    def grasp(self) -> GraspStatus:
        return self.detector.status

    # -- truth ------------------------------------------------------------------------------

    def poses(self, _t: float | None = None) -> dict:
        """Truth poses by mocap name: ((x, y, z) [m], (qx, qy, qz, qw)); the NatNet source."""
        out = {}
        for name, body in RIGID_BODIES.items():
            position, quat = self.world.body_pose(body)
            out[name] = (tuple(position), tuple(reorder_quaternion(quat, "wxyz", "xyzw")))
        return out

    def hook_end(self) -> np.ndarray:
        """The rod end (the model's hook point r + L q) [m, inertial]."""
        return self.world.data.site(DRONE + "rod_end").xpos.copy()

    def hook_cup(self) -> np.ndarray:
        """The hook cup site, where the ring's bar sits when grasped [m, inertial]."""
        return self.world.data.site(DRONE + "hook_cup").xpos.copy()

    def truth_state(self) -> np.ndarray:
        """The true ξ (16,), drone form, from the world's state."""
        position, quat = self.world.body_pose(DRONE + "body")
        velocity, omega = self.world.body_velocity(DRONE + "body")
        rotation = rotation_matrix(quat, "wxyz")
        _, rod_quat = self.world.body_pose(DRONE + "rod")
        _, rod_omega = self.world.body_velocity(DRONE + "rod")
        q = rod_direction_from_quaternion(rod_quat, "wxyz")
        q_dot = np.cross(rod_omega, q)
        alpha, beta = rod_angles(q)
        alpha_dot = q_dot[1] / np.cos(alpha)
        beta_dot = (q_dot[0] * q[2] - q[0] * q_dot[2]) / (q[0] ** 2 + q[2] ** 2)
        return np.concatenate(
            [
                position,
                velocity,
                roll_pitch_yaw(quat, "wxyz"),
                rotation.T @ omega,
                [alpha, beta, alpha_dot, beta_dot],
            ]
        )

    # -- stepping ---------------------------------------------------------------------------

    def _drone_velocity(self) -> np.ndarray:
        """The drone body's (angular, linear) velocity (6,), as
        :meth:`~groundstation.twin.world.World.body_velocity` reads it, into a buffer kept
        here (that method looks the body up by name and allocates, at 500 Hz)."""
        vel = self._vel6
        mujoco.mj_objectVelocity(
            self.world.model, self.world.data, mujoco.mjtObj.mjOBJ_BODY, self._body, vel, 0
        )
        return vel

    def _sense(self) -> None:
        rotation = self.world.data.xmat[self._body].reshape(3, 3)  # MuJoCo's, of xquat
        omega = self._drone_velocity()[:3]
        noise = self.rng.standard_normal(6)  # the same draws as two of 3 (gyro, accelerometer)
        gyro = rotation.T @ omega + self.imu.gyro * noise[:3]
        force = rotation.T @ (self._acceleration - GRAVITY)
        force += self.imu.accelerometer * noise[3:]
        self.firmware.imu(gyro, force)

    def _feed_mocap(self, now: float) -> None:
        feed = self.mocap
        for body, rate in (("drone", feed.drone_rate), ("rod", feed.rod_rate)):
            if now + 1e-9 < self._next_pose[body]:
                continue
            self._next_pose[body] += 1.0 / rate
            if any(start <= now < start + length for start, length in feed.blackouts):
                continue
            position, quat = self.world.body_pose(RIGID_BODIES[body])
            turn = feed.angle_noise * self.rng.standard_normal(3)
            noise = np.array([1.0, *(0.5 * turn)])
            noisy = quaternion_product(noise / np.linalg.norm(noise), quat, "wxyz")
            position = position + feed.position_noise * self.rng.standard_normal(3)
            noisy_xyzw = reorder_quaternion(noisy, "wxyz", "xyzw")
            self._in_flight.append(_Delayed(now + feed.latency, body, position, noisy_xyzw))
        arrived = [p for p in self._in_flight if p.due <= now + 1e-9]
        self._in_flight = [p for p in self._in_flight if p.due > now + 1e-9]
        for packet in arrived:
            self.firmware.on_pose(
                packet.body, packet.position, packet.quaternion, packet.due + self.clock_offset
            )

    def _hold_on_stand(self) -> None:
        data = self.world.data
        adr, dof = self._free.qposadr[0], self._free.dofadr[0]
        data.qpos[adr : adr + 7] = self._stand
        data.qvel[dof : dof + 6] = 0.0
        for joint in self._rod_joints:
            data.qpos[joint.qposadr[0]] = 0.0
            data.qvel[joint.dofadr[0]] = 0.0

    def step(self) -> None:
        """Advance one controller period (module docstring)."""
        world, now = self.world, self.world.time
        if self.mocap is not None:
            self._feed_mocap(now)
        self._sense()
        thrusts = self.firmware.tick(now + self.clock_offset)
        world.data.ctrl[self._actuators] = thrusts  # MuJoCo clamps them to the rotors' range
        if now + 1e-9 >= self._next_ugv:
            command = self.scenario.controller.update(world.car_state())
            world.set_ugv_command(command.steer, command.duty)
            self._next_ugv += self.scenario.controller.period
        if not self.released:
            lift = float(np.sum(world.data.actuator_force[self._actuators]))
            self.released = self.firmware.motors_on and lift >= self._weight
        if not self.released:
            self._hold_on_stand()
        self._physics()
        velocity = self._drone_velocity()[3:].copy()
        self._acceleration = (velocity - self._velocity) / self.period
        self._velocity = velocity
        self.detector.update()
        self.contacts.update()
        if self.revealer is not None and self.released:
            part = self.revealer(world)
            if part is not None:
                self._fresh = False  # new ground: the contacts of mj_step1 are stale
                for listener in self.reveal_listeners:
                    listener(part, world.time)

    def _physics(self) -> None:
        """The period's physics steps, leaving the position and velocity stages (poses,
        velocities, contacts) computed for the new state.

        MuJoCo's ``mj_step`` is ``mj_step1`` (position and velocity stages) then ``mj_step2``
        (actuation, acceleration, constraints, integration), which does not change what
        ``mj_step1`` computed. So after the drone left its stand the period ends with
        ``mj_step1`` of the new state, which is what the next period reads and what its first
        step needs: that step is ``mj_step2`` alone, and no ``mj_forward`` is run after the
        steps (its acceleration stage would be recomputed with the new controls anyway).
        Before the release (the stand moves the state between periods, and the release test
        reads ``actuator_force``, an ``mj_step2`` quantity) and after a terrain reveal (new
        contacts) the period runs whole ``mj_step``s and ``mj_forward`` as before.
        """
        model, data = self.world.model, self.world.data
        if not self.released:
            mujoco.mj_step(model, data, nstep=self.substeps)
            mujoco.mj_forward(model, data)
            self._fresh = False
            return
        if self._fresh:
            mujoco.mj_step2(model, data)
            if self.substeps > 1:
                mujoco.mj_step(model, data, nstep=self.substeps - 1)
        else:
            mujoco.mj_step(model, data, nstep=self.substeps)
        mujoco.mj_step1(model, data)
        self._fresh = True

    def advance(self, seconds: float, until: Callable[[], bool] | None = None) -> None:
        """Step for ``seconds`` of world time, or until ``until()`` is true."""
        for _ in range(round(seconds / self.period)):
            self.step()
            if until is not None and until():
                return

    async def run_stepped(self, stop: asyncio.Event) -> None:
        """Step on a simulated clock (the lockstep loop,
        :class:`~groundstation.campaign.simulated_loop.SimulatedClockLoop`) until ``stop``:
        each period is stepped at the loop time of its middle, so that what the world shows
        between two steps is on average as old as the loop's clock, and the next one at once
        where nothing else is due before that (the loop's ``advance_if_quiet``)."""
        loop = asyncio.get_running_loop()
        offset = loop.time() - self.time + 0.5 * self.period  # world time → its step's time
        while not stop.is_set():
            await asyncio.sleep(self.time + offset - loop.time())
            self.step()
            while not stop.is_set() and loop.advance_if_quiet(self.time + offset):
                self.step()

    async def run(self, speed: float = 1.0, stop: asyncio.Event | None = None) -> None:
        """Step in real time × ``speed`` on the running loop until ``stop`` is set.

        When the physics cannot keep up, world time falls behind: the lag is logged once per
        second and its worst is kept in :attr:`worst_lag_s`, which ``sim_bridge`` reports when
        it stops (a lagging world is not the hardware it stands for: the station sees slow
        poses and a slow drone). The loop sleeps at least 1 ms per round, so it never
        starves I/O.
        """
        if not speed > 0:
            raise ConfigError(f"speed: must be > 0, got {speed}")
        loop = asyncio.get_running_loop()
        stop = stop or asyncio.Event()
        wall0, world0 = loop.time(), self.time
        warned = wall0
        while not stop.is_set():
            target = world0 + (loop.time() - wall0) * speed
            budget = loop.time() + 0.02
            while self.time < target and loop.time() < budget:
                self.step()
            lag = target - self.time
            self.worst_lag_s = max(self.worst_lag_s, lag)
            if lag > 0.05 and loop.time() - warned > 1.0:
                logger.warning("world %.3f s behind real time × %g", lag, speed)
                warned = loop.time()
            await asyncio.sleep(max(0.001, min(self.period, (self.time - target) / speed)))
