"""The one drone-link interface, and :func:`open_link` that picks an implementation by URI.

Every link (Crazyflie on cflib, MAVLink on pymavlink) offers the same asyncio shape:

.. code-block:: python

    async with open_link("udp://127.0.0.1:19850") as link:
        report = await link.upload(bundle_bytes, slot=0)
        await link.arm()
        await link.takeoff(1.0, duration=2.0)
        await link.start(0, at_time=station_time() + 1.0)
        link.send_pose("drone", position, quaternion)   # newest wins, never blocks
        async for sample in link.telemetry():
            ...
        await link.land()

Commands are awaitables that raise :class:`~drivers.errors.LinkError` with a reason; streams
are async iterators; times are the station clock, :func:`drivers.clock.station_time` [s].
Quaternions are x, y, z, w everywhere.
"""

import abc
import contextlib
import math
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from drivers.errors import InputError, LinkError

PoseName = Literal["drone", "rod"]
"""Which rigid body a streamed pose belongs to: the drone, or the hook's rod."""


@dataclass(frozen=True)
class Telemetry:
    """One telemetry sample from the drone."""

    time: float
    """When the station received it [s, station clock]."""
    drone_time: float
    """The drone's timestamp of the sample [s, drone clock]."""
    position: np.ndarray
    """Estimated position (3,) [m, world]."""
    velocity: np.ndarray
    """Estimated velocity (3,) [m/s, world]."""
    attitude: np.ndarray
    """Roll, pitch, yaw (3,) [rad]; NaN until first received."""
    hook_angles: np.ndarray
    """Hook angles α, β (2,) [rad]; NaN until first received."""
    battery: float
    """Battery voltage [V]; NaN until first received."""
    mission_state: int
    """The firmware's mission state (−1 until first received)."""
    slot: int
    """The slot the firmware flies or last flew (−1 until first received)."""


@dataclass(frozen=True)
class UploadReport:
    """How an upload went; returned once the drone verified the bytes."""

    slot: int
    tag: int
    """Transfer tag (uint8) used."""
    size: int
    """Blob length [bytes]."""
    crc: int
    """CRC-32 of the blob, confirmed by the drone."""
    packets: int
    """Packets sent (BEGIN, DATA, QUERY)."""
    resent: int
    """DATA packets sent more than once."""
    duration: float
    """From first packet to verification [s]."""


@dataclass(frozen=True)
class LinkStatistics:
    """The link's health, for logs and the safety monitor."""

    uri: str
    connected: bool
    """False once the link is closed or the driver gave up."""
    lost: bool
    """True while nothing has been heard for longer than the loss timeout."""
    losses: int
    """How many times the link was declared lost."""
    silence: float
    """Time since the last packet from the drone [s]."""
    latency: float
    """Round trip [ms] (the driver's measure; Crazyflie: 95th percentile of echoes); NaN if none."""
    link_quality: float
    """0–100 from the radio's retries (Crazyradio only); NaN where the driver has none."""
    packets_sent: int
    packets_received: int
    poses_sent: int
    poses_superseded: int
    """Poses replaced by a newer one before they could be sent (newest wins)."""
    telemetry_dropped: int
    """Telemetry samples dropped because a consumer was slow."""
    clock_offset: float
    """Drone clock minus station clock now [s]; NaN before the first synchronisation."""
    clock_skew: float
    """Drone clock rate minus the station's (0.0118 = 1.18 % fast); 0 until measurable."""
    last_upload: UploadReport | None

    @property
    def one_way_s(self) -> float:
        """Half the round trip [s], the time a packet takes to the drone; 0 before the first
        echo."""
        return 0.0 if math.isnan(self.latency) else self.latency / 2000


