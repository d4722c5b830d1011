"""An asyncio NatNet client: connect, model definitions, frames of rigid bodies by name.

The client talks to the server's command port from an OS-chosen local port: CONNECT →
SERVERINFO (the bitstream version and the tick clock), REQUEST_MODELDEF → MODELDEF (the
rigid bodies' names and ids), and in unicast mode a KEEPALIVE every
:attr:`NatNetConfig.keepalive_interval`. Frames arrive on the data socket (bound to
:attr:`NatNetConfig.data_port`, joined to the multicast group in multicast mode) or, as the
SDK's own sample allows in unicast mode, on the command socket; both are read.

Only datagrams from the server's address are read, and of those only replies from its
command port and frames from the port it streams from (:class:`~.guard.SourceGuard`: the
configured :attr:`NatNetConfig.stream_port`, or the port of the first frame after
SERVERINFO); others are counted as ``foreign`` and dropped unread. A MODELDEF is taken
only in reply to the client's own request, or pushed from the stream's port; others are
``unsolicited``. Datagrams from the server that do not parse, NaN and infinite numbers
included, are counted as ``malformed`` and dropped. Frame numbers are judged by
:class:`~.guard.FrameSequence`: a repeat or a reordered frame is ``stale``, gaps are
``lost``, and a frame numbered far from the last is ``held`` until the next frame confirms
it, so no single frame can withhold the ones after it. A tracked body whose quaternion is
far from unit length is delivered as untracked (``non_rotation``).

Times: every frame carries its arrival on the station clock (``time.monotonic`` unless
another clock is injected) and its camera mid-exposure mapped onto that clock through the
server's transmit stamps (:class:`~drivers.natnet.clock.ClockMap`).

Usage::

    config = NatNetConfig(server_address=host, required_bodies=(drone_name, rod_name))
    async with NatNetClient(config) as client:
        async for frame in client.frames():
            drone = frame.bodies[drone_name]
"""

import asyncio
import logging
import math
import socket
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from typing import TypeVar

from drivers.errors import InputError, LinkError, ProtocolError
from drivers.natnet.clock import ClockMap
from drivers.natnet.config import NatNetConfig
from drivers.natnet.guard import FrameSequence, Source, SourceGuard, Verdict
from drivers.natnet.records import MocapFrame, NatNetStatistics, RigidBodyPose
from drivers.protocol.natnet import (
    FrameOfData,
    MessageId,
    ModelDefinitions,
    ServerInfo,
    pack_connect,
    pack_message,
    parse_frame,
    parse_model_definitions,
    parse_server_info,
    split_message,
)

logger = logging.getLogger(__name__)
T = TypeVar("T")

__all__ = ["MocapFrame", "NatNetClient", "NatNetStatistics", "RigidBodyPose"]

_ROTATION_NORM = (0.9, 1.1)
"""Length a tracked body's quaternion must have to be delivered as tracked."""
_KNOWN_IDS = frozenset(int(m) for m in MessageId)
_MODEL_REFRESH_INTERVAL = 1.0
"""Shortest time between two automatic model-definition requests [s]."""


def _bound_socket(address: tuple[str, int], *, reuse: bool = False) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        if reuse:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, client: "NatNetClient") -> None:
        self._client = client

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self._client._on_datagram(data, addr)

    def error_received(self, exc: OSError) -> None:
        logger.debug("NatNet socket error: %s", exc)


