"""The onboard mission app in C (``firmware/src``) through ctypes: reception, slots, supervisor.

- :class:`OnboardApp` is ``hg_app``: the CRTP app channel as the drone handles it, the
  chunked upload into two slots (CRC-16 per packet, CRC-32 per bundle, resends, the flying
  slot refusing uploads), the commands TIME, START, SHIFT and VERSION of
  :mod:`drivers.crazyflie.commands`, and the START verdicts
  (:class:`~drivers.protocol.start.StartStatus`) with their reasons; the pending plan becomes
  the flying one at its start time in :class:`Supervisor`'s tick.
- :class:`Supervisor` is ``hg_supervisor``: the flight modes, the set point of hover and
  landing, and the failsafes (pose watchdog and link watchdog → hover → land, geofence →
  land, touchdown and stall at the bottom of a landing).

Both hold their C structure as opaque bytes the core sizes (``hg_sizeof``); only the small
structures they exchange are mirrored (:mod:`sim_bridge.onboard_core`).
"""

import ctypes
import enum
import functools
import zlib
from dataclasses import dataclass

import numpy as np

from drivers.errors import InputError
from drivers.protocol.chunking import SLOTS, Status
from drivers.protocol.start import StartStatus, StartVerdict
from sim_bridge.onboard_core import OK, core, declare, opaque, status_name
from sim_bridge.onboard_tracking import CoreBundle


class Fence(ctypes.Structure):
    """hg_fence: x, y in [min − margin, max + margin], z ≤ max + margin [m, world]."""

    _fields_ = (
        ("min", ctypes.c_double * 3),
        ("max", ctypes.c_double * 3),
        ("margin", ctypes.c_double),
    )


class SupervisorConfig(ctypes.Structure):
    """hg_supervisor_config (``firmware/src/hg_core.h``: every field with its unit)."""

    _fields_ = (
        ("fence", Fence),
        ("pose_timeout", ctypes.c_double),
        ("link_timeout", ctypes.c_double),
        ("failsafe_hover", ctypes.c_double),
        ("landing_step", ctypes.c_double),
        ("touchdown_height", ctypes.c_double),
        ("touchdown_floor", ctypes.c_double),
        ("touchdown_tolerance", ctypes.c_double),
        ("stall_motion", ctypes.c_double),
        ("stall_hold_above", ctypes.c_double),
        ("stall_samples", ctypes.c_uint32),
    )


class FlightInput(ctypes.Structure):
    """hg_flight_input: what the supervisor reads every tick."""

    _fields_ = (
        ("time", ctypes.c_double),
        ("pose_age", ctypes.c_double),
        ("link_age", ctypes.c_double),
        ("position", ctypes.c_float * 3),
        ("yaw", ctypes.c_float),
    )


class Setpoint(ctypes.Structure):
    """hg_setpoint: the supervisor's mode, failsafe, events and set point."""

    _fields_ = (
        ("position", ctypes.c_float * 3),
        ("yaw", ctypes.c_float),
        ("mode", ctypes.c_int32),
        ("failsafe", ctypes.c_int32),
        ("events", ctypes.c_uint32),
    )


class ShiftCommand(ctypes.Structure):
    """hg_shift_command: the newest SHIFT the app channel brought."""

    _fields_ = (
        ("shift", ctypes.c_float * 3),
        ("plan_id", ctypes.c_uint32),
        ("unloaded", ctypes.c_uint32),
    )


