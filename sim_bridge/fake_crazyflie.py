"""A fake Crazyflie that unmodified cflib connects to over ``udp://host:port``.

Every datagram in and out passes the :class:`~sim_bridge.radio.RadioModel` (rate cap,
latency, bursty loss, blackouts). The fake decodes CRTP and hands the
:class:`Firmware` only decoded things, and the app channel's packets whole (as the drone's
app channel hands them to its mission app); the firmware supplies the log values.

CRTP implemented (protocols §1):

- LINKCTRL: echo (channel 0, cflib's latency ping), link source "Bitcraze Crazyflie"
  (channel 1), null packets answered with a null packet (cflib's UDP scan);
- PLATFORM: protocol version (channel 1); the app channel (channel 2), each packet to
  :meth:`Firmware.on_app` and its reply back: the chunked bundle upload into two slots and
  the mission commands of :mod:`drivers.crazyflie.commands` (clock, start, shift, version),
  handled by the onboard core's mission app (:class:`~sim_bridge.onboard_app.OnboardApp`:
  the START verdicts, the flying slot refusing uploads, an upload into a slot that waits
  for its start cancelling that start); the app channel rather than memory writes: see
  :mod:`drivers.crazyflie.link`;
- LOGGING and PARAM (:mod:`sim_bridge.crtp_log_param`);
- MEM: memory count (none);
- LOCALIZATION: external pose (generic channel, ``EXT_POSE``), external position (channel 0,
  x, y, z as float32), emergency stop; APP port channel 1: the rod pose (lab §11), accepted at
  most every 16 ms as the AIMotionLab firmware does (both poses as
  :mod:`drivers.protocol.crtp_pose` lays them out);
- SETPOINT_HL: take-off, land, absolute go-to, stop; SUPERVISOR: arm/disarm.

No number from outside that is not finite reaches the firmware: a pose or a high-level
command with one (or with a coordinate beyond :data:`MAX_COORDINATE`, or a duration that is
not positive) is dropped and counts as malformed, as does any packet its handler cannot
decode; the first on each port and channel is logged. A float parameter written with a
number that is not finite keeps its value (counted as malformed; the reply, which cflib
waits for, gives the value kept).

Not implemented (counted in ``counters["unhandled"]``): console, low-level and generic
setpoints (counted only), trajectory memory and the high-level trajectory commands, relative go-to,
memory read/write, parameter set-by-name and persistence, log TOC v1 and raw-memory log
variables, the supervisor's state queries, firmware version queries, safelink.
"""

import argparse
import asyncio
import contextlib
import logging
import struct
from collections import Counter
from typing import ClassVar

import numpy as np

from drivers.errors import InputError, ProtocolError
from drivers.protocol.crtp_pose import (
    EXTERNAL_POSE_CHANNEL,
    EXTERNAL_POSE_SIZE,
    EXTERNAL_POSE_TYPE,
    ROD_POSE_CHANNEL,
    ROD_POSE_SIZE,
    decode_external_pose,
    decode_rod_pose,
)
from sim_bridge.crtp import CrtpPacket, Port, decode_crtp, encode_crtp
from sim_bridge.crtp_log_param import LogParamPorts
from sim_bridge.firmware_interface import Body, DroneCommand, Firmware, MocapEchoFirmware
from sim_bridge.onboard_app import AppEvent
from sim_bridge.radio import RadioModel, add_radio_arguments, radio_from_arguments

logger = logging.getLogger(__name__)

PROTOCOL_VERSION = 10
"""CRTP protocol version reported to cflib (≥ 4 selects the v2 TOCs)."""
APP_CHANNEL = 2
ROD_POSE_INTERVAL = 0.016
"""Rod poses closer together than this [s] are dropped (AIMotionLab firmware, lab §11)."""
MAX_COORDINATE = 1000.0
"""Largest magnitude of a pose's coordinate [m] and of a high-level command's numbers [m,
rad, s] the fake takes: no mocap arena reaches a kilometre, so a number beyond is garbage
(as far as float32 reaches, a control law on it would overflow)."""
_COUNTED = {
    AppEvent.CORRUPTED: "corrupted",
    AppEvent.MALFORMED: "malformed",
    AppEvent.SHIFT: "shift",
}
"""App-channel outcomes counted in ``counters``."""


