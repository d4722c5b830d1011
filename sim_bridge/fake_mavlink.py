"""A fake MAVLink 2 vehicle on UDP for the real :class:`~drivers.mavlink.link.MavlinkLink`.

It listens like an autopilot's UDP port (the station connects with ``udpout://host:port``),
or also sends to a station that listens from the start (``station``; the station on
``udpin://host:port``, as an autopilot streams to a GCS port). It answers the last sender of
a datagram that held a correctly signed frame (without a key: any decoded frame) from the
station's system, the system of the first accepted message that is not the vehicle's own
(its own frames echoed back introduce nobody); until one has, the first datagram's sender
(:class:`~drivers.mavlink.peer.PeerAddress`). Only messages from the station's system count
as heard from it (:attr:`~FakeMavlinkVehicle.last_packet`, which the link-loss failsafe
reads); the others are counted in ``counters["not_station"]``. Every datagram is parsed
by pymavlink's own MAVLink 2 codec (one datagram holds whole frames; a partial frame left at
its end is dropped). The vehicle hands a :class:`~sim_bridge.firmware_interface.Firmware`,
the same plug-in the fake Crazyflie drives, only decoded things in the world frame
(conventions in :mod:`drivers.mavlink.protocol`), and turns the firmware's log values into
telemetry.

MAVLink implemented:

- ``HEARTBEAT`` out at ``heartbeat_rate`` (quadrotor, armed flag, state); the GCS's counted;
- ``COMMAND_LONG`` → ``COMMAND_ACK``: arm/disarm, force disarm (stop), take-off, land and the
  private START_PLAN (:mod:`sim_bridge.vehicle_commands`); a started slot refuses uploads
  until a stop; a refused command does not stop the datagram's other messages;
- ``TUNNEL`` with the chunking payload type to the firmware's onboard app, the C receiver
  and its two slots taking 128-byte packets
  (:meth:`~sim_bridge.onboard_app.OnboardApp.feed`), its ACKs sent back as ``TUNNEL``; the
  rod-pose payload; ``ATT_POS_MOCAP`` for the drone's pose;
- ``TIMESYNC`` requests answered with the vehicle clock [ns since boot];
- telemetry at ``telemetry_rate``: ``ATTITUDE``, ``NAMED_VALUE_FLOAT`` hook angles,
  ``NAMED_VALUE_INT`` mission state, slot and plan id, then ``LOCAL_POSITION_NED``; ``SYS_STATUS``
  (battery) once a second.

With a signing key every message out is signed, and every incoming message that is unsigned
or wrongly signed (bad signature, replayed or stale timestamp), of any message id, is refused
(:class:`~drivers.mavlink.signing.SigningCodec`): it is dropped without an answer and counted
by message name in :attr:`FakeMavlinkVehicle.refused`; it moves no signing timestamp, does not
count as heard from the station (:attr:`~FakeMavlinkVehicle.last_packet`) and does not turn
the vehicle's messages to its sender (:attr:`~FakeMavlinkVehicle.peer`).

With a :class:`~sim_bridge.radio.RadioModel` every datagram in and out passes it (one frame
is one packet of up to 280 bytes; rate cap, latency, bursty loss, blackouts), as over the
fake Crazyflie's radio; the simple ``loss`` and :meth:`FakeMavlinkVehicle.blackout` knobs
apply before it.

Not implemented (counted in ``counters["unhandled"]``): parameters, missions, MAVFTP, modes,
``COMMAND_INT``, setpoint streams, ``VISION_POSITION_ESTIMATE`` and ``ODOMETRY`` input, the
``SETUP_SIGNING`` message.
"""

import argparse
import asyncio
import contextlib
import logging
import math
import time
from collections import Counter

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from drivers.errors import InputError, ProtocolError
from drivers.mavlink.peer import PeerAddress, parse_datagram
from drivers.mavlink.protocol import (
    HOOK_ALPHA,
    HOOK_BETA,
    MISSION_SLOT,
    MISSION_STATE,
    PLAN_ID,
    ROD_POSE_PAYLOAD_TYPE,
    decode_rod_pose,
    euler_to_mavlink,
    load_signing_key,
    ned_to_world,
    quaternion_from_mavlink,
    signing_timestamp,
    world_to_ned,
)
from drivers.mavlink.signing import SigningCodec
from drivers.mavlink.telemetry import NO_BATTERY
from drivers.protocol.chunking import TUNNEL_FRAMING, TUNNEL_PAYLOAD_TYPE
from sim_bridge.firmware_interface import Firmware, MocapEchoFirmware
from sim_bridge.onboard_app import MAX_BUNDLE, AppEvent
from sim_bridge.radio import (
    MAVLINK_PACKET_SIZE,
    RadioModel,
    add_radio_arguments,
    radio_from_arguments,
)
from sim_bridge.vehicle_commands import VehicleCommands