class NatNetClient:
    """A connection to a NatNet server (async context manager).

    Parameters
    ----------
    config
        Addresses, ports, mode and limits.
    clock
        The station clock [s]; ``time.monotonic`` by default.
    """

    def __init__(self, config: NatNetConfig, *, clock: Callable[[], float] = time.monotonic):
        if not isinstance(config, NatNetConfig):
            raise InputError(f"config: expected a NatNetConfig, got {type(config).__name__}")
        self.config = config
        self._clock = clock
        self._server: tuple[str, int] | None = None
        self._transports: list[asyncio.DatagramTransport] = []
        self._command: asyncio.DatagramTransport | None = None
        self._tasks: set[asyncio.Task] = set()
        self._replies: dict[int, asyncio.Future] = {}
        self._queues: set[asyncio.Queue] = set()
        self._server_info: ServerInfo | None = None
        self._models = ModelDefinitions()
        self._names: dict[int, str] = {}
        self._clock_map: ClockMap | None = None
        self._sequence = FrameSequence()
        self._guard: SourceGuard | None = None
        self._last_refresh = -math.inf
        self._ready = False
        self._closed = False
        self._counts = dict.fromkeys(
            ("frames", "overflow", "malformed", "foreign", "unknown_bodies", "unsolicited"), 0
        )
        self._counts["non_rotation"] = 0
        self._arrivals: deque[float] = deque(maxlen=4096)
        self._latencies: deque[float] = deque(maxlen=config.clock_window)

    # -- connection -------------------------------------------------------------------------

    async def __aenter__(self) -> "NatNetClient":
        try:
            await self._open()
        except BaseException:
            await self.close()
            raise
        return self

    async def __aexit__(self, *exc_info) -> None:
        await self.close()

    async def _open(self) -> None:
        config = self.config
        loop = asyncio.get_running_loop()
        try:
            infos = await loop.getaddrinfo(
                config.server_address, config.command_port, family=socket.AF_INET
            )
        except OSError as error:
            raise LinkError(f"NatNet server {config.server_address!r}: {error}") from error
        self._server = infos[0][4][:2]
        self._guard = SourceGuard(self._server, config.stream_port)
        try:
            self._command = await self._endpoint(self._command_socket())
            await self._endpoint(self._data_socket())
        except OSError as error:
            raise LinkError(f"NatNet client sockets on {config.local_address}: {error}") from error
        info = await self._request(
            pack_connect(config.requested_version), MessageId.SERVERINFO, parse_server_info
        )
        if not 3 <= info.natnet_version.major <= 4:
            raise LinkError(
                f"NatNet server {self._where}: bitstream {info.natnet_version} unsupported "
                "(supported: 3.x, 4.x)"
            )
        self._server_info = info
        if info.clock_frequency > 0:
            self._clock_map = ClockMap(info.clock_frequency, config.clock_window)
        if info.multicast != config.multicast:
            logger.warning(
                "NatNet server %s streams %s, client configured for %s",
                self._where,
                "multicast" if info.multicast else "unicast",
                "multicast" if config.multicast else "unicast",
            )
        await self.request_model_definitions()
        known = {*self._names, *self._names.values()}  # streaming ids and names
        missing = [n for n in config.required_bodies if n not in known]
        if missing:
            defined = ", ".join(f"{n!r} (id {i})" for i, n in sorted(self._names.items()))
            raise LinkError(
                f"NatNet server {self._where}: rigid bodies {missing} not defined; "
                f"defined: {defined or 'none'}"
            )
        if not config.multicast:
            self._spawn(self._keepalive())
        self._ready = True
        logger.info(
            "NatNet connected to %s (%s %s, bitstream %s, %d rigid bodies)",
            self._where,
            info.application_name,
            info.application_version,
            info.natnet_version,
            len(self._names),
        )

    def _command_socket(self) -> socket.socket:
        return _bound_socket((self.config.local_address, 0))

    def _data_socket(self) -> socket.socket:
        config = self.config
        if not config.multicast:
            return _bound_socket((config.local_address, config.data_port))
        sock = _bound_socket(("", config.data_port), reuse=True)
        try:
            membership = socket.inet_aton(config.multicast_group) + socket.inet_aton(
                config.local_address
            )
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
        except OSError:
            sock.close()
            raise
        return sock

    async def _endpoint(self, sock: socket.socket) -> asyncio.DatagramTransport:
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(lambda: _Endpoint(self), sock=sock)
        except BaseException:
            sock.close()
            raise
        self._transports.append(transport)
        return transport

    async def close(self) -> None:
        """Stop the background tasks, end every frame iterator and close the sockets."""
        if self._closed:
            return
        self._closed = True
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        for queue in self._queues:
            if queue.full():
                queue.get_nowait()
            queue.put_nowait(None)
        if self._command is not None and not self.config.multicast and self._server_info:
            self._command.sendto(pack_message(MessageId.DISCONNECT), self._server)
        for transport in self._transports:
            transport.close()
        for future in self._replies.values():
            future.cancel()

    @property
    def _where(self) -> str:
        return f"{self.config.server_address}:{self.config.command_port}"

    @property
    def data_address(self) -> tuple[str, int]:
        """The local address and port frames are received on."""
        return self._transports[1].get_extra_info("sockname")[:2]

    @property
    def server_info(self) -> ServerInfo:
        """The server's SERVERINFO (after connecting)."""
        if self._server_info is None:
            raise LinkError("NatNet client not connected")
        return self._server_info

    @property
    def models(self) -> ModelDefinitions:
        """The latest model definitions."""
        return self._models

    @property
    def rigid_bodies(self) -> dict[str, int]:
        """Streaming id of each defined rigid body, by name."""
        return {name: body_id for body_id, name in self._names.items()}

    async def request_model_definitions(self) -> ModelDefinitions:
        """Ask for MODELDEF, wait for it and use its rigid-body names from then on."""
        self._last_refresh = self._clock()
        version = self.server_info.natnet_version
        models = await self._request(
            pack_message(MessageId.REQUEST_MODELDEF),
            MessageId.MODELDEF,
            lambda payload: parse_model_definitions(payload, version),
        )
        self._set_models(models)
        return models

    def _set_models(self, models: ModelDefinitions) -> None:
        self._models = models
        self._names = {body.id: body.name for body in models.rigid_bodies}

    async def _request(self, message: bytes, reply: MessageId, parse: Callable[[bytes], T]) -> T:
        """Send ``message`` to the command port until a ``reply`` arrives that parses."""
        loop = asyncio.get_running_loop()
        for _ in range(self.config.reply_attempts):
            future = loop.create_future()
            self._replies[reply] = future
            self._command.sendto(message, self._server)
            try:
                async with asyncio.timeout(self.config.reply_timeout):
                    payload = await future
                return parse(payload)
            except TimeoutError:
                continue
            except ProtocolError as error:
                self._counts["malformed"] += 1
                logger.warning("NatNet %s from %s malformed: %s", reply.name, self._where, error)
            finally:
                self._replies.pop(reply, None)
        raise LinkError(
            f"NatNet server {self._where} did not answer with {reply.name} "
            f"after {self.config.reply_attempts} attempts of {self.config.reply_timeout} s"
        )

    async def _keepalive(self) -> None:
        message = pack_message(MessageId.KEEPALIVE)
        while True:
            await asyncio.sleep(self.config.keepalive_interval)
            self._command.sendto(message, self._server)

    async def _refresh_models(self) -> None:
        try:
            await self.request_model_definitions()
        except (LinkError, ProtocolError) as error:
            logger.warning("NatNet model refresh failed: %s", error)

    def _spawn(self, coroutine) -> None:
        task = asyncio.get_running_loop().create_task(coroutine)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    # -- frames -----------------------------------------------------------------------------

    async def frames(self) -> AsyncIterator[MocapFrame]:
        """Frames as they arrive, oldest first, until the client closes.

        Leaving the loop early releases the iterator's queue when the generator is closed;
        wrap it in ``contextlib.aclosing`` to make that immediate.

        Raises
        ------
        LinkError
            If no frame arrives for :attr:`NatNetConfig.frame_timeout` seconds.
        """
        if self._closed or not self._ready:
            raise LinkError("NatNet client not connected")
        queue: asyncio.Queue = asyncio.Queue(maxsize=self.config.queue_size)
        self._queues.add(queue)
        try:
            while True:
                try:
                    async with asyncio.timeout(self.config.frame_timeout):
                        frame = await queue.get()
                except TimeoutError:
                    raise LinkError(
                        f"no NatNet frame from {self._where} for {self.config.frame_timeout} s"
                    ) from None
                if frame is None:
                    return
                yield frame
        finally:
            self._queues.discard(queue)

    def statistics(self) -> NatNetStatistics:
        """The counters and the recent rate and latency."""
        now = self._clock()
        recent = [t for t in self._arrivals if now - t <= 1.0]
        span = recent[-1] - recent[0] if len(recent) > 2 else 0.0
        rate = (len(recent) - 1) / span if span > 0 else 0.0
        latencies = self._latencies
        sequence = self._sequence
        return NatNetStatistics(
            **self._counts,
            lost=sequence.lost,
            stale=sequence.stale,
            held=sequence.held,
            restarts=sequence.restarts,
            rate=rate,
            latency_mean=sum(latencies) / len(latencies) if latencies else math.nan,
            latency_max=max(latencies) if latencies else math.nan,
        )

    def _on_datagram(self, data: bytes, addr: tuple) -> None:
        receive_time = self._clock()
        guard = self._guard
        is_frame = len(data) >= 2 and int.from_bytes(data[:2], "little") == MessageId.FRAMEOFDATA
        source = Source.FOREIGN if guard is None else guard.classify(addr, is_frame, receive_time)
        if source is Source.FOREIGN:
            self._counts["foreign"] += 1
            return
        try:
            message_id, payload = split_message(data)
            if message_id == MessageId.FRAMEOFDATA:
                if self._ready:  # frames before the handshake ends have no names yet
                    frame = parse_frame(payload, self._server_info.natnet_version)
                    self._on_frame(frame, receive_time)
            elif message_id in self._replies and source is Source.COMMAND:
                future = self._replies[message_id]
                if not future.done():
                    future.set_result(payload)
                if message_id == MessageId.SERVERINFO:  # frames after it may name the stream
                    guard.answered()
            elif message_id == MessageId.MODELDEF:
                if source is not Source.STREAM or self._server_info is None:
                    self._counts["unsolicited"] += 1
                    return
                self._set_models(parse_model_definitions(payload, self._server_info.natnet_version))
            elif message_id not in _KNOWN_IDS:
                raise ProtocolError(f"unknown NatNet message id {message_id}")
        except ProtocolError as error:
            self._counts["malformed"] += 1
            logger.debug("NatNet datagram from %s dropped: %s", addr, error)

    def _on_frame(self, frame: FrameOfData, receive_time: float) -> None:
        restarts = self._sequence.restarts
        if self._sequence.admit(frame.frame_number) is not Verdict.ACCEPT:
            return
        if self._sequence.restarts != restarts:
            logger.info("NatNet frame numbers jumped to %d", frame.frame_number)
        exposure_time, server_latency = receive_time, math.nan
        if self._clock_map is not None and frame.stamp_transmit:
            self._clock_map.update(frame.stamp_transmit, receive_time)
            exposure_time = self._clock_map.to_station(frame.stamp_mid_exposure)
            server_latency = self._clock_map.duration(
                frame.stamp_transmit - frame.stamp_mid_exposure
            )
        bodies = {}
        for body in frame.rigid_bodies:
            name = self._names.get(body.id)
            if name is None:
                self._counts["unknown_bodies"] += 1
                continue
            tracked = body.tracking_valid
            if tracked and not _is_rotation(body.quaternion_xyzw):
                self._counts["non_rotation"] += 1
                tracked = False
            bodies[name] = RigidBodyPose(
                name, body.id, body.position, body.quaternion_xyzw, body.mean_error, tracked
            )
        if (len(bodies) < len(frame.rigid_bodies) or frame.models_changed) and (
            receive_time - self._last_refresh >= _MODEL_REFRESH_INTERVAL and not self._closed
        ):
            self._last_refresh = receive_time
            self._spawn(self._refresh_models())
        mocap = MocapFrame(
            frame_number=frame.frame_number,
            bodies=bodies,
            server_time=frame.timestamp,
            exposure_time=exposure_time,
            receive_time=receive_time,
            latency=receive_time - exposure_time,
            server_latency=server_latency,
        )
        self._counts["frames"] += 1
        self._arrivals.append(receive_time)
        self._latencies.append(mocap.latency)
        for queue in self._queues:
            if queue.full():
                queue.get_nowait()
                self._counts["overflow"] += 1
            queue.put_nowait(mocap)


def _is_rotation(quaternion: tuple[float, ...]) -> bool:
    low, high = _ROTATION_NORM
    return low**2 <= sum(q * q for q in quaternion) <= high**2
