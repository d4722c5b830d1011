"""The MAVLink :class:`~drivers.link.DroneLink` on pymavlink (``udpin://``, ``udpout://``,
``tcp://``, ``serial://``; every spelling of :mod:`drivers.mavlink.address`).

pymavlink is synchronous, so its connection lives in a :class:`~.port.Port` thread; every
batch of parsed messages is handed to the event loop with ``loop.call_soon_threadsafe``, and
the loop only ever queues messages for that thread. Nothing here blocks the loop.

What goes over the link (conventions in :mod:`.protocol`):

- a GCS ``HEARTBEAT`` at 1 Hz; the vehicle's heartbeats are its proof of life: none for
  ``loss_timeout`` and the link counts as lost (:meth:`MavlinkLink.statistics`);
- the drone's mocap pose as ``ATT_POS_MOCAP`` and the rod's as a private ``TUNNEL`` payload,
  each in a newest-wins mailbox; **quaternions are x, y, z, w here and w, x, y, z on the wire,
  positions world (z up) here and NED on the wire**; the conversion is done only in this
  module (and the fake vehicle);
- the bundle by :class:`~drivers.protocol.chunk_sender.ChunkSender` in ``TUNNEL`` messages
  (``TUNNEL_FRAMING``, ``payload_type`` ``TUNNEL_PAYLOAD_TYPE``), acknowledged by ``TUNNEL``
  messages from the vehicle, at a paced packet rate (:mod:`drivers.upload`);
- commands as ``COMMAND_LONG``, resent (``confirmation`` counting up) until a ``COMMAND_ACK``
  (:mod:`.commands`); anything but ``MAV_RESULT_ACCEPTED``, or no answer, raises
  :class:`LinkError` with the reason; a refused START raises
  :class:`~drivers.errors.StartRefusedError` with the ``StartStatus`` of the ACK and the
  words of the vehicle's ``STATUSTEXT``;
- the vehicle clock by ``TIMESYNC`` exchanges (offset from the shortest round trip, skew from
  a line through the last exchanges: :mod:`drivers.clock`), used to state START times on the
  vehicle clock;
- telemetry from ``LOCAL_POSITION_NED`` (one sample each), ``ATTITUDE``, ``SYS_STATUS`` and the
  named values of :mod:`.protocol`.

What every link shares (statistics, telemetry streams, close) is
:class:`drivers.link_base.LinkBase`.

MAVLink 2 signing: give ``signing_key`` (32 bytes, or the path of a key file in the format of
:func:`.protocol.load_signing_key`); then every message we send is signed and the vehicle's
messages must carry a valid signature. A vehicle that signs but is refused our messages
answers nothing; the errors then say why (we have no key, or the vehicle's signatures do not
match ours).
"""

import asyncio
import logging
import math
import time
from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from drivers.clock import keep_synchronised, quickest_exchange
from drivers.errors import InputError, LinkError, StartRefusedError
from drivers.link import PoseName, UploadReport
from drivers.link_base import LinkBase, check_pose
from drivers.mavlink.address import MavlinkUrlError, parse_mavlink_url
from drivers.mavlink.commands import CommandChannel, start_refusal
from drivers.mavlink.peer import is_vehicle_heartbeat
from drivers.mavlink.port import Port
from drivers.mavlink.protocol import (
    FORCE_DISARM,
    ROD_POSE_PAYLOAD_TYPE,
    START_PLAN,
    describe_heartbeat,
    encode_rod_pose,
    encode_start,
    load_signing_key,
    parse_start_refusal,
    quaternion_to_mavlink,
    world_to_ned,
)
from drivers.mavlink.telemetry import TelemetryAssembler
from drivers.protocol.chunking import TUNNEL_FRAMING, TUNNEL_PAYLOAD_TYPE
from drivers.upload import SlotUploads

logger = logging.getLogger(__name__)


def _tunnel(target: tuple[int, int], payload_type: int, payload: bytes):
    padded = list(payload) + [0] * (128 - len(payload))
    return mavlink.MAVLink_tunnel_message(*target, payload_type, len(payload), padded)


