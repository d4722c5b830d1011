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
and stop by the high-level commander; telemetry from two log blocks (a NaN or infinite value
dropped); latency from cflib's echo pings. What every link shares (statistics, streams,
close) is :class:`drivers.link_base.LinkBase`.

Why the app channel and not cflib's memory writes for the bundle: a memory write is
stop-and-wait (24 bytes per packet, one request in flight, a 1 s resend timeout, no resend at
all over ``udp://``), has no read-back and no CRC, and ``write_data_sync`` blocks. The chunked
layer fills the 30-byte app packet (24 data bytes), streams with bitmap acknowledgements,
resends only what is missing, ends in a CRC check, and is the same layer MAVLink's ``TUNNEL``
carries.

cflib's ``udp://`` driver does not resend unanswered requests, so a connect over a lossy
radio can stall; the connect has a timeout and is retried.
"""

import asyncio
import logging
import math
import tempfile
import time
from collections import Counter
from pathlib import Path

import cflib.crtp
import numpy as np
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crtp.crtpstack import CRTPPacket

from drivers.clock import keep_synchronised
from drivers.crazyflie.app_link import UPLOAD_RATE, CrtpAppLink
from drivers.crazyflie.sender import SendThread
from drivers.errors import InputError, LinkError
from drivers.link import PoseName, Telemetry

logger = logging.getLogger(__name__)

POSE_BLOCK = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z")
POSE_BLOCK += ("stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz")
STATE_BLOCK = ("stateEstimate.roll", "stateEstimate.pitch", "stateEstimate.yaw")
STATE_BLOCK += ("hook.alpha", "hook.beta", "pm.vbat", "mission.state", "mission.slot")


class CrazyflieLink(CrtpAppLink):
    """A connected Crazyflie; make one with :meth:`connect` (or :func:`drivers.link.open_link`)."""

    def __init__(self, uri: str, cf: Crazyflie, options: dict) -> None:
        super().__init__(uri, options)
        self._cf = cf
        self._options = options
        self._sender = SendThread(cf.send_packet)
        self._connected_future: asyncio.Future | None = None
        self._state_values: dict[str, float] = {}
        self.refused: Counter[str] = Counter()
        """Log values dropped for being NaN or infinite, by log block (``pose``, ``state``)."""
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
        upload_rate: float = UPLOAD_RATE,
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
            Upload packets per second (:data:`~drivers.crazyflie.app_link.UPLOAD_RATE`).
        resend_after
            Resend time of unanswered commands [s], and the upload's resend timeout until
            the round trip is measured and its ceiling after; above the round trip.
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

    def _on_log(self, block: str, stamp: int, data: dict) -> None:
        """One log block's values. A NaN or infinite value is dropped (counted in
        :attr:`refused` by block): in the state block it leaves the variable as it was, in
        the pose block it makes no sample, as the MAVLink link does with such messages."""
        previous, wraps = self._stamp
        wraps += stamp < previous - (1 << 23)
        self._stamp = (stamp, wraps)
        finite = {name: value for name, value in data.items() if math.isfinite(value)}
        if len(finite) < len(data):
            self.refused[block] += len(data) - len(finite)
        if block == "state":
            self._state_values.update(finite)
            return
        if len(finite) < len(data):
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

    def _put(self, packet: CRTPPacket) -> None:
        self._sender.put(packet)

    def _put_pose(self, name: PoseName, packet: CRTPPacket) -> None:
        self._sender.put_pose(name, packet)

    def _room(self) -> int:
        return self._sender.room()

    def _sent(self) -> tuple[int, int, int]:
        return self._sender.sent, self._sender.poses_sent, self._sender.superseded

    async def _release(self) -> None:
        self._sender.close()
        if self._sender.is_alive():
            await asyncio.to_thread(self._sender.join, 2.0)
        await asyncio.to_thread(self._cf.close_link)