logger = logging.getLogger(__name__)

_NAMES = {message_id: cls.msgname for message_id, cls in mavlink.mavlink_map.items()}
_LINK_UP = frozenset({"TIMESYNC", "COMMAND_LONG", "TUNNEL"})
"""Messages that show the station's link is up (a held-back radio impairment starts)."""


def _message_name(frame: bytes) -> str:
    """The message name in a raw MAVLink 2 frame's header, or ``unknown``."""
    if len(frame) < 10 or frame[0] != mavlink.PROTOCOL_MARKER_V2:
        return "unknown"
    return _NAMES.get(int.from_bytes(frame[7:10], "little"), "unknown")


class FakeMavlinkVehicle(asyncio.DatagramProtocol):
    """The fake vehicle's UDP end (module docstring).

    Parameters
    ----------
    firmware
        What receives decoded traffic and supplies log values (``stateEstimate.x`` …); its
        onboard app takes the upload in ``TUNNEL`` packets from here on
        (:meth:`~sim_bridge.onboard_app.OnboardApp.set_packet_size`), so it must be fresh.
    host, port
        Where to listen (port 0: any free port, see :attr:`uri`).
    system, component
        The vehicle's MAVLink ids.
    signing_key
        32-byte secret or the path of a key file
        (:func:`~drivers.mavlink.protocol.load_signing_key`); None: no signing.
    heartbeat_rate, telemetry_rate
        Messages per second [Hz].
    max_bundle
        Largest blob a slot accepts [bytes], at most the onboard app's
        (:data:`~sim_bridge.onboard_app.MAX_BUNDLE`).
    loss
        Probability that an incoming datagram is lost (seeded by ``seed``).
    clock_skew
        Relative rate error of the vehicle clock.
    radio
        The radio model between station and vehicle (its ``max_size`` must hold a frame:
        :data:`~sim_bridge.radio.MAVLINK_PACKET_SIZE`); None: datagrams pass at once.
    station
        The (host, port) of a listening station to send to from the start; None: wait for
        the station's datagrams.

    Use ``async with FakeMavlinkVehicle(...) as fake:``; :attr:`counters` counts by kind.
    """

    def __init__(
        self,
        firmware: Firmware,
        *,
        host: str = "127.0.0.1",
        port: int = 14550,
        system: int = 1,
        component: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
        signing_key: bytes | str | None = None,
        heartbeat_rate: float = 1.0,
        telemetry_rate: float = 50.0,
        max_bundle: int = MAX_BUNDLE,
        loss: float = 0.0,
        seed: int = 0,
        clock_skew: float = 0.0,
        radio: RadioModel | None = None,
        station: tuple[str, int] | None = None,
    ) -> None:
        if not 0 <= port <= 65535 or not 0 <= loss < 1 or not abs(clock_skew) < 0.1:
            raise InputError(f"port {port}, loss {loss} or clock_skew {clock_skew} out of range")
        if not (heartbeat_rate > 0 and telemetry_rate > 0):
            raise InputError("heartbeat_rate and telemetry_rate must be > 0 Hz")
        if isinstance(signing_key, str):
            signing_key = load_signing_key(signing_key)
        self.firmware = firmware
        self.radio = radio
        self.host, self.port = host, port
        self.system = system
        self.heartbeat_rate, self.telemetry_rate = heartbeat_rate, telemetry_rate
        self.loss, self.clock_skew = loss, clock_skew
        firmware.app.set_packet_size(TUNNEL_FRAMING.packet_size, max_bundle)
        self.counters: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        """Messages refused by signing, by message name."""
        self.last_packet = -math.inf
        """Vehicle-clock time [s] of the last accepted message from the station's system
        (for link watchdogs)."""
        self._rng = np.random.default_rng(seed)
        self._mav = SigningCodec(self, srcSystem=system, srcComponent=component)
        self._mav.robust_parsing = True
        if signing_key is not None:
            if len(signing_key) != 32:
                raise InputError(f"signing_key: expected 32 bytes, got {len(signing_key)}")
            signing = self._mav.signing
            signing.secret_key = bytes(signing_key)
            signing.sign_outgoing = True
            signing.link_id = 0
            signing.timestamp = signing_timestamp(time.time())
        self._boot = time.monotonic()
        self._transport: asyncio.DatagramTransport | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._peer = PeerAddress(
            "fake MAVLink vehicle",
            signed=signing_key is not None,
            introduces=lambda message: message.get_srcSystem() != system,
            address=station,
            answer_first=True,
        )
        self._quiet_until = -math.inf
        self._timers: list[asyncio.Task] = []
        self._commands = VehicleCommands(firmware, self.counters, self.drone_time, self._mav.send)

    # -- life cycle ---------------------------------------------------------------------

    async def __aenter__(self) -> "FakeMavlinkVehicle":
        loop = self._loop = asyncio.get_running_loop()
        await loop.create_datagram_endpoint(lambda: self, local_addr=(self.host, self.port))
        self._timers = [
            asyncio.create_task(self._every(1 / self.heartbeat_rate, self._send_heartbeat)),
            asyncio.create_task(self._every(1 / self.telemetry_rate, self._send_telemetry)),
        ]
        return self

    async def __aexit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        """Stop the timers and close the socket."""
        for timer in self._timers:
            timer.cancel()
        if self._transport is not None:
            self._transport.close()

    @property
    def uri(self) -> str:
        """The station's URI for this vehicle (``udpout://host:port``)."""
        if self._transport is None:
            raise InputError("fake MAVLink vehicle: not started")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return f"udpout://{host}:{port}"

    def drone_time(self) -> float:
        """The vehicle clock [s since boot], running ``1 + clock_skew`` times the real one."""
        return (time.monotonic() - self._boot) * (1 + self.clock_skew)

    def blackout(self, duration: float) -> None:
        """Drop every datagram in and out for ``duration`` [s] from now."""
        self._quiet_until = time.monotonic() + duration

    @property
    def armed(self) -> bool:
        """True from an accepted arm to the next disarm or stop."""
        return self._commands.armed

    @property
    def peer(self) -> tuple[str, int] | None:
        """The address the vehicle sends to (module docstring); None before any datagram
        unless a ``station`` was given."""
        return self._peer.address

    @property
    def blacked_out(self) -> bool:
        """True during a :meth:`blackout`."""
        return time.monotonic() < self._quiet_until

    def verified_crc(self, slot: int) -> int | None:
        """CRC-32 of the verified blob in ``slot``, None if none is verified."""
        return self.firmware.app.verified_crc(slot)

    async def _every(self, period: float, action) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time()
        while True:
            action()
            deadline = max(deadline + period, loop.time())
            await asyncio.sleep(deadline - loop.time())

    # -- datagram I/O ---------------------------------------------------------------------

    def connection_made(self, transport) -> None:
        self._transport = transport

    def write(self, frame: bytes) -> None:
        """The codec's output: one frame to the peer (called by pymavlink's ``send``)."""
        transport = self._transport
        if transport is None or transport.is_closing() or self._peer.address is None:
            return
        if self.blacked_out:
            self.counters["blacked_out"] += 1
            return
        frame, peer = bytes(frame), self._peer.address
        if self.radio is not None:
            sent = self._through(self.radio.downlink, frame)
            if sent is not None:
                self._loop.call_at(sent[0], self._deliver, sent[1], peer)
            return
        self._deliver(frame, peer)

    def _through(self, channel, data: bytes) -> tuple[float, bytes] | None:
        """When ``data`` handed to ``channel`` now arrives and what arrives, None if lost."""
        if len(data) > channel.config.max_size:
            self.counters["oversize"] += 1
            return None
        sent = channel.send(data, self._loop.time())
        if sent is None:
            self.counters["radio_lost"] += 1
        return sent

    def _deliver(self, frame: bytes, peer) -> None:
        transport = self._transport
        if transport is not None and not transport.is_closing():
            transport.sendto(frame, peer)
            self.counters["sent"] += 1

    def datagram_received(self, data: bytes, addr) -> None:
        if self.blacked_out:
            self.counters["blacked_out"] += 1
            return
        if self.loss and self._rng.random() < self.loss:
            self.counters["lost"] += 1
            return
        if self.radio is not None:
            sent = self._through(self.radio.uplink, bytes(data))
            if sent is not None:
                self._loop.call_at(sent[0], self._arrived, sent[1], addr)
            return
        self._arrived(data, addr)

    def _arrived(self, data: bytes, addr) -> None:
        if self._transport is None or self._transport.is_closing():
            return
        messages = parse_datagram(self._mav, data)
        first = self._peer.address is None
        self._peer.offer(addr, messages)  # before acting on them: answers go to the peer
        self._act(messages)
        if first:  # a new ground station: tell it at once who is here
            self._send_heartbeat()

    def handle_datagram(self, data: bytes) -> None:
        """Parse one datagram and act on every message in it; never raises on bad bytes."""
        self._act(parse_datagram(self._mav, data))

    def _act(self, messages: list) -> None:
        """Handle each accepted message; a refused one (``BAD_DATA``) is only counted. Only
        a message from the station counts as received and refreshes :attr:`last_packet`."""
        for message in messages:
            kind = message.get_type()
            if kind == "BAD_DATA":
                self._bad(message)
                continue
            if self._from_station(message):
                self.counters["received"] += 1
                self.last_packet = self.drone_time()
            else:
                self.counters["not_station"] += 1
            handler = self._HANDLERS.get(kind)
            if handler is None:
                self.counters["unhandled"] += 1
                continue
            if kind in _LINK_UP and self.radio is not None and self.radio.impair():
                logger.info("radio impairment on from the first %s", kind)
            try:
                handler(self, message)
            except ProtocolError as error:
                self.counters["malformed"] += 1
                logger.debug("malformed %s: %s", kind, error)

    def _from_station(self, message) -> bool:
        """Whether ``message`` is from the station's system; while none is known (datagrams
        fed by :meth:`handle_datagram`), from any system but the vehicle's own."""
        station = self._peer.system
        source = message.get_srcSystem()
        return source == station if station is not None else source != self.system

    def _bad(self, message) -> None:
        if "signature" not in str(message.reason):
            self.counters["malformed"] += 1
            return
        name = _message_name(bytes(message.data))
        signed = len(message.data) > 2 and message.data[2] & mavlink.MAVLINK_IFLAG_SIGNED
        self.counters["refused_bad_signature" if signed else "refused_unsigned"] += 1
        self.refused[name] += 1
        logger.info("refused %s %s", "wrongly signed" if signed else "unsigned", name)

    # -- messages -----------------------------------------------------------------------

    def _heartbeat(self, message) -> None:
        self.counters["gcs_heartbeats"] += 1

    def _command(self, message) -> None:
        if message.target_system not in (0, self.system):
            self.counters["other_system"] += 1
            return
        self.counters["commands"] += 1
        self._mav.send(self._commands.answer(message))

    def _tunnel(self, message) -> None:
        length = message.payload_length
        if not 0 < length <= len(message.payload):
            raise ProtocolError(f"tunnel: payload_length {length}")
        payload = bytes(message.payload[:length])
        if message.payload_type == TUNNEL_PAYLOAD_TYPE:
            self.counters["chunks"] += 1
            self.firmware.flying_slot(self.drone_time())  # a due plan flies: its slot refuses
            answer = self.firmware.app.feed(payload)
            if answer.event is AppEvent.CORRUPTED:
                self.counters["corrupted"] += 1
            elif answer.event is AppEvent.MALFORMED:
                self.counters["malformed"] += 1
            reply = answer.reply
            if reply is not None:
                target = (message.get_srcSystem(), message.get_srcComponent())
                padded = list(reply) + [0] * (128 - len(reply))
                self._mav.send(
                    mavlink.MAVLink_tunnel_message(*target, TUNNEL_PAYLOAD_TYPE, len(reply), padded)
                )
        elif message.payload_type == ROD_POSE_PAYLOAD_TYPE:
            _, position, quaternion = decode_rod_pose(payload)
            self.counters["pose_rod"] += 1
            self.firmware.on_pose("rod", position, quaternion, self.drone_time())
        else:
            self.counters["unhandled"] += 1

    def _mocap(self, message) -> None:
        values = np.array([message.x, message.y, message.z, *message.q], dtype=float)
        if not np.all(np.isfinite(values)):
            raise ProtocolError("ATT_POS_MOCAP: non-finite value")
        self.counters["pose_drone"] += 1
        position, quaternion = ned_to_world(values[:3]), quaternion_from_mavlink(values[3:])
        self.firmware.on_pose("drone", position, quaternion, self.drone_time())

    def _timesync(self, message) -> None:
        if message.tc1 == 0:
            now_ns = round(self.drone_time() * 1e9)
            self._mav.send(mavlink.MAVLink_timesync_message(now_ns, message.ts1))

    _HANDLERS = {  # noqa: RUF012 (a class-level dispatch table)
        "HEARTBEAT": _heartbeat,
        "COMMAND_LONG": _command,
        "TUNNEL": _tunnel,
        "ATT_POS_MOCAP": _mocap,
        "TIMESYNC": _timesync,
    }

    # -- outgoing -----------------------------------------------------------------------

    def _send_heartbeat(self) -> None:
        mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        beat = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, mode, 0, state, 3
        )
        self._mav.send(beat)

    def _send_telemetry(self) -> None:
        if self._peer.address is None:
            return
        now = self.drone_time()
        stamp = round(now * 1000) % 2**32
        values = self.firmware.log_values(now)

        def get(name: str) -> float:
            return float(values.get(name, 0.0))

        names = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw")
        state = [get(f"stateEstimate.{name}") for name in names]
        send = self._mav.send
        send(mavlink.MAVLink_attitude_message(stamp, *euler_to_mavlink(*state[6:]), 0, 0, 0))
        for name, key in ((HOOK_ALPHA, "hook.alpha"), (HOOK_BETA, "hook.beta")):
            send(mavlink.MAVLink_named_value_float_message(stamp, name.encode(), get(key)))
        for name, key in (
            (MISSION_STATE, "mission.state"),
            (MISSION_SLOT, "mission.slot"),
            (PLAN_ID, "mission.plan_id"),
        ):
            raw = get(key)
            if not math.isfinite(raw):  # no number to send: the station keeps the last
                continue
            value = (int(raw) + 2**31) % 2**32 - 2**31  # wrapped into int32
            send(mavlink.MAVLink_named_value_int_message(stamp, name.encode(), value))
        self.counters["telemetry"] += 1
        if (self.counters["telemetry"] - 1) % max(1, round(self.telemetry_rate)) == 0:
            volts = get("pm.vbat")
            millivolts = NO_BATTERY  # the vehicle does not know
            if math.isfinite(volts):
                millivolts = min(0xFFFE, max(0, round(volts * 1000)))
            status = (0, 0, 0, 0, millivolts, -1, -1, 0, 0, 0, 0, 0, 0)
            send(mavlink.MAVLink_sys_status_message(*status))
        position, velocity = world_to_ned(state[:3]), world_to_ned(state[3:6])
        send(mavlink.MAVLink_local_position_ned_message(stamp, *position, *velocity))


