"""The Crazyflie :class:`~drivers.link.DroneLink` on cflib (``radio://…`` and ``udp://…``).

cflib is thread based (protocols §1.6): its callbacks fire on its receive thread and
``send_packet`` may block for up to 2 s on the radio. So:

- every packet goes out through one sender thread (:class:`.sender.SendThread`): external poses sit
  in a one-slot-per-body mailbox (newest wins), everything else in a bounded FIFO;
- every callback hands its data to the event loop with ``loop.call_soon_threadsafe``;
- blocking cflib calls (connect, log set-up, close) run in ``asyncio.to_thread``.

Paths used: the drone's pose by ``extpos.send_extpose`` (LOCALIZATION, ``EXT_POSE``); the
rod's pose on the APP port channel 1 as 7 float32 (the AIMotionLab firmware's load pose,
lab §11); the bundle over the app channel, paced and acknowledged by :mod:`drivers.upload`;
START (a refusal raises :class:`~drivers.errors.StartRefusedError` with the drone's status and
reason) and the clock exchange of :mod:`.commands` (the clock fit of :mod:`drivers.clock`); land
and stop by the high-level commander; telemetry from two log blocks; latency from cflib's echo
pings. What every link shares (statistics, streams, close) is :class:`drivers.link_base.LinkBase`.

Why the app channel and not cflib's memory writes for the bundle: a memory write is
stop-and-wait (24 bytes per packet, one request in flight, a 1 s resend timeout, no resend at
all over ``udp://``), has no read-back and no CRC, and ``write_data_sync`` blocks. The chunked
layer fills the 30-byte app packet (26 data bytes), streams with bitmap acknowledgements,
resends only what is missing, ends in a CRC check, and is the same layer MAVLink's ``TUNNEL``
carries.

cflib's ``udp://`` driver does not resend unanswered requests, so a connect over a lossy
radio can stall; the connect has a timeout and is retried.
"""

import asyncio
import contextlib
import logging
import math
import struct
import tempfile
import time
from pathlib import Path

import cflib.crtp
import numpy as np
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from drivers.clock import keep_synchronised, quickest_exchange
from drivers.crazyflie.commands import (
    CHUNKING_NIBBLE,
    StartRequest,
    StartStatus,
    TimeRequest,
    decode_command,
    encode_command,
    is_command,
)
from drivers.crazyflie.sender import SendThread, app_packet, crtp_packet
from drivers.errors import InputError, LinkError, ProtocolError, StartRefusedError
from drivers.link import PoseName, Telemetry, UploadReport
from drivers.link_base import LinkBase, check_pose
from drivers.protocol.chunking import CRTP_FRAMING
from drivers.upload import SlotUploads

logger = logging.getLogger(__name__)

APP_PORT_ROD_CHANNEL = 1
HL_STOP, HL_TAKEOFF, HL_LAND = 3, 7, 8
SUPERVISOR_ARM = 1
POSE_BLOCK = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z")
POSE_BLOCK += ("stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz")
STATE_BLOCK = ("stateEstimate.roll", "stateEstimate.pitch", "stateEstimate.yaw")
STATE_BLOCK += ("hook.alpha", "hook.beta", "pm.vbat", "mission.state", "mission.slot")


