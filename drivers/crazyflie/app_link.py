"""What both Crazyflie links share: CRTP packets for commands, poses and the app channel.

A link on cflib (:mod:`drivers.crazyflie.link`) and one on an asyncio datagram transport
(:mod:`drivers.crazyflie.datagram_link`) differ only in how a packet leaves
(:meth:`CrtpAppLink._put`, :meth:`CrtpAppLink._put_pose`) and how answers come in (both hand
app-channel payloads to :meth:`CrtpAppLink._on_app`). The rest is here, once:

- the drone's and the rod's mocap poses (:mod:`drivers.protocol.crtp_pose`);
- the bundle over the app channel, paced and acknowledged by :mod:`drivers.upload`;
- START (a refusal raises :class:`~drivers.errors.StartRefusedError` with the drone's status
  and reason), the clock exchange of :mod:`.commands` (the clock fit of
  :mod:`drivers.clock`) and VERSION (:meth:`CrtpAppLink.identify`), each resent until
  answered;
- arm (supervisor), take-off, land and stop (high-level commander), sent three times;
- the SHIFT correction of the flying plan, unanswered, newest wins (a mailbox like a pose's).
"""

import abc
import asyncio
import contextlib
import logging
import math
import struct

import numpy as np
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from drivers.clock import quickest_exchange, station_time
from drivers.crazyflie.commands import (
    CHUNKING_NIBBLE,
    COMMANDS_VERSION,
    ShiftCommand,
    StartRequest,
    TimeRequest,
    VersionRequest,
    decode_command,
    encode_command,
    is_command,
)
from drivers.crazyflie.sender import app_packet, crtp_packet
from drivers.errors import InputError, LinkError, ProtocolError, StartRefusedError
from drivers.link import PoseName, UploadReport
from drivers.link_base import LinkBase, check_pose
from drivers.protocol.bundle import FORMAT_VERSION as BUNDLE_FORMAT
from drivers.protocol.chunking import CRTP_FRAMING
from drivers.protocol.chunking import PROTOCOL_VERSION as UPLOAD_PROTOCOL
from drivers.protocol.crtp_pose import (
    EXTERNAL_POSE_CHANNEL,
    ROD_POSE_CHANNEL,
    ROD_POSE_PORT,
    encode_external_pose,
    encode_rod_pose,
)
from drivers.protocol.start import StartStatus
from drivers.upload import SlotUploads

logger = logging.getLogger(__name__)

UPLOAD_RATE = 350.0
"""Upload packets per second: the radio carries about 500/s; the drone's and the rod's
poses take 120 of them (60 Hz each) and must never queue behind the upload (at 450/s the
poses reached the drone up to 68 ms old during each upload, the estimate strayed by up to
3 cm and set the rod swinging: the hook 1.5 cm RMS off its plan before the grasp, against
0.15 cm at 350/s, measured in lockstep)."""
HL_STOP, HL_GOTO, HL_TAKEOFF, HL_LAND = 3, 4, 7, 8
SUPERVISOR_ARM = 1