class FakeCrazyflie(LogParamPorts, asyncio.DatagramProtocol):
    """The fake drone's radio end: a UDP server speaking CRTP (module docstring).

    Parameters
    ----------
    firmware
        What receives decoded traffic and supplies log values.
    radio
        The radio model between station and drone; a perfect-enough default radio if None.
    host, port
        Where to listen; cflib's scan probes 127.0.0.1:19850–19859.
    clock_skew
        Relative rate error of the drone clock (the firmware's ``usecTimestamp`` was off by
        1.18 % for a decade, protocols §1.9, which does not say in which direction).

    Use ``async with FakeCrazyflie(...) as fake:``; :attr:`counters` counts packets by kind.
    """

    def __init__(
        self,
        firmware: Firmware,
        radio: RadioModel | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 19850,
        clock_skew: float = 0.0,
    ) -> None:
        if not 0 <= port <= 65535:
            raise InputError(f"port: expected 0 … 65535, got {port}")
        if not abs(clock_skew) < 0.1:
            raise InputError(f"clock_skew: expected |skew| < 0.1, got {clock_skew!r}")
        self.clock_skew = float(clock_skew)
        self.firmware = firmware
        self.radio = radio or RadioModel.create()
        self.host, self.port = host, port
        self._init_log_param()
        self.counters: Counter[str] = Counter()
        self.last_packet = -np.inf
        """Drone-clock time [s] of the last packet through the radio (for link watchdogs)."""
        self._transport: asyncio.DatagramTransport | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._boot = 0.0
        self._peer: tuple[str, int] | None = None
        self._last_rod = -np.inf
        self._logged: set[tuple[int, int]] = set()
        """(port, channel) whose first malformed packet was logged."""

    async def __aenter__(self) -> "FakeCrazyflie":
        self._loop = asyncio.get_running_loop()
        self._boot = self._loop.time()
        await self._loop.create_datagram_endpoint(lambda: self, local_addr=(self.host, self.port))
        return self

    async def __aexit__(self, *exc_info) -> None:
        self.close()

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port); the port is the real one if 0 was asked for."""
        if self._transport is None:
            raise InputError("fake crazyflie: not started")
        return self._transport.get_extra_info("sockname")[:2]

    @property
    def uri(self) -> str:
        """The cflib URI of this fake."""
        host, port = self.address
        return f"udp://{host}:{port}"

    def drone_time(self) -> float:
        """The drone clock [s since boot], running ``1 + clock_skew`` times the loop's clock."""
        return (self._loop.time() - self._boot) * (1 + self.clock_skew) if self._loop else 0.0

    def verified_crc(self, slot: int) -> int | None:
        """CRC-32 of the firmware's verified upload in ``slot``, None if none is verified."""
        return self.firmware.app.verified_crc(slot)

    def close(self) -> None:
        """Stop logging and close the socket."""
        self.close_blocks()
        if self._transport is not None:
            self._transport.close()

    # -- datagram I/O through the radio -------------------------------------------------

    def connection_made(self, transport) -> None:
        self._transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        now = self._loop.time()
        if not 1 <= len(data) <= 31:
            self.counters["malformed"] += 1
            return
        sent = self.radio.uplink.send(data, now)
        if sent is not None:
            self._loop.call_at(sent[0], self._handle, sent[1], addr)

    def _send(self, packet: CrtpPacket, addr) -> None:
        if self._transport is None or self._transport.is_closing() or addr is None:
            return
        raw = encode_crtp(packet)
        sent = self.radio.downlink.send(raw, self._loop.time())
        if sent is not None:
            self._loop.call_at(sent[0], self._deliver, sent[1], addr)

    def _deliver(self, raw: bytes, addr) -> None:
        if self._transport is not None and not self._transport.is_closing():
            self._transport.sendto(raw, addr)
            self.counters["sent"] += 1

    def handle_datagram(self, raw: bytes, addr=None) -> None:
        """One datagram as the radio delivers it (past its impairments), replies to ``addr``
        (none if None): what a test or a fuzzer feeds the fake directly."""
        self._handle(raw, addr)

    def _handle(self, raw: bytes, addr) -> None:
        try:
            packet = decode_crtp(raw)
        except ProtocolError:
            self.counters["malformed"] += 1
            return
        self.counters["received"] += 1
        self.last_packet = self.drone_time()
        if packet.is_null:
            self._send(packet, addr)
            return
        self._peer = addr
        handler = self._HANDLERS.get(packet.port)
        try:
            reply = handler(self, packet) if handler else None
        except (ProtocolError, struct.error, IndexError) as error:
            self._malformed(packet, error)
            return
        if handler is None or reply is NotImplemented:
            self.counters["unhandled"] += 1
        elif reply is not None:
            self._send(reply, addr)

    def _malformed(self, packet: CrtpPacket, error: Exception | str) -> None:
        """Count a dropped packet; log the first of its port and channel."""
        self.counters["malformed"] += 1
        if (packet.port, packet.channel) not in self._logged:
            self._logged.add((packet.port, packet.channel))
            logger.warning(
                "malformed packet on port %d channel %d dropped (%s); further ones there are "
                "only counted",
                packet.port,
                packet.channel,
                error,
            )

    # -- ports --------------------------------------------------------------------------

    def _linkctrl(self, packet: CrtpPacket):
        if packet.channel == 0:
            return packet
        if packet.channel == 1:
            return CrtpPacket(Port.LINKCTRL, 1, b"Bitcraze Crazyflie")
        return NotImplemented

    def _platform(self, packet: CrtpPacket):
        if packet.channel == 1 and packet.data[:1] == b"\x00":
            return CrtpPacket(Port.PLATFORM, 1, bytes([0, PROTOCOL_VERSION]))
        if packet.channel == 0 and packet.data[:1] == b"\x01":
            self._command(DroneCommand("arm" if packet.data[1] else "disarm"))
            return None
        if packet.channel == APP_CHANNEL:
            self.counters["app"] += 1
            if self.radio.impair():  # the station's link is up: the held-back loss starts
                logger.info("radio impairment on from the first app-channel packet")
            answer = self.firmware.on_app(packet.data, self.drone_time())
            if answer.event in _COUNTED:
                self.counters[_COUNTED[answer.event]] += 1
            if answer.reply is not None:
                self._send(CrtpPacket(Port.PLATFORM, APP_CHANNEL, answer.reply), self._peer)
            return None
        return NotImplemented

    def _command(self, command: DroneCommand) -> None:
        self.counters["commands"] += 1
        self.counters[f"command {command.kind}"] += 1
        self.firmware.on_command(command, self.drone_time())

    def _mem(self, packet: CrtpPacket):
        if packet.channel == 0 and packet.data[:1] == b"\x01":
            return CrtpPacket(Port.MEM, 0, bytes([1, 0]))
        return NotImplemented

    def _pose(self, body: Body, position: np.ndarray, quaternion: np.ndarray | None) -> None:
        self.counters[f"pose_{body}"] += 1
        self.firmware.on_pose(body, position, quaternion, self.drone_time())

    def _localization(self, packet: CrtpPacket):
        if packet.channel == 0 and len(packet.data) == 12:
            position = np.array(struct.unpack("<3f", packet.data), dtype=float)
            self._pose("drone", _checked_position("external position", position), None)
            return None
        if (
            packet.channel == EXTERNAL_POSE_CHANNEL
            and packet.data[:1] == bytes([EXTERNAL_POSE_TYPE])
            and len(packet.data) == EXTERNAL_POSE_SIZE
        ):
            position, quaternion = decode_external_pose(packet.data)
            self._pose("drone", _checked_position("external pose", position), quaternion)
            return None
        if packet.channel == 1 and packet.data[:1] == b"\x03":
            self._command(DroneCommand("emergency_stop"))
            return None
        return NotImplemented

    def _app_port(self, packet: CrtpPacket):
        if packet.channel != ROD_POSE_CHANNEL or len(packet.data) != ROD_POSE_SIZE:
            return NotImplemented
        position, quaternion = decode_rod_pose(packet.data)
        position = _checked_position("rod pose", position)
        now = self.drone_time()
        if now - self._last_rod <= ROD_POSE_INTERVAL:
            self.counters["rod_gated"] += 1
            return None
        self._last_rod = now
        self._pose("rod", position, quaternion)
        return None

    def _high_level(self, packet: CrtpPacket):
        command = packet.data[0]
        if command == 3:
            self._command(DroneCommand("stop"))
        elif command == 4 and len(packet.data) == 23:
            _, relative, x, y, z, yaw, duration = struct.unpack("<B?fffff", packet.data[1:])
            if relative:
                return NotImplemented  # relative go-to is not implemented
            _check_command("go-to", (x, y, z, yaw), duration)
            self._command(DroneCommand("goto", z, duration, yaw, (x, y, z)))
        elif command in (7, 8) and len(packet.data) == 15:
            _, height, yaw, current, duration = struct.unpack("<Bff?f", packet.data[1:])
            kind = "takeoff" if command == 7 else "land"
            _check_command(kind, (height, yaw), duration)
            self._command(DroneCommand(kind, height, duration, None if current else yaw))
        else:
            return NotImplemented
        return None

    def _supervisor(self, packet: CrtpPacket):
        if packet.channel == 1 and packet.data[:1] == b"\x01":
            self._command(DroneCommand("arm" if packet.data[1] else "disarm"))
            return None
        return NotImplemented

    def _setpoint(self, packet: CrtpPacket):
        self.counters["setpoints"] += 1

    _HANDLERS: ClassVar[dict] = {
        Port.LINKCTRL: _linkctrl,
        Port.PLATFORM: _platform,
        Port.LOGGING: LogParamPorts._logging,
        Port.PARAM: LogParamPorts._param,
        Port.MEM: _mem,
        Port.LOCALIZATION: _localization,
        Port.APP: _app_port,
        Port.SETPOINT_HL: _high_level,
        Port.SUPERVISOR: _supervisor,
        Port.COMMANDER: _setpoint,
        Port.COMMANDER_GENERIC: _setpoint,
    }