_float_p = ctypes.c_void_p  # the address of a float32 array
APP_STRUCT, SUPERVISOR_STRUCT = 6, 8
"""hg_struct values of the structures held here as opaque bytes."""
_MIRRORS = {7: Fence, 9: SupervisorConfig, 10: FlightInput, 11: Setpoint}
"""hg_struct → its mirror here (hg_shift_command has no hg_struct: read only)."""
_SIGNATURES = {
    # reception, slots and the app channel (hg_receive.c, hg_mission.c, hg_app.c)
    "hg_crc16": (ctypes.c_uint16, (ctypes.c_void_p, ctypes.c_size_t)),
    "hg_receiver_status": (ctypes.c_int, (ctypes.c_void_p, ctypes.c_int)),
    "hg_receiver_verified": (
        ctypes.c_void_p,
        (ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_uint32)),
    ),
    "hg_app_init": (ctypes.c_int, (ctypes.c_void_p, ctypes.c_void_p)),
    "hg_app_handle": (
        ctypes.c_int,
        (
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_size_t,
            ctypes.c_uint64,
            ctypes.c_void_p,
            ctypes.POINTER(ctypes.c_size_t),
        ),
    ),
    "hg_app_shift": (ctypes.c_void_p, (ctypes.c_void_p,)),
    "hg_mission_init": (
        ctypes.c_int,
        (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint, ctypes.c_uint32),
    ),
    "hg_mission_feed": (
        ctypes.c_int,
        (
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_size_t,
            ctypes.c_void_p,
            ctypes.POINTER(ctypes.c_size_t),
        ),
    ),
    "hg_mission_load": (
        ctypes.c_int,
        (ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_size_t),
    ),
    "hg_mission_start": (
        ctypes.c_int,
        (ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_double, ctypes.c_char_p),
    ),
    "hg_mission_cancel": (None, (ctypes.c_void_p, ctypes.c_int)),
    "hg_mission_flying": (
        ctypes.c_void_p,
        (ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)),
    ),
    "hg_mission_switch": (ctypes.c_int, (ctypes.c_void_p, ctypes.c_double)),
    "hg_mission_abandon": (None, (ctypes.c_void_p,)),
    "hg_mission_finish": (None, (ctypes.c_void_p,)),
    "hg_mission_flying_slot": (ctypes.c_int, (ctypes.c_void_p,)),
    "hg_mission_pending_slot": (ctypes.c_int, (ctypes.c_void_p,)),
    "hg_mission_bundle": (ctypes.c_void_p, (ctypes.c_void_p, ctypes.c_int)),
    # the flight supervisor (hg_supervise.c)
    "hg_supervisor_init": (None, (ctypes.c_void_p,)),
    "hg_supervise": (ctypes.c_int, (ctypes.c_void_p,) * 4),
    "hg_supervisor_takeoff": (
        ctypes.c_int,
        (
            ctypes.c_void_p,
            ctypes.c_double,
            _float_p,
            ctypes.c_float,
            ctypes.c_float,
            ctypes.c_double,
        ),
    ),
    "hg_supervisor_goto": (
        ctypes.c_int,
        (ctypes.c_void_p, ctypes.c_double, _float_p, ctypes.c_float, ctypes.c_double),
    ),
    "hg_supervisor_land": (
        ctypes.c_int,
        (ctypes.c_void_p, ctypes.c_void_p, _float_p, ctypes.c_float),
    ),
    "hg_supervisor_stop": (None, (ctypes.c_void_p, ctypes.c_void_p)),
    "hg_supervisor_hold": (
        ctypes.c_int,
        (ctypes.c_void_p, _float_p, ctypes.c_float, ctypes.c_double),
    ),
}


@functools.cache
def _core() -> ctypes.CDLL:
    """The core with this module's functions declared and its mirrors checked."""
    return declare(core(), _SIGNATURES, _MIRRORS, "sim_bridge/onboard_app.py")


REASON_SIZE = 27
"""Most bytes of a START reason (``HG_REASON_SIZE``)."""
APP_PACKET = 30
"""Largest app-channel packet and reply [bytes]: the upload's packet size of an app."""
MAX_PACKET = 128
"""Largest upload packet size the receiver takes (``HG_MAX_PACKET``: a MAVLink TUNNEL)."""
MAX_BUNDLE = 16384
"""Largest bundle a slot holds [bytes] (``HG_MAX_BUNDLE_SIZE``)."""


class AppEvent(enum.IntEnum):
    """What the app did with a packet (``hg_app_event``)."""

    CORRUPTED = 0
    MALFORMED = 1
    UPLOAD = 2
    TIME = 3
    START = 4
    SHIFT = 5
    VERSION = 6
    START_AGAIN = 7
    """A repeat of the last START, answered as before without starting again."""