class CrtpAppLink(LinkBase):
    """The wire-independent half of a Crazyflie link (module docstring).

    Parameters
    ----------
    uri
        The link's URI.
    options
        ``upload_rate`` [packets/s], ``upload_timeout`` [s], ``resend_after`` (of unanswered
        upload packets and commands, above the round trip [s]) and ``command_timeout`` [s].
    """

    def __init__(self, uri: str, options: dict) -> None:
        uploads = SlotUploads(
            uri,
            "drone",
            CRTP_FRAMING,
            rate=options["upload_rate"],
            timeout=options["upload_timeout"],
            resend_after=options["resend_after"],
        )
        super().__init__(uri, uploads)
        self._resend_after = options["resend_after"]
        self._command_timeout = options["command_timeout"]
        self._seq = 0
        self._pending: dict[tuple[int, int], asyncio.Future] = {}

    @abc.abstractmethod
    def _put(self, packet: CRTPPacket) -> None:
        """Queue ``packet`` for sending, in order; must not block."""

    @abc.abstractmethod
    def _put_pose(self, name: PoseName, packet: CRTPPacket) -> None:
        """Send ``packet``, the newest pose of ``name``; an older unsent one is superseded."""

    @abc.abstractmethod
    def _room(self) -> int:
        """How many packets :meth:`_put` takes now without queueing past its bound."""

    def _fail_pending(self, error: LinkError) -> None:
        for future in self._pending.values():
            if not future.done():
                future.set_exception(error)

    # -- request / reply on the app channel ---------------------------------------------

    def _on_app(self, data: bytes, received: float) -> None:
        if data and data[0] >> 4 == CHUNKING_NIBBLE:
            self._uploads.handle(data, received)
            return
        if not is_command(data):
            return
        try:
            reply = decode_command(data, from_drone=True)
        except ProtocolError:
            logger.debug("%s: malformed command reply %s", self.uri, data.hex())
            return
        future = self._pending.get((data[0], reply.seq))
        if future is not None and not future.done():
            future.set_result((reply, received))

    async def _request(self, request: TimeRequest | StartRequest | VersionRequest, timeout: float):
        """Send ``request`` until its reply arrives; (reply, time received) or LinkError."""
        self._check_open()
        raw = encode_command(request)
        key = (raw[0], request.seq)
        future = self._pending[key] = self._loop.create_future()
        try:
            async with asyncio.timeout(timeout):
                while True:
                    self._put(app_packet(raw))
                    with contextlib.suppress(TimeoutError):
                        async with asyncio.timeout(self._resend_after):
                            return await asyncio.shield(future)
        except TimeoutError:
            raise LinkError(
                f"{self.uri}: no answer to {type(request).__name__} within {timeout} s"
            ) from None
        finally:
            del self._pending[key]

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) % 256
        return self._seq

    async def _sync_clock(self, samples: int = 3) -> None:
        """Exchange clocks ``samples`` times; keep the one with the shortest round trip."""

        async def exchange():
            sent = station_time()
            with contextlib.suppress(LinkError):
                reply, received = await self._request(TimeRequest(self._next_seq()), 0.3)
                return sent, received, reply.drone_time_us * 1e-6
            return None

        best = await quickest_exchange(exchange, samples)
        if best is None:
            raise LinkError(f"{self.uri}: no answer to the clock exchange")
        self._clock.add(*best[1:])

    # -- DroneLink ----------------------------------------------------------------------

    async def identify(self) -> str:
        """Ask the mission app for its versions (VERSION); :class:`LinkError` if it does not
        answer within the command timeout or speaks other versions than this station."""
        try:
            reply, _ = await self._request(VersionRequest(self._next_seq()), self._command_timeout)
        except LinkError as error:
            raise LinkError(
                f"{error} (no hookgrasp mission app on the drone, or an old one)"
            ) from None
        said = (
            f"hookgrasp app: commands v{reply.commands}, upload protocol v{reply.upload}, "
            f"bundle format {reply.bundle}, {reply.slots} slots"
        )
        ours = (COMMANDS_VERSION, UPLOAD_PROTOCOL, BUNDLE_FORMAT)
        if (reply.commands, reply.upload, reply.bundle) != ours or reply.slots < 2:
            raise LinkError(
                f"{self.uri}: {said}; this station needs commands v{ours[0]}, upload protocol "
                f"v{ours[1]}, bundle format {ours[2]} and 2 slots"
            )
        return said

    async def upload(self, bundle: bytes, slot: int) -> UploadReport:
        return await self._uploads.upload(
            bundle,
            slot,
            lambda raw: self._put(app_packet(raw)),
            check_open=self._check_open,
            room=self._room,
        )

    async def start(self, slot: int, at_time: float) -> None:
        if slot not in self._uploads.crc:
            raise LinkError(f"{self.uri}: nothing was uploaded to slot {slot} on this link")
        start_us = max(0, round(self._clock.to_vehicle(at_time) * 1e6))
        request = StartRequest(self._next_seq(), slot, self._uploads.crc[slot], start_us)
        reply, _ = await self._request(request, self._command_timeout)
        if reply.status is not StartStatus.ACCEPTED:
            detail = f" ({reply.reason})" if reply.reason else ""
            raise StartRefusedError(
                f"{self.uri}: drone refused to start slot {slot}: {reply.status.name}{detail}",
                reply.status,
                reply.reason,
            )

    async def _repeat(self, packet: CRTPPacket, times: int = 3) -> None:
        self._check_open()
        for _ in range(times):
            self._put(packet)
            await asyncio.sleep(0.02)

    async def arm(self, armed: bool = True) -> None:
        """Send the supervisor's arming request (three times: no reply is awaited)."""
        data = bytes([SUPERVISOR_ARM, bool(armed)])
        await self._repeat(crtp_packet(CRTPPort.SUPERVISOR, 1, data))

    async def takeoff(self, height: float, duration: float) -> None:
        """Send the high-level take-off to ``height`` [m] over ``duration`` [s], keeping yaw."""
        if not (math.isfinite(height) and duration > 0):
            raise InputError(f"takeoff: height {height!r} m and duration {duration!r} s > 0")
        data = struct.pack("<BBff?f", HL_TAKEOFF, 0, height, 0.0, True, duration)
        await self._repeat(crtp_packet(CRTPPort.SETPOINT_HL, 0, data))

    async def goto(self, position, yaw: float, duration: float) -> None:
        """The high-level go-to, absolute, to ``position`` [m] and ``yaw`` [rad] in ``duration``
        [s] (three times: no reply)."""
        position = np.asarray(position, dtype=float)
        if position.shape != (3,) or not np.all(np.isfinite(position)) or not duration > 0:
            raise InputError(f"goto: position (3,) finite and duration > 0, got {position!r}")
        data = struct.pack("<BBBfffff", HL_GOTO, 0, False, *position, yaw, duration)
        await self._repeat(crtp_packet(CRTPPort.SETPOINT_HL, 0, data))

    async def land(self, duration: float = 3.0) -> None:
        """Send the high-level land to z = 0 over ``duration`` [s] (three times: no reply)."""
        data = struct.pack("<BBff?f", HL_LAND, 0, 0.0, 0.0, True, duration)
        await self._repeat(crtp_packet(CRTPPort.SETPOINT_HL, 0, data))

    async def stop(self) -> None:
        """Send the high-level stop, which turns the motors off (three times: no reply)."""
        await self._repeat(crtp_packet(CRTPPort.SETPOINT_HL, 0, bytes([HL_STOP, 0])))

    def send_pose(
        self, name: PoseName, position, quaternion, exposure_time: float | None = None
    ) -> None:
        """Queue the drone's or the rod's pose packet (:mod:`drivers.protocol.crtp_pose`); a
        number that is not finite or beyond float32 raises :class:`ProtocolError`.

        ``exposure_time`` [s, station clock] is checked (a non-finite one raises
        :class:`InputError`) but not carried: the CRTP external-pose packet (and the rod-pose
        packet) has no time field, and the Crazyflie firmware takes a pose as of its arrival.
        """
        position, quaternion, _ = check_pose(position, quaternion, exposure_time)
        if name == "drone":
            data = encode_external_pose(position, quaternion)
            packet = crtp_packet(CRTPPort.LOCALIZATION, EXTERNAL_POSE_CHANNEL, data)
        elif name == "rod":
            data = encode_rod_pose(position, quaternion)
            packet = crtp_packet(ROD_POSE_PORT, ROD_POSE_CHANNEL, data)
        else:
            raise InputError(f"pose name: expected 'drone' or 'rod', got {name!r}")
        if not self._closed:
            self._put_pose(name, packet)

    def send_shift(self, plan_id: int, shift, unloaded: bool = False) -> bool:
        shift = np.asarray(shift, dtype=float)
        if shift.shape != (3,) or not np.all(np.isfinite(shift)):
            raise InputError(f"shift: expected 3 finite numbers [m], got {shift!r}")
        command = ShiftCommand(self._next_seq(), plan_id, tuple(float(v) for v in shift), unloaded)
        if not self._closed:
            self._put_pose("shift", app_packet(encode_command(command)))
        return True