def _checked_position(what: str, position: np.ndarray) -> np.ndarray:
    """``position`` [m], or :class:`ProtocolError` if a coordinate is not finite or is beyond
    :data:`MAX_COORDINATE`."""
    if not np.all(np.abs(position) <= MAX_COORDINATE):  # NaN compares false
        raise ProtocolError(
            f"{what}: position {position.tolist()} not finite or beyond ±{MAX_COORDINATE:g} m"
        )
    return position


def _check_command(what: str, numbers: tuple[float, ...], duration: float) -> None:
    """:class:`ProtocolError` unless every number of a high-level command is finite and within
    ±:data:`MAX_COORDINATE` and its duration [s] positive."""
    if not (all(abs(v) <= MAX_COORDINATE for v in numbers) and 0 < duration <= MAX_COORDINATE):
        raise ProtocolError(
            f"{what}: numbers {numbers}, duration {duration}: not finite, beyond "
            f"±{MAX_COORDINATE:g} or the duration not positive"
        )


async def serve(firmware: Firmware, radio: RadioModel | None = None, **options) -> None:
    """Run a fake Crazyflie until cancelled (``options`` as for :class:`FakeCrazyflie`).

    Says ``fake_crazyflie: URI`` on standard output once it listens.
    """
    async with FakeCrazyflie(firmware, radio, **options) as fake:
        logger.info("fake crazyflie on %s", fake.uri)
        print(f"fake_crazyflie: {fake.uri}", flush=True)
        await asyncio.Event().wait()


def main(argv: list[str] | None = None) -> None:
    """``python -m sim_bridge.fake_crazyflie``: a :class:`MocapEchoFirmware` behind the radio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=19850, help="UDP port (0: any free one)")
    parser.add_argument("--log-level", default="INFO")
    add_radio_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level)
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(
            serve(MocapEchoFirmware(), radio_from_arguments(args), host=args.host, port=args.port)
        )


if __name__ == "__main__":
    main()