_UPLOAD_EVENTS = (AppEvent.CORRUPTED, AppEvent.MALFORMED)
"""``hg_packet`` → what the app makes of it (BEGIN, DATA and QUERY: UPLOAD)."""


class Mode(enum.IntEnum):
    """Flight mode (``hg_mode``); the value is the logged ``mission.state``."""

    OFF = 0
    HOVER = 2
    PLAN = 3
    LAND = 4
    LANDED = 5


FAILSAFES = (None, "pose", "link", "geofence")
"""``hg_failsafe`` → the name the firmware reports."""
FAILSAFE, SWITCHED, TOUCHDOWN, STALL_HOLD, DROPPED = 1, 2, 4, 8, 16
"""Events of a supervisor tick (``HG_EVENT_*``), a bit mask."""


def fence(lower, upper, margin: float) -> Fence:
    """The fence of x, y in [lower − margin, upper + margin], z ≤ upper + margin [m, world]."""
    return Fence((ctypes.c_double * 3)(*lower), (ctypes.c_double * 3)(*upper), margin)


UNBOUNDED = fence((-np.inf,) * 3, (np.inf,) * 3, 0.0)
"""A fence nothing leaves (a firmware without geofence)."""


def _floats(values, count: int) -> np.ndarray:
    array = np.ascontiguousarray(values, dtype=np.float32)
    if array.shape != (count,):
        raise InputError(f"expected {count} numbers, got shape {array.shape}")
    return array


@dataclass(frozen=True)
class AppAnswer:
    """One packet's outcome: what it was and the reply to send back (None: none)."""

    event: AppEvent
    reply: bytes | None


