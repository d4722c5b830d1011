"""What every :class:`~drivers.link.DroneLink` implementation does the same, whatever the wire.

- :class:`LinkBase`: the link's state (open, closed, lost, counters, drone clock, uploads,
  telemetry subscribers) and the methods that need nothing else: ``telemetry``,
  ``statistics``, ``close``; a link on cflib or pymavlink adds its wire;
- :func:`check_pose`: the input check of ``send_pose``;
- :class:`TelemetryFanout`: telemetry samples to every subscriber, newest wins for a slow one;
- :class:`LossWatch`: the link counts as lost after a silence, and says so in the log.

The upload itself is in :mod:`drivers.upload`, the drone clock's maths in :mod:`drivers.clock`.
"""

import abc
import asyncio
import contextlib
import logging
import math
from collections.abc import AsyncIterator, Callable

import numpy as np

from drivers.clock import VehicleClock, station_time
from drivers.errors import InputError, LinkError
from drivers.link import DroneLink, LinkStatistics, Telemetry
from drivers.upload import SlotUploads


def check_pose(
    position, quaternion, exposure_time: float | None = None
) -> tuple[np.ndarray, np.ndarray, float | None]:
    """``position`` (3,) [m] and ``quaternion`` (4,) as float arrays and ``exposure_time``
    [s] as a float (None stays None), or :class:`InputError` (a wrong shape, an exposure
    time that is not a finite number)."""
    position = np.asarray(position, dtype=float)
    quaternion = np.asarray(quaternion, dtype=float)
    if position.shape != (3,) or quaternion.shape != (4,):
        raise InputError(
            f"pose: expected position (3,) and quaternion (4,), got {position.shape} "
            f"and {quaternion.shape}"
        )
    if exposure_time is None:
        return position, quaternion, None
    try:
        value = float(exposure_time)
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(exposure_time, bool) or not math.isfinite(value):
        raise InputError(f"pose: expected a finite exposure time [s], got {exposure_time!r}")
    return position, quaternion, value


class TelemetryFanout:
    """Hands each telemetry sample to every subscriber's bounded queue.

    A full queue loses its oldest sample (counted in :attr:`dropped`); :meth:`end` ends every
    subscription. Runs on the event loop only.
    """

    def __init__(self) -> None:
        self._queues: list[asyncio.Queue] = []
        self.dropped = 0
        """Samples dropped because a subscriber was slow."""

    def publish(self, sample: Telemetry) -> None:
        """Give ``sample`` to every subscriber."""
        for queue in self._queues:
            if queue.full():
                queue.get_nowait()
                self.dropped += 1
            queue.put_nowait(sample)

    def end(self) -> None:
        """End every subscription (after the samples already queued but one, if full)."""
        for queue in self._queues:
            if queue.full():
                queue.get_nowait()
            queue.put_nowait(None)

    async def subscribe(self, buffer: int, is_open: Callable[[], bool]) -> AsyncIterator[Telemetry]:
        """Samples as they are published, while ``is_open()``, until :meth:`end`."""
        queue: asyncio.Queue = asyncio.Queue(maxsize=buffer)
        self._queues.append(queue)
        try:
            while is_open():
                sample = await queue.get()
                if sample is None:
                    return
                yield sample
        finally:
            self._queues.remove(queue)


class LossWatch:
    """Declares the link lost after ``timeout`` [s] of silence, and back when it is not."""

    def __init__(self) -> None:
        self.lost = False
        """True while the silence lasts longer than the timeout."""
        self.losses = 0
        """How many times the link was declared lost."""

    async def run(
        self,
        last_heard: Callable[[], float],
        timeout: float,
        name: str,
        silence: str,
        logger: logging.Logger,
    ) -> None:
        """Check five times per ``timeout`` forever; ``last_heard()`` is a station time [s].

        ``name`` (the link's URI) and ``silence`` ("nothing heard") go into ``logger``'s
        messages.
        """
        while True:
            await asyncio.sleep(timeout / 5)
            silent = station_time() - last_heard() > timeout
            if silent and not self.lost:
                self.losses += 1
                logger.warning("%s: link lost (%s for %.2f s)", name, silence, timeout)
            elif self.lost and not silent:
                logger.info("%s: link back", name)
            self.lost = silent


class LinkBase(DroneLink):
    """The wire-independent half of a link; construct it on the event loop.

    A subclass calls this ``__init__`` first, keeps the attributes below up to date from its
    wire (``_connected``, ``_last_rx``, ``_received``, ``_latency``, ``_quality``, ``_clock``,
    ``_loss`` by a task in ``_tasks``), publishes telemetry to ``_streams``, and implements
    :meth:`_fail_pending`, :meth:`_sent` and :meth:`_release` besides the commands.

    Parameters
    ----------
    uri
        The link's URI (prefix of its errors and log lines).
    uploads
        The link's upload bookkeeping and pacing.
    """

    def __init__(self, uri: str, uploads: SlotUploads) -> None:
        self.uri = uri
        self._loop = asyncio.get_running_loop()
        self._connected = False
        self._closed = False
        self._loss = LossWatch()
        self._last_rx = station_time()
        """When the drone was last heard [s, station clock]."""
        self._received = 0
        self._latency = math.nan
        """Round trip [ms]; NaN until measured."""
        self._quality = math.nan
        """Link quality 0–100; NaN where the link has none."""
        self._clock = VehicleClock()
        self._uploads = uploads
        self._streams = TelemetryFanout()
        self._tasks: list[asyncio.Task] = []

    def _post(self, function, *args) -> None:
        """Call ``function(*args)`` on the event loop; safe from any thread."""
        with contextlib.suppress(RuntimeError):  # the loop is closed: nobody is listening
            self._loop.call_soon_threadsafe(function, *args)

    def _check_open(self) -> None:
        if self._closed or not self._connected:
            raise LinkError(f"{self.uri}: link is closed")

    @abc.abstractmethod
    def _fail_pending(self, error: LinkError) -> None:
        """Fail every request that waits for an answer with ``error``."""

    @abc.abstractmethod
    def _sent(self) -> tuple[int, int, int]:
        """Packets sent, poses sent and poses superseded, so far."""

    @abc.abstractmethod
    async def _release(self) -> None:
        """Close the wire (threads, sockets); called once, by :meth:`close`."""

    def telemetry(self, buffer: int = 256) -> AsyncIterator[Telemetry]:
        """Telemetry samples as they arrive, until the link closes; ``buffer`` of them queue."""
        return self._streams.subscribe(buffer, lambda: self._connected and not self._closed)

    def statistics(self) -> LinkStatistics:
        now = station_time()
        packets_sent, poses_sent, poses_superseded = self._sent()
        return LinkStatistics(
            uri=self.uri,
            connected=self._connected and not self._closed,
            lost=self._loss.lost,
            losses=self._loss.losses,
            silence=now - self._last_rx,
            latency=self._latency,
            link_quality=self._quality,
            packets_sent=packets_sent,
            packets_received=self._received,
            poses_sent=poses_sent,
            poses_superseded=poses_superseded,
            telemetry_dropped=self._streams.dropped,
            clock_offset=self._clock.to_vehicle(now) - now,
            clock_skew=self._clock.skew,
            last_upload=self._uploads.last,
        )

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for task in self._tasks:
            task.cancel()
        self._fail_pending(LinkError(f"{self.uri}: link closed"))
        self._streams.end()
        await self._release()
