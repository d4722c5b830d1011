"""The Crazyflie app (``firmware/crazyflie/src/hookgrasp_app.c``) built and flown on the host.

The app, the onboard core (``firmware/src``) and fakes of the Crazyflie around them
(``firmware/crazyflie/test``: stand-in headers of our own for what the app uses of
crazyflie-firmware and FreeRTOS, and ``fakes.c``) are compiled with the host's C compiler into
a library in the test's temporary directory and driven through ctypes: the app task in a thread
of its own takes app-channel packets (the station's own chunk sender and command encoders),
the CRTP callbacks take the rod pose and the high-level commander's packets (laid out as
``drivers/crazyflie/app_link.py`` sends them, each three times), and the test steps the
1 kHz stabilizer with the estimate it chooses and reads the control output, the stock PID's
set point and the app's log variables. What must happen when is the simulated firmware's
(``sim_bridge/firmware.py``, ``sim_bridge/fake_crazyflie.py``).
"""

import ctypes
import itertools
import shutil
import struct
import subprocess
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from c_fixtures import COMPILER, CORE_SOURCES, ROOT, STRICT

from drivers.crazyflie.app_link import HL_GOTO, HL_LAND, HL_STOP, HL_TAKEOFF
from drivers.crazyflie.commands import (
    ShiftCommand,
    StartRequest,
    VersionReply,
    VersionRequest,
    decode_command,
    encode_command,
)
from drivers.protocol.bundle import Bundle, decode_bundle, encode_bundle, gains_at, reference_at
from drivers.protocol.chunk_sender import ChunkSender, SenderState
from drivers.protocol.chunking import CRTP_FRAMING
from drivers.protocol.gains import compress_gains, compress_reference
from drivers.protocol.start import StartStatus
from sim_bridge.onboard_core import declare