class OnboardApp:
    """The mission app's state in C (module docstring): one ``hg_app``.

    Its upload arrives in :data:`APP_PACKET`-byte packets (the CRTP app channel, through
    :meth:`handle`) unless a carrier with larger ones says so first
    (:meth:`set_packet_size`: the MAVLink vehicle's ``TUNNEL``, whose packets go to
    :meth:`feed`); either way the drone has the one pair of slots.

    Parameters
    ----------
    geofence
        The fence a plan's reference must stay inside to be accepted.
    """

    def __init__(self, geofence: Fence = UNBOUNDED) -> None:
        self._lib = lib = _core()
        self._struct, self.address = opaque(APP_STRUCT)
        """Address of the hg_app; its hg_mission and hg_receiver start there too."""
        self._fence = Fence.from_buffer_copy(geofence)
        status = lib.hg_app_init(self.address, ctypes.byref(self._fence))
        if status != OK:
            raise InputError(f"onboard app: {status_name(status)}")
        self.packet_size = APP_PACKET
        """Size of the upload's packets [bytes] (chunk size + 6)."""
        self._reply = (ctypes.c_uint8 * MAX_PACKET)()  # an ACK has up to packet_size bytes
        self._reply_length = ctypes.c_size_t()
        self._shift = ShiftCommand.from_address(lib.hg_app_shift(self.address))

    def handle(self, packet: bytes, clock: float) -> AppAnswer:
        """Take one app-channel packet at drone clock ``clock`` [s since boot]."""
        packet = bytes(packet)
        stamp = max(0, round(clock * 1e6))
        event = self._lib.hg_app_handle(
            self.address, packet, len(packet), stamp, self._reply, ctypes.byref(self._reply_length)
        )
        size = self._reply_length.value
        return AppAnswer(AppEvent(event), bytes(self._reply[:size]) if size else None)

    def set_packet_size(self, packet_size: int, max_length: int = MAX_BUNDLE) -> None:
        """Take the upload in packets of ``packet_size`` bytes (14 … :data:`MAX_PACKET`) and
        bundles of at most ``max_length`` bytes (≤ :data:`MAX_BUNDLE`): the carrier's
        framing, set once before anything is uploaded (``hg_mission_init``).

        Raises
        ------
        InputError
            For a size out of range, or once a slot was written or a plan started.
        """
        if not (14 <= packet_size <= MAX_PACKET and 1 <= max_length <= MAX_BUNDLE):
            raise InputError(
                f"onboard app: packet size {packet_size} (14 … {MAX_PACKET}) or max_length "
                f"{max_length} (1 … {MAX_BUNDLE}) out of range"
            )
        busy = [slot for slot in SLOTS if self.upload_status(slot) is not None]
        if busy or self.flying_slot is not None or self.pending_slot is not None:
            raise InputError("onboard app: the packet size is set before any upload or start")
        status = self._lib.hg_mission_init(
            self.address, ctypes.byref(self._fence), packet_size, max_length
        )
        if status != OK:  # checked above: the core and this binding disagree
            raise InputError(f"onboard app: {status_name(status)}")
        self.packet_size = packet_size

    def feed(self, packet: bytes) -> AppAnswer:
        """Take one upload packet of at most :attr:`packet_size` bytes (a carrier whose
        packets hold only the upload, ``hg_mission_feed``): :attr:`AppEvent.UPLOAD`,
        ``CORRUPTED`` (its CRC-16 failed) or ``MALFORMED``, and the ACK to send back."""
        packet = bytes(packet)
        kind = self._lib.hg_mission_feed(
            self.address, packet, len(packet), self._reply, ctypes.byref(self._reply_length)
        )
        size = self._reply_length.value
        event = _UPLOAD_EVENTS[kind] if kind < len(_UPLOAD_EVENTS) else AppEvent.UPLOAD
        return AppAnswer(event, bytes(self._reply[:size]) if size else None)

    def load(self, slot: int, blob: bytes) -> Status:
        """Put ``blob`` into ``slot`` as a verified upload (a carrier that reassembles bundles
        itself); :attr:`Status.REFUSED` for the flying slot or a blob too long."""
        self._check_slot(slot)
        blob = bytes(blob)
        return Status(self._lib.hg_mission_load(self.address, slot, blob, len(blob)))

    def start(self, slot: int, crc: int, start_time: float) -> StartVerdict:
        """The verdict on flying ``slot`` (CRC-32 ``crc``) from ``start_time`` [s, drone clock]."""
        self._check_slot(slot)
        reason = ctypes.create_string_buffer(REASON_SIZE + 1)
        status = self._lib.hg_mission_start(self.address, slot, crc, float(start_time), reason)
        return StartVerdict(StartStatus(status), reason.value.decode(errors="replace"))

    def upload_status(self, slot: int) -> Status | None:
        """The slot's upload state, None if nothing was ever sent to it."""
        self._check_slot(slot)
        status = self._lib.hg_receiver_status(self.address, slot)
        return None if status == 255 else Status(status)

    def verified(self, slot: int) -> bytes | None:
        """The slot's bytes if their upload is complete and verified."""
        self._check_slot(slot)
        length = ctypes.c_uint32()
        address = self._lib.hg_receiver_verified(self.address, slot, ctypes.byref(length))
        return None if not address else ctypes.string_at(address, length.value)

    def verified_crc(self, slot: int) -> int | None:
        """CRC-32 of the slot's verified bytes, None if none are verified."""
        blob = self.verified(slot)
        return None if blob is None else zlib.crc32(blob)

    @property
    def flying_slot(self) -> int | None:
        slot = self._lib.hg_mission_flying_slot(self.address)
        return None if slot < 0 else slot

    @property
    def pending_slot(self) -> int | None:
        slot = self._lib.hg_mission_pending_slot(self.address)
        return None if slot < 0 else slot

    def plan(self, slot: int | None) -> CoreBundle | None:
        """The decoded plan of ``slot`` (one START accepted, bytes unchanged since), or None."""
        if slot is None:
            return None
        address = self._lib.hg_mission_bundle(self.address, slot)
        if not address:
            return None
        return CoreBundle.view(address, self)

    @property
    def flying_start(self) -> float | None:
        """Start time [s, drone clock] of the flying plan, None if none flies."""
        start = ctypes.c_double()
        return start.value if self._lib.hg_mission_flying(self.address, start) else None

    def switch(self, now: float) -> bool:
        """The pending plan flies from ``now`` [s] on if its start time has come (a firmware
        without :class:`Supervisor`, whose tick does this)."""
        return bool(self._lib.hg_mission_switch(self.address, now))

    def cancel(self, slot: int) -> None:
        """The plan waiting in ``slot`` will not fly."""
        self._check_slot(slot)
        self._lib.hg_mission_cancel(self.address, slot)

    def abandon(self) -> None:
        """Nothing flies or waits any more."""
        self._lib.hg_mission_abandon(self.address)

    def finish(self) -> None:
        """The flying plan is over."""
        self._lib.hg_mission_finish(self.address)

    @property
    def shift(self) -> tuple[int, np.ndarray, bool]:
        """The newest SHIFT: (plan id, shift (3,) [m, world], unloaded)."""
        command = self._shift
        return command.plan_id, np.array(command.shift, dtype=float), bool(command.unloaded)

    @staticmethod
    def _check_slot(slot: int) -> None:
        if slot not in SLOTS:
            raise InputError(f"slot: expected one of {SLOTS}, got {slot!r}")