async def serve(firmware: Firmware, **options) -> None:
    """Run a fake vehicle until cancelled (``options`` as for :class:`FakeMavlinkVehicle`)."""
    async with FakeMavlinkVehicle(firmware, **options) as fake:
        logger.info("fake MAVLink vehicle: connect with %s", fake.uri)
        print(f"fake_mavlink: {fake.uri}", flush=True)
        await asyncio.Event().wait()


def main(argv: list[str] | None = None) -> None:
    """``python -m sim_bridge.fake_mavlink``: a :class:`MocapEchoFirmware` behind MAVLink."""
    parser = argparse.ArgumentParser(description="A fake MAVLink 2 vehicle on UDP.")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=14550, help="UDP port (0: any free one)")
    parser.add_argument("--signing-key", help="key file: 32 raw bytes or 64 hex digits")
    parser.add_argument("--loss", type=float, default=0.0, help="incoming loss, 0 … 1")
    parser.add_argument("--telemetry-rate", type=float, default=50.0, help="[Hz]")
    parser.add_argument("--log-level", default="INFO")
    add_radio_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level)
    options = dict(host=args.host, port=args.port, signing_key=args.signing_key, loss=args.loss)
    options["telemetry_rate"] = args.telemetry_rate
    options["radio"] = radio_from_arguments(args, max_size=MAVLINK_PACKET_SIZE)
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(serve(MocapEchoFirmware(), **options))


if __name__ == "__main__":
    main()