APP = ROOT / "firmware" / "crazyflie" / "src" / "hookgrasp_app.c"
FAKES = ROOT / "firmware" / "crazyflie" / "test" / "fakes.c"
STUBS = ROOT / "firmware" / "crazyflie" / "test" / "stubs"
APP_FLAGS = ["-std=gnu11", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-pthread"]

OFF, HOVER, PLAN, LAND, LANDED = 0, 2, 3, 4, 5
"""mission.state (hg_mode)."""
LEGACY, FORCE_TORQUE = 0, 1
"""control_t.controlMode: the stock PID's output, the app's own (or motors off)."""
HL_PORT, ROD_PORT = 8, 1
DEG = np.float32(3.14159265) / np.float32(180.0)
"""The app's degree (float32)."""

PLAN_ID = 21
DURATION = 1.5
"""The test plan: a smooth straight line from START_POINT to END_POINT [m] in DURATION [s]."""
START_POINT = np.array([0.3, -0.2, 1.2])
END_POINT = np.array([0.5, 0.1, 1.4])
THRUST = 0.42
GAIN = np.zeros((4, 16))
GAIN[0, [2, 5]] = 1.5, 0.5  # thrust: z, vz
GAIN[1, [1, 4, 6, 9, 12]] = -0.02, -0.01, 0.05, 0.004, 0.01  # tau_x: y, vy, roll, wx, alpha
GAIN[2, [0, 3, 7, 10, 13]] = 0.02, 0.01, 0.05, 0.004, 0.01  # tau_y: x, vx, pitch, wy, beta
GAIN[3, [8, 11]] = 0.01, 0.002  # tau_z: yaw, wz
LEAD, THRUST_MAX, TORQUE_MAX = 0.03, 8.0, 0.3
"""The app's defaults of hookgrasp.ffLead, thrustMax, torqueMax."""
TOUCHDOWN = 0.0 + 0.4 + 0.075
"""groundZ + rodLength + 0.075: the drone's height with the hook end just above ground [m]."""


class Output(ctypes.Structure):
    """hgtest_output of fakes.c: what the last steps did."""

    _fields_ = (
        ("time_us", ctypes.c_uint64),
        ("step", ctypes.c_uint32),
        ("control_mode", ctypes.c_int32),
        ("thrust_si", ctypes.c_float),
        ("torque", ctypes.c_float * 3),
        ("legacy_thrust", ctypes.c_float),
        ("pid_steps", ctypes.c_uint32),
        ("pid_position", ctypes.c_float * 3),
        ("pid_yaw", ctypes.c_float),
        ("replies", ctypes.c_uint32),
    )


_VECTOR = ctypes.c_float * 3
_SIGNATURES = {
    "hgtest_init": (None, ()),
    "hgtest_start_app": (ctypes.c_int, ()),
    "hgtest_app_packet": (
        ctypes.c_int,
        (ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p, ctypes.POINTER(ctypes.c_size_t)),
    ),
    "hgtest_crtp": (ctypes.c_int, (ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t)),
    "hgtest_set_time_us": (None, (ctypes.c_uint64,)),
    "hgtest_set_state": (None, (_VECTOR, _VECTOR, _VECTOR, _VECTOR)),
    "hgtest_set_commander": (None, (_VECTOR, ctypes.c_float, ctypes.c_int)),
    "hgtest_set_stock_supervisor": (None, (ctypes.c_int, ctypes.c_int)),
    "hgtest_set_group_mask": (None, (ctypes.c_uint,)),
    "hgtest_rod_every": (None, (ctypes.c_uint,)),
    "hgtest_follow": (None, (ctypes.c_int,)),
    "hgtest_run": (ctypes.POINTER(Output), (ctypes.c_uint,)),
    "hgtest_variable": (
        ctypes.c_void_p,
        (ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.POINTER(ctypes.c_int)),
    ),
}
_TYPES = {
    "log": {1: ctypes.c_uint8, 3: ctypes.c_uint32, 6: ctypes.c_int32, 7: ctypes.c_float},
    "param": {0x08: ctypes.c_uint8, 0x0E: ctypes.c_float},
}
"""The stand-in log.h and param.h type codes (param: without the read-only bit 0x40)."""
_INSTANCES = itertools.count()


def _compile(source: Path, flags: list[str], obj: Path) -> Path:
    result = subprocess.run(
        [COMPILER, *flags, "-O2", "-fPIC", "-c", str(source), "-o", str(obj)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, f"{source.name}:\n{result.stderr}"
    return obj


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    """The app, the core and the fakes as one shared library (built in a temporary directory:
    the app's ``#include "../core/hg_mission.h"`` finds the core's headers there)."""
    if COMPILER is None:
        pytest.skip("no C compiler (cc or gcc) on PATH: the Crazyflie app is built on the host")
    build = tmp_path_factory.mktemp("crazyflie_app")
    (build / "include" / "app").mkdir(parents=True)
    (build / "include" / "core").mkdir()
    for header in ("hg_core.h", "hg_mission.h"):
        shutil.copyfile(ROOT / "firmware" / "src" / header, build / "include" / "core" / header)
    objects = [_compile(s, STRICT, build / f"core_{s.stem}.o") for s in CORE_SOURCES]
    app_include = ["-iquote", str(build / "include" / "app"), "-I", str(STUBS)]
    objects.append(_compile(APP, [*APP_FLAGS, *app_include], build / "hookgrasp_app.o"))
    objects.append(_compile(FAKES, [*APP_FLAGS, "-I", str(STUBS)], build / "fakes.o"))
    target = build / "libhookgrasp_app.so"
    link = subprocess.run(
        [COMPILER, "-shared", "-pthread", "-o", str(target), *map(str, objects), "-lm"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert link.returncode == 0, link.stderr
    return target


def _vector(values) -> ctypes.Array:
    return _VECTOR(*(float(v) for v in values))


class Drone:
    """One Crazyflie with a fresh app: its own copy of the library (the app's state is static
    and lives as long as the process), the app task started unless ``start`` is False.

    The estimate starts at rest at ``position`` (yaw ``yaw_deg``), the rod pose arrives every
    10 ms and the estimate follows the stock PID's set point (a perfect position loop) unless
    told otherwise; the high-level commander's set point given to the controller is the stale
    hover point ``commander`` (the commander's own after its take-off)."""

    def __init__(self, library: Path, directory: Path, position, yaw_deg=0.0, start=True):
        copy = directory / f"hookgrasp_app_{next(_INSTANCES)}.so"
        shutil.copyfile(library, copy)
        self.lib = lib = declare(ctypes.CDLL(str(copy)), _SIGNATURES, {}, __name__)
        self.seq = itertools.count(1)
        lib.hgtest_set_time_us(1_000_000)
        self.set_state(position, attitude_deg=(0.0, 0.0, yaw_deg))
        lib.hgtest_rod_every(10)
        lib.hgtest_follow(1)
        lib.hgtest_init()
        if start:
            self.start()

    def start(self) -> None:
        """Start the app task, then 50 ms of steps: the rod pose is in before any command."""
        assert self.lib.hgtest_start_app() == 0, "the app task did not start"
        self.run(0.05)

    def set_state(self, position, velocity=(0, 0, 0), attitude_deg=(0, 0, 0), gyro_deg=(0, 0, 0)):
        self.lib.hgtest_set_state(
            _vector(position), _vector(velocity), _vector(attitude_deg), _vector(gyro_deg)
        )

    def commander(self, position, yaw_deg: float = 0.0, absolute: bool = True) -> None:
        self.lib.hgtest_set_commander(_vector(position), yaw_deg, int(absolute))

    def run(self, seconds: float) -> Output:
        """``seconds`` of 1 kHz stabilizer steps; what the last one left."""
        return self.lib.hgtest_run(round(seconds * 1000)).contents

    @property
    def now(self) -> float:
        """The drone clock [s]."""
        return self.lib.hgtest_run(0).contents.time_us * 1e-6

    def variable(self, table: str, group: str, name: str):
        kind = ctypes.c_int()
        address = self.lib.hgtest_variable(table.encode(), group.encode(), name.encode(), kind)
        assert address, f"no {table} variable {group}.{name}"
        return _TYPES[table][kind.value & ~0x40].from_address(address)

    def log(self, group: str, name: str):
        return self.variable("log", group, name).value

    @property
    def mode(self) -> int:
        return self.log("mission", "state")

    def app(self, packet: bytes) -> bytes | None:
        """One app-channel packet to the app task; its reply."""
        reply, length = ctypes.create_string_buffer(30), ctypes.c_size_t()
        assert self.lib.hgtest_app_packet(packet, len(packet), reply, length) == 0
        return reply.raw[: length.value] if length.value else None

    def upload(self, slot: int, blob: bytes, tag: int = 1) -> None:
        """``blob`` into ``slot`` over the app channel, as the station's sender sends it."""
        sender = ChunkSender(blob, slot=slot, tag=tag, framing=CRTP_FRAMING)
        for step in range(2000):
            for packet in sender.poll(step * 0.01, budget=8):
                reply = self.app(packet)
                if reply is not None:
                    sender.handle(reply, step * 0.01)
            if sender.state in (SenderState.VERIFIED, SenderState.FAILED):
                break
        assert sender.state is SenderState.VERIFIED

    def start_plan(self, slot: int, blob: bytes, start_time: float) -> StartStatus:
        request = StartRequest(next(self.seq), slot, zlib.crc32(blob), round(start_time * 1e6))
        return decode_command(self.app(encode_command(request)), from_drone=True).status

    def shift(self, plan_id: int, shift, unloaded: bool = False) -> None:
        command = ShiftCommand(next(self.seq), plan_id, tuple(shift), unloaded)
        assert self.app(encode_command(command)) is None

    def high_level(self, data: bytes, times: int = 3) -> None:
        """A high-level commander packet as the station sends it: three times, 20 ms apart."""
        for _ in range(times):
            assert self.lib.hgtest_crtp(HL_PORT, 0, data, len(data)) == 1
            self.run(0.02)


# the station's high-level packets (drivers/crazyflie/app_link.py)
def takeoff(height: float, duration: float, group: int = 0) -> bytes:
    return struct.pack("<BBff?f", HL_TAKEOFF, group, height, 0.0, True, duration)


def goto(position, yaw: float, duration: float, group: int = 0) -> bytes:
    return struct.pack("<BBBfffff", HL_GOTO, group, False, *position, yaw, duration)


def land(duration: float = 3.0, group: int = 0) -> bytes:
    return struct.pack("<BBff?f", HL_LAND, group, 0.0, 0.0, True, duration)


def stop(group: int = 0) -> bytes:
    return bytes([HL_STOP, group])


def land_with_velocity(velocity: float = 0.5) -> bytes:
    """Another client's land (crazyflie-firmware's command 10): also a land."""
    return struct.pack("<BBf?f?f", 10, 0, 0.0, False, 0.0, True, velocity)


@pytest.fixture(scope="module")
def plan() -> tuple[Bundle, bytes]:
    """The test plan (module constants) and its bytes, as the drone decodes them."""
    times = np.linspace(0.0, DURATION, 151)
    tau = times / DURATION
    share, rate = 3 * tau**2 - 2 * tau**3, (6 * tau - 6 * tau**2) / DURATION
    states = np.zeros((times.size, 16))
    states[:, 0:3] = START_POINT + share[:, None] * (END_POINT - START_POINT)
    states[:, 3:6] = rate[:, None] * (END_POINT - START_POINT)
    inputs = np.zeros((times.size, 4))
    inputs[:, 0] = THRUST
    breaks = (0.0, DURATION)
    bundle = Bundle(
        plan_id=PLAN_ID,
        start_time=0.0,
        duration=DURATION,
        switch_time=DURATION / 2,
        load_mass_before=0.02,
        load_mass_after=0.02,
        reference=compress_reference(times, states, inputs, breaks),
        gains=compress_gains(times, np.broadcast_to(GAIN, (times.size, 4, 16)), breaks),
    )
    blob = encode_bundle(bundle)
    return decode_bundle(blob), blob


def expected_input(bundle: Bundle, t: float, xi: np.ndarray, shift=(0.0, 0.0, 0.0)):
    """u = sat(u*(t + lead) − K(t) (ξ − ξ*(t) − shift)), the yaw error wrapped (hg_track with
    the shift at rest)."""
    xi_ref, _ = reference_at(bundle, t)
    _, u_ref = reference_at(bundle, t + LEAD)
    xi_ref = xi_ref.copy()
    xi_ref[0:3] += shift
    error = xi - xi_ref
    error[8] = (error[8] + np.pi) % (2 * np.pi) - np.pi
    u = u_ref - gains_at(bundle, t) @ error
    return np.concatenate(
        [[np.clip(u[0], 0.0, THRUST_MAX)], np.clip(u[1:], -TORQUE_MAX, TORQUE_MAX)]
    )


def law_step(drone: Drone) -> tuple[Output, float]:
    """Two stabilizer steps (one at 500 Hz); the output and the clock of that 500 Hz step."""
    out = drone.run(0.002)
    executed = out.time_us if out.step % 2 == 0 else out.time_us - 1000
    return out, executed * 1e-6


def flying_plan(library, directory, plan) -> tuple[Drone, float]:
    """A drone that took off to the plan's start point, got the plan over the app channel and
    flies it from the returned start time [s, drone clock]."""
    _, blob = plan
    drone = Drone(library, directory, (START_POINT[0], START_POINT[1], 0.05))
    drone.high_level(takeoff(START_POINT[2], 0.5))
    drone.commander(START_POINT)  # the commander's hover point after its take-off
    drone.run(0.6)
    drone.upload(0, blob)
    start_time = drone.now + 0.2
    assert drone.start_plan(0, blob, start_time) is StartStatus.ACCEPTED
    drone.run(0.19)
    assert drone.mode == HOVER
    drone.run(0.02)
    assert drone.mode == PLAN
    return drone, start_time


def test_the_motors_stay_off_until_the_app_is_set_up_and_a_takeoff_climbs_from_the_estimate(
    library, tmp_path
):
    drone = Drone(library, tmp_path, (0.1, 0.2, 0.05), yaw_deg=30.0, start=False)
    out = drone.run(0.05)
    assert (out.control_mode, out.thrust_si, out.pid_steps) == (FORCE_TORQUE, 0.0, 0)
    drone.start()
    version = decode_command(drone.app(encode_command(VersionRequest(9))), from_drone=True)
    assert isinstance(version, VersionReply) and version.slots == 2
    drone.lib.hgtest_set_stock_supervisor(0, 1)  # not ready to fly: the commander is blocked
    drone.high_level(takeoff(1.0, 1.0))
    assert drone.mode == OFF and drone.run(0.1).pid_steps == 0
    drone.lib.hgtest_set_stock_supervisor(1, 1)
    drone.high_level(takeoff(1.0, 1.0))  # three packets: each (re)starts the climb
    assert drone.mode == HOVER
    out = drone.run(0.3)
    assert out.control_mode == LEGACY and out.pid_steps > 0
    assert out.pid_position[0:2] == pytest.approx([0.1, 0.2], abs=1e-6)
    assert 0.2 < out.pid_position[2] < 0.8 and out.pid_yaw == pytest.approx(30.0, abs=1e-3)
    out = drone.run(1.0)
    assert list(out.pid_position) == pytest.approx([0.1, 0.2, 1.0], abs=1e-6)


def test_an_uploaded_plan_flies_force_and_torque_then_its_end_point_is_held(
    library, tmp_path, plan
):
    bundle, _ = plan
    drone, start_time = flying_plan(library, tmp_path, plan)
    assert drone.log("mission", "plan_id") == PLAN_ID
    drone.run(0.5)
    # an estimate off the reference: the law sees it in SI units (degrees to radians, the
    # legacy pitch inverted, the gyro's degrees per second)
    t = drone.now + 0.001 - start_time
    xi_ref, _ = reference_at(bundle, t)
    position = xi_ref[0:3] + np.array([0.02, -0.01, 0.03])
    velocity = xi_ref[3:6] + np.array([0.1, 0.0, -0.05])
    drone.set_state(position, velocity, attitude_deg=(2.0, -3.0, 5.0), gyro_deg=(10, -5, 3))
    out, executed = law_step(drone)
    xi = np.zeros(16)
    xi[0:3], xi[3:6] = np.float32(position), np.float32(velocity)
    xi[6:9] = np.float32([2.0, 3.0, 5.0]) * DEG
    xi[9:12] = np.float32([10.0, -5.0, 3.0]) * DEG
    expected = expected_input(bundle, executed - start_time, xi)
    assert out.control_mode == FORCE_TORQUE and drone.mode == PLAN
    got = [out.thrust_si, *out.torque]
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-6)
    assert abs(expected[0] - THRUST) > 0.01 and np.all(np.abs(expected[1:]) > 1e-4)

    drone.run(start_time + DURATION + 0.1 - drone.now)  # the plan ends: hover at its end
    out = drone.run(0.3)
    assert drone.mode == HOVER and out.control_mode == LEGACY
    end = reference_at(bundle, DURATION)[0][0:3]
    assert list(out.pid_position) == pytest.approx(end, abs=1e-5)
    assert np.linalg.norm(end - START_POINT) > 0.3  # the commander's set point is not flown

    relative = struct.pack("<BBBfffff", HL_GOTO, 0, True, 0.0, 0.0, 0.5, 0.0, 0.4)
    drone.high_level(relative)  # not the simulation's: not flown
    assert list(drone.run(0.5).pid_position) == pytest.approx(end, abs=1e-5)
    # the station's release go-to: a small move from where the plan ended
    up = np.array([0.0, 0.0, 0.1])
    target = end + up
    drone.high_level(goto(target, 0.0, 0.4), times=1)
    out = drone.run(0.18)
    assert list(out.pid_position) == pytest.approx(end + up / 2, abs=2e-3)
    out = drone.run(0.3)
    assert list(out.pid_position) == pytest.approx(target, abs=1e-5)


def test_a_high_level_land_descends_and_cuts_the_motors_at_touchdown(library, tmp_path):
    drone = Drone(library, tmp_path, (0.0, 0.0, 0.05))
    drone.high_level(takeoff(1.0, 0.5))
    drone.commander((0.0, 0.0, 1.0))
    drone.run(1.0)
    drone.variable("param", "hookgrasp", "landingSpeed").value = 1.0
    drone.lib.hgtest_set_group_mask(0b10)
    drone.high_level(land(group=0b01))  # another group's land
    assert drone.mode == HOVER
    drone.high_level(land(group=0b10), times=1)
    assert drone.mode == LAND
    drone.commander((0.0, 0.0, 0.0), absolute=False)  # the commander's landing ended: null
    heights, out = [], drone.run(0.0)
    for _ in range(2000):
        before = out.pid_steps
        out = drone.run(0.002)
        if drone.mode != LAND:
            break
        assert out.control_mode == LEGACY and out.pid_steps > before
        heights.append(out.pid_position[2])
    assert drone.mode == LANDED
    assert np.all(np.diff(heights) < 0) and heights[0] > 0.95
    assert TOUCHDOWN - 0.003 < heights[-1] <= TOUCHDOWN + 0.02
    steps = out.pid_steps
    out = drone.run(0.5)
    assert (out.control_mode, out.thrust_si, *out.torque) == (FORCE_TORQUE, 0, 0, 0, 0)
    assert out.pid_steps == steps and drone.mode == LANDED
    drone.high_level(takeoff(1.0, 0.5))  # and it takes off again
    assert drone.mode == HOVER


def test_a_land_during_a_plan_lands_and_a_stop_or_the_stock_supervisor_stops_the_motors(
    library, tmp_path, plan
):
    drone, _ = flying_plan(library, tmp_path, plan)
    drone.run(0.3)
    drone.high_level(land_with_velocity(), times=1)
    assert drone.mode == LAND and drone.run(0.1).control_mode == LEGACY
    drone.high_level(stop(), times=1)
    out = drone.run(0.1)
    assert drone.mode == LANDED and (out.control_mode, out.thrust_si) == (FORCE_TORQUE, 0)
    drone.high_level(goto((0, 0, 1), 0.0, 1.0))  # a go-to is a hover's only
    assert drone.mode == LANDED

    drone = Drone(library, tmp_path, (0.0, 0.0, 0.05))
    drone.high_level(takeoff(1.0, 0.5))
    drone.run(0.5)
    drone.lib.hgtest_set_stock_supervisor(0, 0)  # an emergency stop: motors not allowed
    out = drone.run(0.1)
    assert drone.mode == LANDED and (out.control_mode, out.thrust_si) == (FORCE_TORQUE, 0)
    drone.lib.hgtest_set_stock_supervisor(1, 1)  # allowed again: it does not fly on its own
    assert drone.run(0.5).thrust_si == 0 and drone.mode == LANDED


def test_a_shift_of_the_flying_plan_moves_the_reference(library, tmp_path, plan):
    bundle, _ = plan
    drone, start_time = flying_plan(library, tmp_path, plan)
    drone.shift(PLAN_ID + 1, (0.1, 0.1, 0.1))  # another plan's: dropped
    drone.run(0.1)
    assert [drone.log("shift", axis) for axis in "xyz"] == [0.0, 0.0, 0.0]
    asked = np.array([0.1, -0.05, 0.08])
    drone.shift(PLAN_ID, asked)
    drone.run(0.2)
    moving = np.array([drone.log("shift", axis) for axis in "xyz"])
    assert np.all(np.abs(moving) > 0.3 * np.abs(asked))
    assert np.all(np.sign(moving) == np.sign(asked))
    drone.run(0.8)  # settled (12 rad/s, critically damped)
    applied = np.array([drone.log("shift", axis) for axis in "xyz"])
    assert applied == pytest.approx(asked, abs=1e-4)
    t = drone.now + 0.001 - start_time
    xi_ref, _ = reference_at(bundle, t)
    drone.set_state(xi_ref[0:3] + applied, xi_ref[3:6])  # on the shifted reference
    out, executed = law_step(drone)
    xi = np.zeros(16)
    xi[0:3], xi[3:6] = np.float32(xi_ref[0:3] + applied), np.float32(xi_ref[3:6])
    shifted = expected_input(bundle, executed - start_time, xi, applied)
    unshifted = expected_input(bundle, executed - start_time, xi)
    got = np.array([out.thrust_si, *out.torque])
    np.testing.assert_allclose(got, shifted, rtol=1e-4, atol=2e-5)
    assert abs(got[0] - unshifted[0]) > 0.1  # K_z * 0.08 m: the reference moved
    drone.run(start_time + DURATION + 0.1 - drone.now)
    out = drone.run(0.2)
    assert drone.mode == HOVER and drone.log("shift", "x") == 0.0  # the filter is reset
    end = reference_at(bundle, DURATION)[0][0:3]
    assert list(out.pid_position) == pytest.approx(end + applied, abs=1e-4)


def test_a_head_borrowing_gains_flies_them_and_one_with_no_plan_to_lend_them_is_dropped(
    library, tmp_path, plan
):
    """A replan's head without gains of its own flies with the plan's it took over from (the
    core copies them at the switch); one that starts after that plan ended is dropped, and
    the drone holds the end point it hovers at."""
    bundle, _ = plan
    head = replace(bundle, plan_id=PLAN_ID + 1, gains=None)
    head_blob = encode_bundle(head)
    drone, start_time = flying_plan(library, tmp_path, plan)
    drone.upload(1, head_blob)
    head_start = start_time + 0.5
    assert drone.start_plan(1, head_blob, head_start) is StartStatus.ACCEPTED
    drone.run(head_start + 0.3 - drone.now)
    assert drone.mode == PLAN and drone.log("mission", "plan_id") == PLAN_ID + 1
    assert drone.log("mission", "slot") == 1
    t = drone.now + 0.001 - head_start
    xi_ref, _ = reference_at(bundle, t)
    position, velocity = xi_ref[0:3] + np.array([0.02, -0.01, 0.03]), xi_ref[3:6]
    drone.set_state(position, velocity)
    out, executed = law_step(drone)
    xi = np.zeros(16)
    xi[0:3], xi[3:6] = np.float32(position), np.float32(velocity)
    # the head's reference with the lender's (constant) gains
    expected = expected_input(bundle, executed - head_start, xi)
    assert out.control_mode == FORCE_TORQUE
    np.testing.assert_allclose([out.thrust_si, *out.torque], expected, rtol=1e-4, atol=1e-6)
    assert abs(expected[0] - THRUST) > 0.01

    drone, start_time = flying_plan(library, tmp_path, plan)
    drone.upload(1, head_blob)
    late = start_time + DURATION + 0.3
    assert drone.start_plan(1, head_blob, late) is StartStatus.ACCEPTED  # the plan flies now
    out = drone.run(late + 0.2 - drone.now)
    assert drone.mode == HOVER and drone.log("mission", "plan_id") == PLAN_ID
    end = reference_at(bundle, DURATION)[0][0:3]
    assert out.control_mode == LEGACY and list(out.pid_position) == pytest.approx(end, abs=1e-5)
    assert drone.start_plan(1, head_blob, drone.now + 0.2) is StartStatus.UNFLYABLE


def test_a_rod_pose_lost_in_a_plan_hovers_then_lands_and_cuts_the_motors(library, tmp_path, plan):
    """The pose watchdog (``poseTimeout`` 0.5 s): with no rod pose in a plan the drone hovers
    where its estimate is for ``failsafeHover`` (1 s), then lands from there and cuts the
    motors at touchdown; latched: a rod pose coming back in the hover does not resume the
    plan or stop the landing."""
    bundle, _ = plan
    drone, start_time = flying_plan(library, tmp_path, plan)
    drone.run(0.3)
    here = reference_at(bundle, drone.now - start_time)[0][0:3]
    drone.set_state(here)  # the estimate (in PLAN the stock PID does not move it)
    drone.variable("param", "hookgrasp", "landingSpeed").value = 1.0
    drone.lib.hgtest_rod_every(0)
    lost = drone.now  # the last rod pose came at most 10 ms before
    drone.run(0.45)
    assert drone.mode == PLAN
    out = drone.run(0.1)
    assert drone.mode == HOVER and out.control_mode == LEGACY
    assert list(out.pid_position) == pytest.approx(here, abs=1e-6)
    drone.lib.hgtest_rod_every(10)  # the rod pose is back: the failsafe goes on
    out = drone.run(lost + 1.45 - drone.now)
    assert drone.mode == HOVER and list(out.pid_position) == pytest.approx(here, abs=1e-6)
    while drone.mode == HOVER and drone.now < lost + 1.55:
        drone.run(0.002)
    assert drone.mode == LAND
    heights = []
    for _ in range(2000):
        out = drone.run(0.002)
        if drone.mode != LAND:
            break
        assert out.control_mode == LEGACY
        assert list(out.pid_position[0:2]) == pytest.approx(here[0:2], abs=1e-6)
        heights.append(out.pid_position[2])
    assert drone.mode == LANDED
    assert np.all(np.diff(heights) < 0) and heights[0] > here[2] - 0.01
    assert TOUCHDOWN - 0.003 < heights[-1] <= TOUCHDOWN + 0.02
    out = drone.run(0.3)
    assert (out.control_mode, out.thrust_si, *out.torque) == (FORCE_TORQUE, 0, 0, 0, 0)
    assert drone.mode == LANDED


def test_an_estimate_outside_the_param_fence_lands(library, tmp_path, plan):
    """The geofence of the ``hookgrasp`` params (``fenceHalfWidth``, ``fenceTop``,
    ``fenceMargin``, read at every tick): an estimate more than the margin outside it lands
    from where it is, in a plan and in a hover; within the margin the drone flies on."""
    drone, _ = flying_plan(library, tmp_path, plan)
    drone.run(0.2)
    drone.set_state((1.4, 0.0, 1.3))  # inside the default fence, ±2.5 m
    drone.run(0.05)
    assert drone.mode == PLAN
    drone.variable("param", "hookgrasp", "fenceHalfWidth").value = 1.0
    drone.set_state((1.25, 0.0, 1.3))  # outside 1.0 m but within the 0.3 m margin
    drone.run(0.05)
    assert drone.mode == PLAN
    drone.set_state((1.4, 0.0, 1.3))
    out = drone.run(0.004)
    assert drone.mode == LAND and out.control_mode == LEGACY
    assert list(out.pid_position) == pytest.approx([1.4, 0.0, 1.3], abs=2e-3)
    descent = drone.run(0.2).pid_position[2]
    assert 1.2 < descent < 1.3 - 0.02 and drone.mode == LAND

    drone = Drone(library, tmp_path, (0.0, 0.0, 0.05))
    drone.high_level(takeoff(1.0, 0.5))
    drone.run(0.6)
    assert drone.mode == HOVER
    drone.variable("param", "hookgrasp", "fenceTop").value = 1.2
    drone.lib.hgtest_follow(0)  # the estimate stays where the test puts it
    drone.set_state((0.0, 0.0, 1.45))  # within the margin above the top
    drone.run(0.05)
    assert drone.mode == HOVER
    drone.set_state((0.2, -0.1, 1.55))
    out = drone.run(0.004)
    assert drone.mode == LAND
    assert list(out.pid_position) == pytest.approx([0.2, -0.1, 1.55], abs=2e-3)
