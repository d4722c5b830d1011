"""A fake OptiTrack NatNet server on loopback, speaking the real wire format.

It answers CONNECT with SERVERINFO and REQUEST_MODELDEF with the rigid-body definitions, and
publishes FRAMEOFDATA at a fixed rate from a *pose source*: a function of time returning the
pose of each rigid body (the MuJoCo world plugs in here). Frames go to every client that sent
CONNECT (unicast, kept alive by KEEPALIVE; to the port CONNECT came from, or to the data
port) or to the multicast group.

Each frame k is "exposed" at t_k = epoch + k / rate on the server clock (``time.monotonic``
unless another is injected), its poses taken from ``pose_source(t_k − epoch)``, and it is
sent when the cameras and the server would have finished with it, at
t_k + camera_latency + processing_latency. Its stamps are honest: mid-exposure t_k, data
received t_k + camera_latency, transmit the clock read just before sending, all in ticks of
the server's clock (tick 0 at :attr:`FakeNatNetServer.epoch`); ``timestamp`` is
t_k − epoch [s]. After a stall the server skips frames (their numbers are never sent)
rather than bursting.

Imperfections, seeded: ``loss`` drops frames at random; ``dropouts`` are spans of lost
tracking in which no frame is sent at all. A body missing from the pose source's answer is
sent untracked (tracking-valid bit clear, zero pose).

SERVERINFO announces ``natnet_version`` (4.1 unless configured otherwise) and frames and
model definitions are encoded for it by :mod:`drivers.protocol.natnet`, whose docstring has
the full layout. From 4.1 every frame section is an int32 item count, an int32 byte count of
the items, then the items, and every MODELDEF dataset an int32 kind, an int32 byte count,
then the dataset; before 4.1 the byte counts are absent.

This module imports only :mod:`drivers.protocol.natnet`; it does not depend on the package
``sim_bridge`` being initialised.
"""

import asyncio
import contextlib
import logging
import math
import random
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from drivers.errors import InputError, ProtocolError
from drivers.protocol.natnet import (
    DEFAULT_COMMAND_PORT,
    DEFAULT_DATA_PORT,
    DEFAULT_MULTICAST_GROUP,
    FrameOfData,
    MessageId,
    ModelDefinitions,
    NatNetVersion,
    RigidBodyData,
    RigidBodyDescription,
    ServerInfo,
    pack_frame,
    pack_message,
    pack_model_definitions,
    pack_server_info,
    split_message,
)

logger = logging.getLogger(__name__)

Pose = tuple[Sequence[float], Sequence[float]]
"""((x, y, z) [m, world frame], (qx, qy, qz, qw)): position and quaternion, scalar last."""
PoseSource = Callable[[float], Mapping[str, Pose]]
"""Time since the server's epoch [s] → pose of each tracked rigid body, by name."""

_BITSTREAM = NatNetVersion(4, 1)
_APPLICATION_VERSION = NatNetVersion(3, 1)
_UNTRACKED: Pose = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