class MavlinkLink(LinkBase):
    """A connected MAVLink vehicle; make one with :meth:`connect` (or ``open_link``)."""

    def __init__(self, uri: str, key: bytes | None, options: dict) -> None:
        uploads = SlotUploads(
            uri,
            "vehicle",
            TUNNEL_FRAMING,
            rate=options["upload_rate"],
            timeout=options["upload_timeout"],
            resend_after=options["resend_after"],
            answer_within=options["command_timeout"] * options["command_attempts"],
        )
        super().__init__(uri, uploads)
        self.counters: Counter[str] = Counter()
        """``malformed``, ``bad_signature``, ``unsigned_refused``, ``other_system`` messages."""
        self._key = key
        self._options = options
        self._port: Port | None = None
        self._target: tuple[int, int] | None = None
        self._heartbeat_future: asyncio.Future = self._loop.create_future()
        self._vehicle_signs = False
        self._last_heartbeat = self._last_rx
        self._heartbeat_message = None
        self._timesync: dict[int, asyncio.Future] = {}
        self._commands = CommandChannel(
            uri,
            options["system"],
            options["command_timeout"],
            options["command_attempts"],
            send=lambda message: self._port.send(message),
            hint=self._hint,
        )
        self._telemetry = TelemetryAssembler()
        self._refusals: dict[int, str] = {}
        """Slot → the reason of the vehicle's last START refusal (its ``STATUSTEXT``)."""

    # -- connection ---------------------------------------------------------------------

    @classmethod
    async def connect(
        cls,
        uri: str,
        *,
        signing_key: bytes | str | Path | None = None,
        accept_unsigned: bool = False,
        system: int = 255,
        component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
        connect_timeout: float = 5.0,
        loss_timeout: float = 3.0,
        heartbeat_period: float = 1.0,
        command_timeout: float = 0.5,
        command_attempts: int = 3,
        upload_rate: float = 400.0,
        resend_after: float = 0.05,
        upload_timeout: float = 30.0,
        clock_interval: float = 2.0,
    ) -> "MavlinkLink":
        """Open the link, wait for the vehicle's heartbeat and synchronise the clocks.

        Parameters
        ----------
        uri
            ``udpin://host:port``, ``udpout://host:port``, ``tcp://host:port`` or
            ``serial:///dev/ttyACM0:57600``, or any other form that
            :func:`~drivers.mavlink.address.parse_mavlink_url` reads but ``udp://``, which
            is the Crazyflie's (its :class:`~drivers.mavlink.address.MavlinkUrlError` if
            none).
        signing_key
            MAVLink 2 signing secret (32 bytes) or the path of a key file; None: no signing.
        accept_unsigned
            With a key, still accept unsigned messages from the vehicle.
        system, component
            Our MAVLink ids (255 and the mission planner's 190 by default).
        connect_timeout
            Until the first vehicle heartbeat [s].
        loss_timeout
            Heartbeat silence after which the link counts as lost [s].
        heartbeat_period
            Period of our GCS heartbeat [s] (1 Hz is the MAVLink rule).
        command_timeout, command_attempts
            Wait for a ``COMMAND_ACK`` this long [s] per sending, and send this many times.
        upload_rate
            Upload ``TUNNEL`` messages per second: below the radio's packet rate (the
            simulated one carries 500/s), so that the upload never overflows its queue and
            poses and heartbeats still find room beside it.
        resend_after
            Resend timeout of upload packets [s] until the round trip is measured, and its
            ceiling after (:mod:`drivers.protocol.chunk_sender`); above the round trip.
        upload_timeout
            Give an upload up after this long [s].
        clock_interval
            Period of the ``TIMESYNC`` exchanges [s].

        If the vehicle answers no ``TIMESYNC`` (e.g. it refuses our unsigned messages) the
        link still opens for telemetry; :meth:`start` then raises.
        """
        if uri.startswith("udp://"):  # the Crazyflie's; the CLI reads MAVSDK's as udpin://
            raise MavlinkUrlError(f"{uri}: udp:// is a Crazyflie URI; for MAVLink, udpin://…")
        device, connection_options = parse_mavlink_url(uri).connection()
        if command_attempts < 1 or not upload_rate > 0 or not heartbeat_period > 0:
            raise InputError("command_attempts ≥ 1, upload_rate > 0, heartbeat_period > 0")
        if isinstance(signing_key, str | Path):
            signing_key = load_signing_key(signing_key)
        if signing_key is not None and len(signing_key) != 32:
            raise InputError(f"signing_key: expected 32 bytes, got {len(signing_key)}")
        options = dict(
            system=system,
            loss_timeout=loss_timeout,
            command_timeout=command_timeout,
            command_attempts=command_attempts,
            upload_rate=upload_rate,
            resend_after=resend_after,
            upload_timeout=upload_timeout,
        )
        link = cls(uri, signing_key, options)
        await link._open_port(
            device,
            connection_options,
            system=system,
            component=component,
            accept_unsigned=accept_unsigned,
        )
        link._tasks.append(asyncio.create_task(link._heartbeat(heartbeat_period)))
        await link._meet_vehicle(connect_timeout, clock_interval)
        return link

    async def _open_port(self, device: str, connection_options: dict, **port_options) -> None:
        """Start the :class:`~.port.Port` thread on ``device``; :class:`LinkError` if it
        cannot open."""
        try:
            self._port = await asyncio.to_thread(
                Port,
                device,
                connection_options,
                deliver=self._from_thread,
                on_dead=lambda why: self._post(self._on_dead, why),
                signing_key=self._key,
                **port_options,
            )
        except OSError as error:
            raise LinkError(f"{self.uri}: cannot open: {error}") from None
        self._port.start()
        self._connected = True

    async def _meet_vehicle(self, connect_timeout: float, clock_interval: float) -> None:
        """Wait for the first vehicle heartbeat (closing the link if none comes within
        ``connect_timeout`` [s]), then watch the heartbeats and keep the clocks in step."""
        try:
            async with asyncio.timeout(connect_timeout):
                await self._heartbeat_future
        except TimeoutError:
            await self.close()
            raise LinkError(
                f"{self.uri}: no vehicle heartbeat within {connect_timeout} s{self._hint()}"
            ) from None
        except BaseException:
            await self.close()
            raise
        self._last_rx = self._last_heartbeat = time.monotonic()
        silence = self._options["loss_timeout"]
        watch = self._loss.run(
            lambda: self._last_heartbeat, silence, self.uri, "no heartbeat", logger
        )
        self._tasks.append(asyncio.create_task(watch))
        try:
            await self._sync_clock(6)
        except LinkError as error:
            logger.warning("%s", error)
        keep = keep_synchronised(self._sync_clock, clock_interval)
        self._tasks.append(asyncio.create_task(keep))

    def _from_thread(self, batch: list, received: float) -> None:
        self._post(self._on_batch, batch, received)

    def _on_dead(self, why: str) -> None:
        self._connected = False
        self._fail_pending(LinkError(f"{self.uri}: {why}"))
        self._streams.end()

    def _hint(self) -> str:
        """Why the vehicle may ignore us, from what its messages showed."""
        bad, unsigned = self.counters["bad_signature"], self.counters["unsigned_refused"]
        if bad:
            return f"; {bad} vehicle messages failed the signature check (wrong signing key?)"
        if unsigned:
            return f"; {unsigned} unsigned vehicle messages refused (accept_unsigned=True?)"
        if self._key is None and self._vehicle_signs:
            return "; the vehicle signs its messages and this link has no signing key"
        return ""

    def _fail_pending(self, error: LinkError) -> None:
        self._commands.fail_pending(error)
        for future in self._timesync.values():
            if not future.done():
                future.set_exception(error)

    async def _heartbeat(self, period: float) -> None:
        beat = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
        )
        deadline = self._loop.time()
        while True:
            self._port.send(beat)
            deadline = max(deadline + period, self._loop.time())
            await asyncio.sleep(deadline - self._loop.time())

    async def identify(self) -> str:
        """What the vehicle's last ``HEARTBEAT`` says (ids, type, autopilot, state, armed or
        not); :class:`LinkError` if none came within the loss timeout."""
        self._check_open()
        silence = time.monotonic() - self._last_heartbeat
        if self._heartbeat_message is None or silence > self._options["loss_timeout"]:
            raise LinkError(f"{self.uri}: no vehicle heartbeat for {silence:.1f} s")
        return describe_heartbeat(self._heartbeat_message)

    # -- incoming -----------------------------------------------------------------------

    def _on_batch(self, batch: list, received: float) -> None:
        for message in batch:
            kind = message.get_type()
            if kind == "BAD_DATA":
                self._on_bad(message)
                continue
            source = (message.get_srcSystem(), message.get_srcComponent())
            if self._target is None and is_vehicle_heartbeat(message):
                self._target = source
            if self._target is None or source[0] != self._target[0]:
                self.counters["other_system"] += 1
                continue
            self._received += 1
            self._last_rx = received
            frame = message.get_msgbuf()
            version2 = frame[0] == mavlink.PROTOCOL_MARKER_V2
            self._vehicle_signs |= version2 and bool(frame[2] & mavlink.MAVLINK_IFLAG_SIGNED)
            handler = self._HANDLERS.get(kind)
            if handler is not None:
                handler(self, message, received)

    def _on_bad(self, message) -> None:
        if "signature" not in str(message.reason):
            self.counters["malformed"] += 1
        elif len(message.data) > 2 and message.data[2] & mavlink.MAVLINK_IFLAG_SIGNED:
            self.counters["bad_signature"] += 1
        else:
            self.counters["unsigned_refused"] += 1

    def _on_heartbeat(self, message, received: float) -> None:
        self._last_heartbeat = received
        self._heartbeat_message = message
        if not self._heartbeat_future.done():
            self._heartbeat_future.set_result(None)

    def _on_ack(self, message, received: float) -> None:
        self._commands.on_ack(message)

    def _on_tunnel(self, message, received: float) -> None:
        if message.payload_type != TUNNEL_PAYLOAD_TYPE or not self._uploads.running:
            return
        length = min(message.payload_length, len(message.payload))
        self._uploads.handle(bytes(message.payload[:length]), received)

    def _on_timesync(self, message, received: float) -> None:
        if message.tc1 == 0:  # the vehicle synchronises with us: answer with our clock
            reply = mavlink.MAVLink_timesync_message(time.monotonic_ns(), message.ts1)
            self._port.send(reply)
            return
        future = self._timesync.get(message.ts1)
        if future is not None and not future.done():
            future.set_result((message.tc1 * 1e-9, received))

    def _on_statustext(self, message, received: float) -> None:
        text = message.text if isinstance(message.text, str) else bytes(message.text).decode()
        refusal = parse_start_refusal(text.rstrip("\0"))
        if refusal is not None:
            self._refusals[refusal[0]] = refusal[2]
        else:
            logger.info("%s: vehicle says: %s", self.uri, text)

    def _on_telemetry(self, message, received: float) -> None:
        sample = self._telemetry.take(message, received)
        if sample is not None:
            self._streams.publish(sample)

    _HANDLERS = {  # noqa: RUF012 (a class-level dispatch table)
        "HEARTBEAT": _on_heartbeat,
        "COMMAND_ACK": _on_ack,
        "TUNNEL": _on_tunnel,
        "TIMESYNC": _on_timesync,
        "STATUSTEXT": _on_statustext,
        "NAMED_VALUE_FLOAT": _on_telemetry,
        "NAMED_VALUE_INT": _on_telemetry,
        "ATTITUDE": _on_telemetry,
        "SYS_STATUS": _on_telemetry,
        "LOCAL_POSITION_NED": _on_telemetry,
    }

    # -- clock --------------------------------------------------------------------------

    async def _sync_clock(self, samples: int = 3) -> None:
        """``TIMESYNC`` ``samples`` times; keep the one with the shortest round trip."""
        self._check_open()

        async def exchange():
            stamp = time.monotonic_ns()
            future = self._timesync[stamp] = self._loop.create_future()
            self._port.send(mavlink.MAVLink_timesync_message(0, stamp))
            try:
                async with asyncio.timeout(self._options["command_timeout"]):
                    vehicle, received = await future
            except TimeoutError:
                return None
            finally:
                del self._timesync[stamp]
            return stamp * 1e-9, received, vehicle

        best = await quickest_exchange(exchange, samples)
        if best is None:
            raise LinkError(f"{self.uri}: no answer to TIMESYNC{self._hint()}")
        self._latency = best[0] * 1e3
        self._clock.add(*best[1:])

    # -- commands -----------------------------------------------------------------------

    async def _accepted(self, command: int, params, what: str) -> None:
        self._check_open()
        await self._commands.accepted(self._target, command, params, what)

    async def arm(self, armed: bool = True) -> None:
        """``MAV_CMD_COMPONENT_ARM_DISARM``; raises :class:`LinkError` unless accepted."""
        params = (float(bool(armed)), 0, 0, 0, 0, 0, 0)
        await self._accepted(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, params, "arm/disarm")

    async def takeoff(self, height: float, duration: float) -> None:
        """``MAV_CMD_NAV_TAKEOFF`` to ``height`` [m, world z] over ``duration`` [s]."""
        if not (math.isfinite(height) and duration > 0):
            raise InputError(f"takeoff: height {height!r} m and duration {duration!r} s > 0")
        params = (0, 0, duration, math.nan, math.nan, math.nan, height)
        await self._accepted(mavlink.MAV_CMD_NAV_TAKEOFF, params, "takeoff")

    async def land(self, duration: float = 3.0) -> None:
        """``MAV_CMD_NAV_LAND`` where the vehicle is, over ``duration`` [s]."""
        params = (0, 0, duration, math.nan, math.nan, math.nan, 0)
        await self._accepted(mavlink.MAV_CMD_NAV_LAND, params, "land")

    async def stop(self) -> None:
        """Force disarm: the motors stop now, even in flight."""
        params = (0, FORCE_DISARM, 0, 0, 0, 0, 0)
        await self._accepted(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, params, "stop")

    async def start(self, slot: int, at_time: float) -> None:
        if slot not in self._uploads.crc:
            raise LinkError(f"{self.uri}: nothing was uploaded to slot {slot} on this link")
        if not self._clock.known:
            await self._sync_clock()
        start_us = round(self._clock.to_vehicle(at_time) * 1e6)
        if start_us < 0:
            raise InputError(f"start: {at_time} s is before the vehicle booted")
        params = encode_start(slot, self._uploads.crc[slot], start_us)
        self._refusals.pop(slot, None)
        self._check_open()
        ack = await self._commands.run(self._target, START_PLAN, params, f"START of slot {slot}")
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            name, status = start_refusal(ack)
            words = self._refusals.pop(slot, "")
            detail = f" ({words})" if words else ""
            raise StartRefusedError(
                f"{self.uri}: vehicle refused to start slot {slot}: {name}{detail}", status, words
            )

    # -- upload -------------------------------------------------------------------------

    async def upload(self, bundle: bytes, slot: int) -> UploadReport:
        return await self._uploads.upload(
            bundle,
            slot,
            lambda raw: self._port.send(_tunnel(self._target, TUNNEL_PAYLOAD_TYPE, raw)),
            check_open=self._check_open,
            hint=self._hint,
        )

    # -- poses, and what LinkBase asks of the wire --------------------------------------

    def send_pose(
        self, name: PoseName, position, quaternion, exposure_time: float | None = None
    ) -> None:
        """Queue a pose (3,) [m, world] and (4,) x, y, z, w; stamped on the vehicle clock.

        The drone's goes as ``ATT_POS_MOCAP`` (NED, w, x, y, z), the rod's as the rod-pose
        ``TUNNEL`` payload of :mod:`.protocol`. The stamp [µs] is ``exposure_time``, when the
        pose was true [s, station clock: :func:`time.monotonic`, the clock of the
        ``TIMESYNC`` exchanges and of asyncio's loops], or now if None; one in the future is
        clamped to now. It goes on the vehicle clock once synchronised, the station clock
        before. A non-finite ``exposure_time`` raises :class:`InputError`.
        """
        position, quaternion, exposure_time = check_pose(position, quaternion, exposure_time)
        if self._closed or self._port is None or self._target is None:
            return
        now = time.monotonic()
        true_at = now if exposure_time is None else min(exposure_time, now)
        clock = self._clock.to_vehicle(true_at) if self._clock.known else true_at
        stamp = max(0, round(clock * 1e6))
        if name == "drone":
            ned = world_to_ned(position)
            message = mavlink.MAVLink_att_pos_mocap_message(
                stamp, quaternion_to_mavlink(quaternion).tolist(), *ned.tolist(), [math.nan] * 21
            )
        elif name == "rod":
            payload = encode_rod_pose(stamp, position, quaternion)
            message = _tunnel(self._target, ROD_POSE_PAYLOAD_TYPE, payload)
        else:
            raise InputError(f"pose name: expected 'drone' or 'rod', got {name!r}")
        self._port.send_latest(name, message)

    def _sent(self) -> tuple[int, int, int]:
        port = self._port
        return (port.sent, port.latest_sent, port.superseded) if port else (0, 0, 0)

    async def _release(self) -> None:
        if self._port is not None:
            self._port.close()
            if self._port.is_alive():
                await asyncio.to_thread(self._port.join, 2.0)