class Supervisor:
    """The flight supervisor in C (module docstring): one ``hg_supervisor``.

    Parameters
    ----------
    config
        Its limits (``hg_supervisor_config``).
    app
        The mission app whose plans it flies, abandons and switches; None for none.
    """

    def __init__(self, config: SupervisorConfig, app: OnboardApp | None = None) -> None:
        self._lib = lib = _core()
        self.config = config
        self._struct, self.address = opaque(SUPERVISOR_STRUCT)
        lib.hg_supervisor_init(self.address)
        self.out = Setpoint.from_address(self.address)
        """The decision (mode, failsafe, events, set point), updated in place."""
        self._mission = None if app is None else app.address
        self._input = FlightInput()
        self._position = np.zeros(3, dtype=np.float32)

    @property
    def mode(self) -> Mode:
        return Mode(self.out.mode)

    @property
    def failsafe(self) -> str | None:
        """Why a failsafe fired ("pose", "link", "geofence"), None if none did."""
        return FAILSAFES[self.out.failsafe]

    @property
    def setpoint(self) -> np.ndarray:
        """The set point (3,) [m, world] of hover and landing."""
        return np.array(self.out.position, dtype=float)

    @property
    def yaw(self) -> float:
        return float(self.out.yaw)

    def step(self, time: float, pose_age: float, link_age: float, position, yaw: float) -> int:
        """One tick at ``time`` [s]; returns the events (``SWITCHED``, ...)."""
        feed = self._input
        feed.time, feed.pose_age, feed.link_age = time, pose_age, link_age
        feed.position[0], feed.position[1], feed.position[2] = position[0:3]
        feed.yaw = yaw
        self._lib.hg_supervise(
            self.address, ctypes.byref(self.config), self._mission, ctypes.byref(feed)
        )
        return self.out.events

    def _at(self, position) -> int:
        self._position[:] = _floats(position, 3)
        return self._position.ctypes.data

    def takeoff(self, time: float, position, yaw: float, height: float, duration: float) -> bool:
        """Climb from ``position`` to ``height`` [m] in ``duration`` [s]; False if refused."""
        at = self._at(position)
        return bool(self._lib.hg_supervisor_takeoff(self.address, time, at, yaw, height, duration))

    def goto(self, time: float, target, yaw: float | None, duration: float) -> bool:
        """Move the hover's set point to ``target`` [m]; False unless hovering."""
        yaw = np.nan if yaw is None else yaw
        at = self._at(target)
        return bool(self._lib.hg_supervisor_goto(self.address, time, at, yaw, duration))

    def land(self, position, yaw: float) -> bool:
        """Land from ``position``; False unless hovering or flying a plan."""
        return bool(
            self._lib.hg_supervisor_land(self.address, self._mission, self._at(position), yaw)
        )

    def stop(self) -> None:
        """Motors off at once."""
        self._lib.hg_supervisor_stop(self.address, self._mission)

    def hold(self, position, yaw: float, until: float = np.inf) -> bool:
        """Hover at ``position`` [m] and ``yaw`` [rad] until ``until`` [s]; False if refused
        (a number not finite)."""
        return bool(self._lib.hg_supervisor_hold(self.address, self._at(position), yaw, until))