@dataclass(frozen=True)
class FakeNatNetConfig:
    """What the fake server streams and where.

    Attributes
    ----------
    bodies
        Rigid-body names, streamed with ids 1, 2, … in this order.
    rate
        Frame rate [Hz], 100–360: OptiTrack's Flex 3 cameras run at 100 Hz, Prime ones up
        to 360 Hz.
    address
        Local IPv4 address to bind (loopback by default).
    command_port
        Command port [UDP]; 0 lets the OS choose (see :attr:`FakeNatNetServer.command_address`).
    data_port
        Destination port of multicast frames, and of unicast frames if
        :attr:`unicast_to_data_port` [UDP].
    multicast
        Send frames to :attr:`multicast_group` instead of to each connected client.
    multicast_group
        Multicast group [IPv4].
    unicast_to_data_port
        Unicast frames go to the client's address at :attr:`data_port` (as Motive's
        unicast is commonly described) instead of to the port the client's CONNECT came
        from (what the NatNet SDK's Python sample reads).
    natnet_version
        Bitstream version of the frames and model definitions (3.x or 4.x).
    clock_frequency
        Ticks per second of the server clock [Hz].
    camera_latency
        Mid-exposure → camera data received [s].
    processing_latency
        Camera data received → transmit [s].
    mean_error
        Mean marker error reported for tracked bodies [m].
    loss
        Probability that a frame is not sent, in [0, 1).
    seed
        Seed of the random generator behind ``loss``.
    dropouts
        (start, duration) [s since :attr:`FakeNatNetServer.epoch`]: frames exposed in
        [start, start + duration) are not sent (tracking lost).
    client_timeout
        A unicast client silent for this long gets no more frames [s].
    """

    bodies: tuple[str, ...]
    rate: float = 240.0
    address: str = "127.0.0.1"
    command_port: int = DEFAULT_COMMAND_PORT
    data_port: int = DEFAULT_DATA_PORT
    multicast: bool = False
    multicast_group: str = DEFAULT_MULTICAST_GROUP
    unicast_to_data_port: bool = False
    natnet_version: NatNetVersion = _BITSTREAM
    clock_frequency: int = 10_000_000
    camera_latency: float = 0.004
    processing_latency: float = 0.001
    mean_error: float = 0.0002
    loss: float = 0.0
    seed: int = 0
    client_timeout: float = 5.0
    dropouts: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if not self.bodies or len(set(self.bodies)) != len(self.bodies):
            raise InputError(f"bodies: expected distinct names, got {self.bodies!r}")
        if not all(isinstance(n, str) and n and "\0" not in n for n in self.bodies):
            raise InputError(f"bodies: names must be non-empty strings, got {self.bodies!r}")
        if not 100.0 <= self.rate <= 360.0:
            raise InputError(f"rate: expected 100…360 Hz, got {self.rate!r}")
        if not 3 <= self.natnet_version.major <= 4:
            raise InputError(f"natnet_version: expected 3.x or 4.x, got {self.natnet_version}")
        if self.clock_frequency <= 0:
            raise InputError(f"clock_frequency: expected > 0 Hz, got {self.clock_frequency!r}")
        for name in ("camera_latency", "processing_latency", "mean_error"):
            if not 0.0 <= getattr(self, name) < math.inf:
                raise InputError(f"{name}: expected ≥ 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.loss < 1.0:
            raise InputError(f"loss: expected a probability in [0, 1), got {self.loss!r}")
        if not self.client_timeout > 0.0:
            raise InputError(f"client_timeout: expected > 0 s, got {self.client_timeout!r}")
        for start, duration in self.dropouts:
            if not (math.isfinite(start) and math.isfinite(duration) and duration > 0):
                raise InputError(
                    f"dropouts: expected (start, duration > 0) [s], got {start, duration}"
                )


class _CommandEndpoint(asyncio.DatagramProtocol):
    def __init__(self, server: "FakeNatNetServer") -> None:
        self._server = server

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self._server._on_command(data, addr)


class FakeNatNetServer:
    """The fake server (async context manager).

    Parameters
    ----------
    config
        What to stream and where.
    pose_source
        Poses by name at a time since :attr:`epoch` [s].
    clock
        The server clock [s]; ``time.monotonic`` by default.
    wall_clock
        Wall-clock time [s since the Unix epoch] for the frames' precision timestamp;
        ``time.time`` by default.
    """

    def __init__(
        self,
        config: FakeNatNetConfig,
        pose_source: PoseSource,
        *,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.config = config
        self._pose_source = pose_source
        self._clock = clock
        self._wall_clock = wall_clock
        self._rng = random.Random(config.seed)
        self.models = ModelDefinitions(
            tuple(RigidBodyDescription(name, i + 1) for i, name in enumerate(config.bodies))
        )
        """The definitions MODELDEF answers with (may be replaced while running)."""
        self.epoch = math.nan
        """Server clock at tick 0 [s] (set by :meth:`start`)."""
        self.frames_sent = 0
        """Frames sent (to the group, or to at least one client)."""
        self.frames_skipped = 0
        self.frames_lost = 0
        self.frames_dropped_out = 0
        """Frames not sent because tracking was lost (``dropouts``)."""
        self.malformed = 0
        self.frame_number = -1
        self._clients: dict[tuple, float] = {}
        self._command: asyncio.DatagramTransport | None = None
        self._data: asyncio.DatagramTransport | None = None
        self._publisher: asyncio.Task | None = None
        self._last_frame = b""

    async def __aenter__(self) -> "FakeNatNetServer":
        await self.start()
        return self

    async def __aexit__(self, *exc_info) -> None:
        await self.stop()

    @property
    def command_address(self) -> tuple[str, int]:
        """The address and port the command socket is bound to."""
        return self._command.get_extra_info("sockname")[:2]

    @property
    def data_address(self) -> tuple[str, int]:
        """The address and port frames are sent from (the client's ``stream_port``)."""
        return self._data.get_extra_info("sockname")[:2]

    @property
    def clients(self) -> tuple[tuple, ...]:
        """Unicast clients currently receiving frames."""
        return tuple(self._clients)

    def ticks(self, server_time: float) -> int:
        """A time on the server clock [s] as ticks since :attr:`epoch`."""
        return round((server_time - self.epoch) * self.config.clock_frequency)

    async def start(self) -> None:
        """Bind the sockets and start publishing."""
        loop = asyncio.get_running_loop()
        config = self.config
        command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            command.bind((config.address, config.command_port))
            data.bind((config.address, 0))
            if config.multicast:
                interface = socket.inet_aton(config.address)
                data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, interface)
                data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
                data.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        except OSError:
            command.close()
            data.close()
            raise
        self._command, _ = await loop.create_datagram_endpoint(
            lambda: _CommandEndpoint(self), sock=command
        )
        self._data, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, sock=data)
        self.epoch = self._clock()
        self._publisher = loop.create_task(self._publish())
        self._publisher.add_done_callback(_log_failure)
        logger.info("fake NatNet server on %s:%d", *self.command_address)

    async def stop(self) -> None:
        """Stop publishing and close the sockets; re-raises a failure of the pose source."""
        publisher, self._publisher = self._publisher, None
        try:
            if publisher is not None:
                publisher.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await publisher
        finally:
            for transport in (self._command, self._data):
                if transport is not None:
                    transport.close()

    # -- commands ---------------------------------------------------------------------------

    def _on_command(self, data: bytes, addr: tuple) -> None:
        try:
            message_id, _ = split_message(data)
        except ProtocolError:
            self.malformed += 1
            return
        now = self._clock()
        if message_id == MessageId.CONNECT:
            self._clients[addr] = now
            self._reply(self._server_info(), addr)
        elif message_id == MessageId.KEEPALIVE:
            if addr in self._clients:
                self._clients[addr] = now
        elif message_id == MessageId.REQUEST_MODELDEF:
            self._reply(pack_model_definitions(self.models, self.config.natnet_version), addr)
        elif message_id == MessageId.REQUEST_FRAMEOFDATA and self._last_frame:
            self._reply(self._last_frame, addr)
        elif message_id == MessageId.DISCONNECT:
            self._clients.pop(addr, None)
        else:
            self._reply(pack_message(MessageId.UNRECOGNIZED_REQUEST), addr)

    def _reply(self, datagram: bytes, addr: tuple) -> None:
        self._command.sendto(datagram, addr)

    def _server_info(self) -> bytes:
        config = self.config
        return pack_server_info(
            ServerInfo(
                application_name="Motive",
                application_version=_APPLICATION_VERSION,
                natnet_version=config.natnet_version,
                clock_frequency=config.clock_frequency,
                data_port=config.data_port,
                multicast=config.multicast,
                multicast_group=config.multicast_group,
            )
        )

    # -- frames -----------------------------------------------------------------------------

    async def _publish(self) -> None:
        config = self.config
        period = 1.0 / config.rate
        delay = config.camera_latency + config.processing_latency
        number = 0
        while True:
            send_at = self.epoch + number * period + delay
            wait = send_at - self._clock()
            if wait > 0:
                await asyncio.sleep(wait)
            late = self._clock() - send_at
            if late > period:  # a stall: skip the frames that are past, never burst
                skip = math.floor(late / period)
                self.frames_skipped += skip
                number += skip
            exposure = self.epoch + number * period
            since = exposure - self.epoch
            if any(a <= since < a + d for a, d in config.dropouts):
                self.frames_dropped_out += 1  # tracking lost: no frame, its number skipped
                number += 1
                continue
            datagram = self._frame(number, exposure)
            self.frame_number = number
            self._last_frame = datagram
            number += 1
            if config.loss and self._rng.random() < config.loss:
                self.frames_lost += 1
                continue
            self._send(datagram)

    def _frame(self, number: int, exposure: float) -> bytes:
        config = self.config
        poses = self._pose_source(exposure - self.epoch)
        bodies = []
        for body_id, name in enumerate(config.bodies, start=1):
            tracked = name in poses
            position, quaternion = poses[name] if tracked else _UNTRACKED
            bodies.append(
                RigidBodyData(
                    id=body_id,
                    position=tuple(float(v) for v in position),
                    quaternion_xyzw=tuple(float(v) for v in quaternion),
                    mean_error=config.mean_error if tracked else 0.0,
                    tracking_valid=tracked,
                )
            )
        wall = self._wall_clock() - (self._clock() - exposure)
        frame = FrameOfData(
            frame_number=number,
            rigid_bodies=tuple(bodies),
            timestamp=exposure - self.epoch,
            stamp_mid_exposure=self.ticks(exposure),
            stamp_data_received=self.ticks(exposure + config.camera_latency),
            stamp_transmit=self.ticks(self._clock()),
            precision_seconds=int(wall),
            precision_fraction=int((wall % 1.0) * 2**32) & 0xFFFFFFFF,
        )
        return pack_frame(frame, config.natnet_version)

    def _send(self, datagram: bytes) -> None:
        config = self.config
        if config.multicast:
            self._data.sendto(datagram, (config.multicast_group, config.data_port))
            self.frames_sent += 1
            return
        now = self._clock()
        for addr, seen in list(self._clients.items()):
            if now - seen > config.client_timeout:
                del self._clients[addr]
        for host, port in self._clients:
            destination = (host, config.data_port if config.unicast_to_data_port else port)
            self._data.sendto(datagram, destination)
        self.frames_sent += bool(self._clients)


def _log_failure(task: asyncio.Task) -> None:
    if not task.cancelled() and task.exception() is not None:
        logger.error("fake NatNet server stopped publishing: %r", task.exception())
