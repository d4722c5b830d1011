"""What every radio fake hands the drone's firmware, and a firmware that only echoes the mocap.

The fake Crazyflie (:mod:`sim_bridge.fake_crazyflie`) and the fake MAVLink vehicle
(:mod:`sim_bridge.fake_mavlink`) decode their wire protocols into the same few calls of a
:class:`Firmware`: poses, commands, parameters, the log values they send back, and the plans:
the Crazyflie's app-channel packets go to :meth:`Firmware.on_app` whole, as the drone's app
channel hands them to the mission app (the onboard core in C,
:class:`~sim_bridge.onboard_app.OnboardApp`: the upload, the slots, the START verdicts);
the MAVLink vehicle sets that app's upload to its 128-byte ``TUNNEL`` packets, hands it each
one (:attr:`Firmware.app`, :meth:`~sim_bridge.onboard_app.OnboardApp.feed`) and turns a
START_PLAN command into the app's START (:meth:`Firmware.on_app`).
:class:`~sim_bridge.firmware.DroneFirmware` is the MuJoCo-backed firmware;
:class:`MocapEchoFirmware` is the stand-in of the link tests, whose state estimate is the
latest pose and whose mission app is the same onboard core.
"""

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar, Literal, Protocol

import numpy as np

from drivers.crazyflie.commands import decode_command
from drivers.protocol.bundle import Bundle, decode_bundle
from drivers.protocol.start import StartStatus
from groundstation.geometry import roll_pitch_yaw, rotation_matrix
from sim_bridge.onboard_app import AppAnswer, AppEvent, OnboardApp

Body = Literal["drone", "rod"]
CommandKind = Literal["takeoff", "land", "goto", "stop", "arm", "disarm", "emergency_stop"]


@dataclass(frozen=True)
class DroneCommand:
    """A decoded high-level or supervisor command."""

    kind: CommandKind
    height: float = 0.0
    """Target height of take-off and land [m, world z]."""
    duration: float = 0.0
    """Time to reach it [s]."""
    yaw: float | None = None
    """Target yaw [rad]; None keeps the current one."""
    position: tuple[float, float, float] | None = None
    """Go-to: the target position [m, world]."""


class Firmware(Protocol):
    """The firmware behind the fake; every time is the drone clock [s since boot].

    The fake calls these on its event loop. A firmware that runs its own 500 Hz task on the
    same loop reads :meth:`~sim_bridge.fake_crazyflie.FakeCrazyflie.drone_time` and, for a link
    watchdog, :attr:`~sim_bridge.fake_crazyflie.FakeCrazyflie.last_packet`.
    """

    def on_pose(
        self, body: Body, position: np.ndarray, quaternion: np.ndarray | None, time: float
    ) -> None:
        """External pose: position (3,) [m, world], quaternion (4,) x, y, z, w, or None."""

    def on_command(self, command: DroneCommand, time: float) -> None:
        """A high-level or supervisor command arrived."""

    def on_app(self, packet: bytes, time: float) -> AppAnswer:
        """A packet of the Crazyflie's app channel (upload or mission command) at ``time``;
        what it was and the reply to send back."""

    def flying_slot(self, time: float) -> int | None:
        """The slot whose plan flies at ``time`` [s, drone clock], or None (a firmware
        without a tick of its own lets a pending plan whose time has come fly first)."""

    def on_param(self, name: str, value: float) -> None:
        """Parameter ``group.name`` was set to ``value``."""

    def on_shift(self, plan_id: int, shift: np.ndarray, unloaded: bool, time: float) -> None:
        """The station's correction of plan ``plan_id``: reference positions moved by
        ``shift`` (3,) [m, world]; ``unloaded``: no payload on the hook
        (:class:`~drivers.crazyflie.commands.ShiftCommand`)."""

    def log_values(self, time: float) -> Mapping[str, float]:
        """Current log variables (``group.name`` → value); missing ones log as 0."""