class CrazyflieLink(LinkBase):
    """A connected Crazyflie; make one with :meth:`connect` (or :func:`drivers.link.open_link`)."""

    def __init__(self, uri: str, cf: Crazyflie, options: dict) -> None:
        uploads = SlotUploads(
            uri,
            "drone",
            CRTP_FRAMING,
            rate=options["upload_rate"],
            timeout=options["upload_timeout"],
            resend_after=options["resend_after"],
        )
        super().__init__(uri, uploads)
        self._cf = cf
        self._options = options
        self._sender = SendThread(cf.send_packet)
        self._connected_future: asyncio.Future | None = None
        self._seq = 0
        self._pending: dict[tuple[int, int], asyncio.Future] = {}
        self._state_values: dict[str, float] = {}
        self._stamp = (0, 0)
        cf.connected.add_callback(lambda uri: self._post(self._on_connected, None))
        cf.connection_failed.add_callback(lambda uri, why: self._post(self._on_connected, why))
        cf.connection_lost.add_callback(lambda uri, why: self._post(self._on_dead, why))
        cf.packet_received.add_callback(self._on_packet)
        cf.appchannel.packet_received.add_callback(
            lambda data: self._post(self._on_app, bytes(data), time.monotonic())
        )
        cf.link_statistics.latency_updated.add_callback(self._on_latency)
        cf.link_statistics.link_quality_updated.add_callback(self._on_quality)

    # -- connection ---------------------------------------------------------------------

    @classmethod
    async def connect(
        cls,
        uri: str,
        *,
        connect_timeout: float = 5.0,
        attempts: int = 3,
        loss_timeout: float = 0.5,
        log_period: float = 0.02,
        upload_rate: float = 400.0,
        resend_after: float = 0.1,
        command_timeout: float = 2.0,
        upload_timeout: float = 30.0,
        clock_interval: float = 2.0,
        cache_dir: Path | None = None,
    ) -> "CrazyflieLink":
        """Open the link and set up telemetry and the clock map.

        Parameters
        ----------
        uri
            ``radio://…`` or ``udp://host:port``.
        connect_timeout
            Per attempt, until cflib has the log and parameter TOCs [s].
        attempts
            Connection attempts before :class:`LinkError`.
        loss_timeout
            Silence after which the link counts as lost [s].
        log_period
            Period of the two telemetry log blocks [s], ≥ 0.01.
        upload_rate
            Upload packets per second (stay below the radio's ≈500/s).
        resend_after
            Resend time of unanswered upload packets and commands [s], above the round trip.
        command_timeout, upload_timeout
            Give up a command or an upload after this long [s].
        clock_interval
            Period of the clock exchanges that track the drone clock's offset and skew [s].
        cache_dir
            cflib's TOC cache (shortens reconnects); a temporary directory if None.
        """
        if attempts < 1 or not log_period >= 0.01 or not upload_rate > 0:
            raise InputError("attempts ≥ 1, log_period ≥ 0.01 s and upload_rate > 0 required")
        if not cflib.crtp.CLASSES:
            await asyncio.to_thread(cflib.crtp.init_drivers)
        cache = Path(cache_dir or Path(tempfile.gettempdir()) / "hookgrasp-cflib-toc")
        cache.mkdir(parents=True, exist_ok=True)
        cf = Crazyflie(rw_cache=str(cache))
        options = dict(
            loss_timeout=loss_timeout,
            log_period=log_period,
            upload_rate=upload_rate,
            resend_after=resend_after,
            command_timeout=command_timeout,
            upload_timeout=upload_timeout,
        )
        link = cls(uri, cf, options)
        why = "no answer"
        for attempt in range(attempts):
            link._connected_future = link._loop.create_future()
            try:
                await asyncio.to_thread(cf.open_link, uri)
                async with asyncio.timeout(connect_timeout):
                    await link._connected_future
                break
            except TimeoutError:
                why = f"no TOCs within {connect_timeout} s"
            except LinkError as error:
                why = str(error)
            except BaseException:  # cancelled while connecting: leave no cflib threads behind
                await asyncio.to_thread(cf.close_link)
                raise
            logger.warning("%s: connect attempt %d failed: %s", uri, attempt + 1, why)
            await asyncio.to_thread(cf.close_link)
        else:
            raise LinkError(f"{uri}: could not connect after {attempts} attempts: {why}")
        link._connected = True
        link._last_rx = time.monotonic()
        link._sender.start()
        watch = link._loss.run(lambda: link._last_rx, loss_timeout, uri, "nothing heard", logger)
        link._tasks.append(asyncio.create_task(watch))
        try:
            await asyncio.to_thread(link._start_logging)
            await link._sync_clock(6)
            keep = keep_synchronised(link._sync_clock, clock_interval)
            link._tasks.append(asyncio.create_task(keep))
        except BaseException:
            await link.close()
            raise
        return link

    def _on_connected(self, failure: str | None) -> None:
        future = self._connected_future
        if future is not None and not future.done():
            if failure is None:
                future.set_result(None)
            else:
                future.set_exception(LinkError(f"{self.uri}: {failure.splitlines()[0]}"))

    def _on_dead(self, why: str) -> None:
        logger.error("%s: connection lost: %s", self.uri, why.splitlines()[0])
        self._connected = False
        self._fail_pending(LinkError(f"{self.uri}: connection lost: {why.splitlines()[0]}"))
        self._streams.end()

    def _on_packet(self, packet) -> None:
        self._last_rx = time.monotonic()
        self._received += 1

    def _on_latency(self, latency) -> None:
        self._latency = float(latency)

    def _on_quality(self, quality) -> None:
        self._quality = float(quality)

    def _start_logging(self) -> None:
        period = round(self._options["log_period"] * 1000)
        toc = self._cf.log.toc
        for name, variables in (("pose", POSE_BLOCK), ("state", STATE_BLOCK)):
            present = [v for v in variables if toc.get_element_by_complete_name(v) is not None]
            if not present:
                continue
            config = LogConfig(name, period)
            for variable in present:
                config.add_variable(variable)
            self._cf.log.add_config(config)
            config.data_received_cb.add_callback(
                lambda stamp, data, conf: self._post(self._on_log, conf.name, stamp, data)
            )
            config.start()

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

    async def _request(self, request: TimeRequest | StartRequest, timeout: float):
        """Send ``request`` until its reply arrives; (reply, time received) or LinkError."""
        self._check_open()
        raw = encode_command(request)
        key = (raw[0], request.seq)
        future = self._pending[key] = self._loop.create_future()
        try:
            async with asyncio.timeout(timeout):
                while True:
                    self._sender.put(app_packet(raw))
                    with contextlib.suppress(TimeoutError):
                        async with asyncio.timeout(self._options["resend_after"]):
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
            sent = time.monotonic()
            with contextlib.suppress(LinkError):
                reply, received = await self._request(TimeRequest(self._next_seq()), 0.3)
                return sent, received, reply.drone_time_us * 1e-6
            return None

        best = await quickest_exchange(exchange, samples)
        if best is None:
            raise LinkError(f"{self.uri}: no answer to the clock exchange")
        self._clock.add(*best[1:])

    # -- DroneLink ----------------------------------------------------------------------

    async def upload(self, bundle: bytes, slot: int) -> UploadReport:
        return await self._uploads.upload(
            bundle,
            slot,
            lambda raw: self._sender.put(app_packet(raw)),
            check_open=self._check_open,
            room=self._sender.room,
        )

    async def start(self, slot: int, at_time: float) -> None:
        if slot not in self._uploads.crc:
            raise LinkError(f"{self.uri}: nothing was uploaded to slot {slot} on this link")
        start_us = max(0, round(self._clock.to_vehicle(at_time) * 1e6))
        request = StartRequest(self._next_seq(), slot, self._uploads.crc[slot], start_us)
        reply, _ = await self._request(request, self._options["command_timeout"])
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
            self._sender.put(packet)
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

    async def land(self, duration: float = 3.0) -> None:
        """Send the high-level land to z = 0 over ``duration`` [s] (three times: no reply)."""
        data = struct.pack("<BBff?f", HL_LAND, 0, 0.0, 0.0, True, duration)
        await self._repeat(crtp_packet(CRTPPort.SETPOINT_HL, 0, data))

    async def stop(self) -> None:
        """Send the high-level stop, which turns the motors off (three times: no reply)."""
        await self._repeat(crtp_packet(CRTPPort.SETPOINT_HL, 0, bytes([HL_STOP, 0])))

    def send_pose(self, name: PoseName, position, quaternion) -> None:
        position, quaternion = check_pose(position, quaternion)
        if name == "drone":
            data = struct.pack("<B7f", 8, *position, *quaternion)
            packet = crtp_packet(CRTPPort.LOCALIZATION, 1, data)
        elif name == "rod":
            packet = crtp_packet(
                1, APP_PORT_ROD_CHANNEL, struct.pack("<7f", *position, *quaternion)
            )
        else:
            raise InputError(f"pose name: expected 'drone' or 'rod', got {name!r}")
        if not self._closed:
            self._sender.put_pose(name, packet)

    def _on_log(self, block: str, stamp: int, data: dict) -> None:
        previous, wraps = self._stamp
        wraps += stamp < previous - (1 << 23)
        self._stamp = (stamp, wraps)
        if block == "state":
            self._state_values.update(data)
            return
        values = self._state_values

        def pick(*names):
            return np.array([float(values.get(n, math.nan)) for n in names])

        sample = Telemetry(
            time=time.monotonic(),
            drone_time=(stamp + wraps * (1 << 24)) / 1000,
            position=np.array([data.get(n, math.nan) for n in POSE_BLOCK[:3]], dtype=float),
            velocity=np.array([data.get(n, math.nan) for n in POSE_BLOCK[3:]], dtype=float),
            attitude=pick(*STATE_BLOCK[:3]),
            hook_angles=pick("hook.alpha", "hook.beta"),
            battery=float(values.get("pm.vbat", math.nan)),
            mission_state=int(values.get("mission.state", -1)),
            slot=int(values.get("mission.slot", -1)),
        )
        self._streams.publish(sample)

    def _sent(self) -> tuple[int, int, int]:
        return self._sender.sent, self._sender.poses_sent, self._sender.superseded

    async def _release(self) -> None:
        self._sender.close()
        if self._sender.is_alive():
            await asyncio.to_thread(self._sender.join, 2.0)
        await asyncio.to_thread(self._cf.close_link)