class DroneLink(abc.ABC):
    """A connection to one drone (module docstring for the shape)."""

    uri: str

    @abc.abstractmethod
    async def upload(self, bundle: bytes, slot: int) -> UploadReport:
        """Send ``bundle`` into ``slot`` (0 or 1) until the drone has verified its CRC."""

    @abc.abstractmethod
    async def start(self, slot: int, at_time: float) -> None:
        """Fly ``slot`` from ``at_time`` [s, station clock]; raises if the drone refuses."""

    @abc.abstractmethod
    async def arm(self, armed: bool = True) -> None:
        """Arm (or disarm) the motors."""

    @abc.abstractmethod
    async def takeoff(self, height: float, duration: float) -> None:
        """Climb to ``height`` [m, world z] over ``duration`` [s] and hover."""

    @abc.abstractmethod
    async def land(self) -> None:
        """Ask the drone to land where it is."""

    @abc.abstractmethod
    async def stop(self) -> None:
        """Stop the motors now."""

    @abc.abstractmethod
    def send_pose(
        self,
        name: PoseName,
        position: np.ndarray,
        quaternion: np.ndarray,
        exposure_time: float | None = None,
    ) -> None:
        """Queue an external pose (3,) [m, world] and (4,) x, y, z, w; never blocks; newest wins.

        ``exposure_time`` is when the pose was true [s, station clock]: the mocap frame's
        mid-exposure (:attr:`drivers.natnet.MocapFrame.exposure_time`); None means now. A
        link whose wire carries a stamp sends it (one in the future counts as now); a
        non-finite one raises :class:`~drivers.errors.InputError`
        (:func:`drivers.link_base.check_pose`).
        """

    async def goto(self, position: np.ndarray, yaw: float, duration: float) -> None:
        """Fly straight to ``position`` (3,) [m, world] with ``yaw`` [rad] in ``duration`` [s]
        from a hover (the high-level commander's go-to); :class:`LinkError` where the link
        has none."""
        raise LinkError(f"{type(self).__name__}: this link has no go-to")

    def send_shift(self, plan_id: int, shift: np.ndarray, unloaded: bool = False) -> bool:
        """Queue a correction of the flying plan ``plan_id``: its reference moved by ``shift``
        (3,) [m, world], and with ``unloaded`` the payload not on the hook; never blocks;
        newest wins. Returns False where the link cannot carry it (then nothing is sent)."""
        return False

    async def identify(self) -> str:
        """Ask the drone what answers on the link and say it in a few words (the dry run's
        link check); :class:`LinkError` if nothing answers, or something this station cannot
        fly with."""
        raise LinkError(f"{type(self).__name__}: this link cannot ask the drone what it runs")

    @abc.abstractmethod
    def telemetry(self) -> AsyncIterator[Telemetry]:
        """Telemetry samples as they arrive, until the link closes."""

    @abc.abstractmethod
    def statistics(self) -> LinkStatistics:
        """The link's statistics now."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Close the link; idempotent."""


LinkFactory = Callable[..., Awaitable[DroneLink]]


def _crazyflie(uri: str, **options) -> Awaitable[DroneLink]:
    from drivers.crazyflie.link import CrazyflieLink

    return CrazyflieLink.connect(uri, **options)


def _crtp_datagrams(uri: str, **options) -> Awaitable[DroneLink]:
    from drivers.crazyflie.datagram_link import DatagramCrtpLink

    return DatagramCrtpLink.connect(uri, **options)


def _mavlink(uri: str, **options) -> Awaitable[DroneLink]:
    from drivers.mavlink.link import MavlinkLink

    return MavlinkLink.connect(uri, **options)


LINKS: dict[str, LinkFactory] = {
    "radio": _crazyflie,
    "udp": _crazyflie,
    "crtp-udp": _crtp_datagrams,  # CRTP datagrams on the event loop, no cflib (lockstep)
    # MAVLink: pymavlink's plain "udp:" would clash with cflib's "udp://", hence "udpin://"
    # (drivers.mavlink.address turns every other spelling into one of these).
    "udpout": _mavlink,
    "udpin": _mavlink,
    "tcp": _mavlink,
    "serial": _mavlink,
}
"""URI scheme → coroutine function ``(uri, **options)`` that connects; MAVLink goes here."""


@contextlib.asynccontextmanager
async def open_link(uri: str, **options) -> AsyncIterator[DroneLink]:
    """Connect to the drone at ``uri`` (its scheme picks the link) and close it on exit.

    ``options`` go to the link's ``connect`` (Crazyflie: see
    :meth:`drivers.crazyflie.link.CrazyflieLink.connect`). An unknown scheme raises
    :class:`~drivers.errors.InputError`; a failed connection :class:`~drivers.errors.LinkError`.
    """
    scheme, separator, _ = uri.partition("://")
    if not separator or scheme not in LINKS:
        known = ", ".join(f"{name}://" for name in LINKS)
        raise InputError(f"link URI {uri!r}: unknown scheme, expected one of {known}")
    link = await LINKS[scheme](uri, **options)
    try:
        yield link
    finally:
        await link.close()