class MocapEchoFirmware:
    """A firmware without controller or physics: its state estimate is the latest pose.

    Velocity is the finite difference of the last two drone poses; hook angles α, β invert
    the rod direction q = [−cos α sin β, sin α, −cos α cos β] of the rod's body −z axis, read
    as the quaternion gives it, unnormalized, so that any decoded pose yields angles (where
    :func:`~groundstation.geometry.rod_angles` refuses a zero direction).
    Commands, started plans and parameters are kept for inspection. Its mission app is the
    onboard core's, without geofence; with no 500 Hz task of its own, a pending plan starts
    flying when a packet or a query comes after its start time.
    """

    STATES: ClassVar[dict[str, int]] = {
        "takeoff": 2,
        "goto": 2,
        "land": 4,
        "stop": 5,
        "emergency_stop": 5,
        "arm": 1,
        "disarm": 0,
    }
    """``mission.state`` after each command (0 idle, 3 running a plan)."""

    def __init__(self) -> None:
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.attitude = np.zeros(3)
        self.hook_angles = (0.0, 0.0)
        self.state = 0
        self.slot = 0
        self.plan_id = 0
        self.poses: Counter[str] = Counter()
        self.commands: list[DroneCommand] = []
        self.started: list[tuple[int, Bundle, float]] = []
        self.params: dict[str, float] = {}
        self.shifts: list[tuple[int, np.ndarray, bool]] = []
        self._pose_time: float | None = None
        self.app = OnboardApp()

    def on_pose(self, body, position, quaternion, time) -> None:
        self.poses[body] += 1
        if body == "rod" and quaternion is not None:
            down = -rotation_matrix(quaternion, "xyzw")[:, 2]  # q = −R e3, not normalized
            self.hook_angles = (
                float(np.arcsin(np.clip(down[1], -1, 1))),
                float(np.arctan2(-down[0], -down[2])),
            )
        elif body == "drone":
            if self._pose_time is not None and time > self._pose_time:
                self.velocity = (position - self.position) / (time - self._pose_time)
            self.position, self._pose_time = np.array(position, dtype=float), time
            if quaternion is not None:
                self.attitude = roll_pitch_yaw(quaternion, "xyzw")

    def on_command(self, command, time) -> None:
        self.commands.append(command)
        self.state = self.STATES[command.kind]
        if command.kind in ("stop", "emergency_stop"):
            self.app.abandon()  # motors off: nothing flies

    def on_app(self, packet: bytes, time: float) -> AppAnswer:
        self.app.switch(time)
        answer = self.app.handle(packet, time)
        if answer.event is AppEvent.START and answer.reply[2] == StartStatus.ACCEPTED:
            request = decode_command(packet, from_drone=False)
            self._started(
                request.slot,
                decode_bundle(self.app.verified(request.slot)),
                request.start_time_us * 1e-6,
            )
        elif answer.event is AppEvent.SHIFT:
            self.on_shift(*self.app.shift, time)
        return answer

    def _started(self, slot: int, bundle: Bundle, start_time: float) -> None:
        self.started.append((slot, bundle, start_time))
        self.state, self.slot, self.plan_id = 3, slot, bundle.plan_id

    def flying_slot(self, time: float) -> int | None:
        self.app.switch(time)
        return self.app.flying_slot

    def on_param(self, name, value) -> None:
        self.params[name] = value

    def on_shift(self, plan_id, shift, unloaded, time) -> None:
        self.shifts.append((plan_id, np.asarray(shift, dtype=float), unloaded))

    def log_values(self, time) -> Mapping[str, float]:
        names = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw")
        values = np.concatenate([self.position, self.velocity, self.attitude])
        out = {f"stateEstimate.{n}": float(v) for n, v in zip(names, values, strict=True)}
        out |= {"hook.alpha": self.hook_angles[0], "hook.beta": self.hook_angles[1]}
        out |= {"pm.vbat": 3.9, "mission.state": self.state, "mission.slot": self.slot}
        return out | {"mission.plan_id": self.plan_id}
