"""The NatNet client against the fake NatNet server on loopback (unicast unless stated).

Poses are compared with the pose source's truth at each frame's server time; timing is
measured and bounded generously, never asserted tightly.
"""

import asyncio
import contextlib
import itertools
import math
import random
import socket
import time

import numpy as np
import pytest
from natnet_waits import WAIT, take, until

from drivers.errors import InputError, LinkError
from drivers.natnet import MocapFrame, NatNetClient, NatNetConfig
from drivers.natnet.guard import MAX_JUMP
from drivers.protocol.natnet import (
    FrameOfData,
    MessageId,
    ModelDefinitions,
    NatNetVersion,
    RigidBodyData,
    pack_frame,
    pack_message,
)
from sim_bridge.natnet_server import FakeNatNetConfig, FakeNatNetServer

BODIES = ("bb3", "hook3", "JoeBush1", "trailer", "payload2")
LOCAL = "127.0.0.1"


def world(t: float) -> dict:
    """A moving scene; every quaternion has four distinct components so order errors show."""
    poses = {}
    for index, name in enumerate(BODIES):
        phase = 0.7 * t + index
        half = 0.5 * (0.3 + 0.2 * index + 0.4 * math.sin(phase))
        axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
        quaternion = (*(math.sin(half) * axis), math.cos(half))
        position = (math.cos(phase) + index, math.sin(phase) - index, 0.5 + 0.1 * index)
        poses[name] = (position, quaternion)
    return poses


def world_without_payload(t: float) -> dict:
    poses = world(t)
    del poses["payload2"]
    return poses


def client_config(server: FakeNatNetServer, **changes) -> NatNetConfig:
    host, port = server.command_address
    options = dict(
        server_address=host,
        local_address=LOCAL,
        command_port=port,
        data_port=0,
        multicast=False,
        required_bodies=("bb3", "hook3"),
    )
    return NatNetConfig(**(options | changes))


def server_config(**changes) -> FakeNatNetConfig:
    return FakeNatNetConfig(**({"bodies": BODIES, "command_port": 0, "rate": 360.0} | changes))


@contextlib.asynccontextmanager
async def connected(config: FakeNatNetConfig, source, **client_changes):
    """A running fake server and a client connected to it (unicast unless changed)."""
    async with FakeNatNetServer(config, source) as server:
        client = NatNetClient(client_config(server, **client_changes))
        async with client:
            yield server, client


async def collect(client: NatNetClient, seconds: float) -> list[MocapFrame]:
    frames = []
    end = time.monotonic() + seconds
    async for frame in client.frames():
        frames.append(frame)
        if frame.receive_time >= end:
            break
    return frames


def run(coroutine, limit: float = 30.0):
    async def bounded():
        async with asyncio.timeout(limit):
            return await coroutine

    return asyncio.run(bounded())


def check_poses(frames: list[MocapFrame], source=world) -> None:
    for frame in frames:
        truth = source(frame.server_time)
        assert set(frame.bodies) == set(BODIES)
        for name, body in frame.bodies.items():
            assert body.tracking_valid == (name in truth), name
            if name in truth:
                position, quaternion = truth[name]
                np.testing.assert_allclose(body.position, position, rtol=0, atol=1e-5)
                np.testing.assert_allclose(body.quaternion_xyzw, quaternion, rtol=0, atol=1e-6)


def check_accounting(frames: list[MocapFrame], client: NatNetClient) -> None:
    """Every frame number from the first to the last was either received or counted lost."""
    numbers = [f.frame_number for f in frames]
    assert numbers == sorted(set(numbers))
    stats = client.statistics()
    first_seen = numbers[0]  # frames before it were published before the client connected
    # The client goes on receiving until it is closed: frames that arrived after the last
    # one taken here are counted but not in ``frames`` (at most a queue's worth).
    unread = stats.frames - len(frames)
    assert 0 <= unread <= client.config.queue_size
    # The fake server shares the test's event loop and numbers its frames by time: a stall
    # of the loop on a busy machine (0.59 s seen in CI) skips ~200 numbers at once, which
    # the client takes for a server restart and counts from anew (``restarts``).
    if unread == 0 and stats.restarts == 0:
        assert stats.lost == numbers[-1] - first_seen + 1 - len(frames)
    assert stats.stale == 0 and stats.overflow == 0


def test_reads_360_hz_with_correct_poses_and_latency_no_less_than_stamped():
    async def scenario():
        async with connected(server_config(), world) as (server, client):
            assert set(client.rigid_bodies) == set(BODIES)
            assert client.rigid_bodies["hook3"] == 2
            frames = await collect(client, 3.0)
            return server, client, frames

    server, client, frames = run(scenario())
    stats = client.statistics()
    check_poses(frames)
    check_accounting(frames, client)
    assert stats.malformed == 0 and stats.foreign == 0 and stats.unknown_bodies == 0
    # Rate: frame numbers advance at the configured rate on the server's own clock (its
    # stamps, not the test's wall clock); most frames get through.
    span = frames[-1].frame_number - frames[0].frame_number
    stamped = frames[-1].server_time - frames[0].server_time
    assert span == pytest.approx(360 * stamped, rel=0.01, abs=2)
    assert len(frames) > 0.5 * span
    assert stats.rate > 0  # its size is wall-clock (bench station measures it)
    # Latency: never below what the server itself stamped (5 ms configured); how much above
    # depends on the machine's load (bench station measures it).
    delay = server.config.camera_latency + server.config.processing_latency
    for frame in frames:
        assert frame.server_latency >= delay - 1e-6
        assert frame.server_latency - 1e-6 <= frame.latency
        # The server's clock is the station's, so the mapped exposure can be checked:
        true_exposure = server.epoch + frame.server_time
        assert -1e-6 <= frame.exposure_time - true_exposure < 0.05
    assert delay <= stats.latency_mean <= stats.latency_max


@pytest.mark.parametrize(
    "version", [NatNetVersion(3, 0), NatNetVersion(3, 1), NatNetVersion(4, 0)], ids=str
)
def test_older_bitstreams(version):
    async def scenario():
        async with connected(server_config(natnet_version=version), world) as (_server, client):
            assert client.server_info.natnet_version == version
            return await take(client, 21)

    frames = run(scenario())
    assert len(frames) > 20
    check_poses(frames)


def test_untracked_body_has_its_flag_cleared():
    async def scenario():
        async with connected(server_config(), world_without_payload) as (_server, client):
            return await take(client, 30)

    frames = run(scenario())
    assert len(frames) == 30
    check_poses(frames, world_without_payload)
    assert not any(f.bodies["payload2"].tracking_valid for f in frames)


def test_survives_garbage_from_the_server_and_from_elsewhere():
    sent = {"server": 0, "foreign": 0}

    async def spray(server, targets, stop: asyncio.Event):
        rng = random.Random(1)
        other_port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        other_port.bind((LOCAL, 0))  # the server's address, not one of its ports
        foreign.bind(("127.0.0.2", 0))  # the loopback /8: a different source address
        valid = pack_frame(
            FrameOfData(10**6, (RigidBodyData(1, (9.0, 9.0, 9.0), (0.0, 0.0, 0.0, 1.0)),)),
            NatNetVersion(4, 1),
        )
        try:
            while not stop.is_set():
                for target in targets:
                    size = rng.randrange(0, 300)
                    junk = bytearray(rng.randbytes(size + 4))
                    junk[2:4] = (size + 1).to_bytes(2, "little")  # header never matches
                    cut = rng.randrange(5, len(valid))
                    truncated = pack_message(MessageId.FRAMEOFDATA, valid[4:cut])
                    for datagram in (bytes(junk), truncated):
                        server._data.sendto(datagram, target)  # from the stream's own port
                        sent["server"] += 1
                    for sock in (foreign, other_port):  # a well-formed frame from strangers
                        sock.sendto(valid, target)
                        sent["foreign"] += 1
                await asyncio.sleep(0.002)
        finally:
            other_port.close()
            foreign.close()

    async def scenario():
        async with connected(server_config(), world) as (server, client):
            await take(client, 1)  # the stream's port is known from its first frame
            command = client._command.get_extra_info("sockname")[:2]
            stop = asyncio.Event()
            sprayer = asyncio.create_task(spray(server, [client.data_address, command], stop))
            try:
                frames = await take(client, 301)
                await until(lambda: sent["server"] > 500, lambda: f"500 garbage datagrams: {sent}")
            finally:
                stop.set()
                await sprayer
            stats = client.statistics
            await until(  # the last garbage drains
                lambda: (stats().malformed, stats().foreign) == (sent["server"], sent["foreign"]),
                lambda: f"every datagram sprayed counted: sent {sent}, {stats()}",
            )
            return client, frames, server

    client, frames, server = run(scenario())
    stats = client.statistics()
    check_poses(frames)  # no stranger's frame (all at 9, 9, 9) was delivered
    assert len(frames) > 300
    assert sent["server"] > 500
    assert stats.malformed == sent["server"]
    assert stats.foreign == sent["foreign"]
    assert stats.stale == 0
    # A frame is held only where the server itself jumped its numbering (an event-loop stall
    # longer than MAX_JUMP frames makes it skip); each such hold is confirmed by the next frame.
    assert stats.held == stats.restarts
    assert stats.restarts == 0 or server.frames_skipped > MAX_JUMP


class Ledger:
    """What the fake server does with each frame number, from its first (installed before it
    publishes) until :meth:`close`, after which it sends nothing more."""

    def __init__(self, server: FakeNatNetServer) -> None:
        self.made: list[int] = []
        """Numbers of the frames it made (every number it did not skip)."""
        self.sent: list[int] = []
        """Numbers of the frames it sent (made and not dropped by ``loss``)."""
        self.counts: tuple[int, int, int] | None = None
        """Its own (frame_number, frames_lost, frames_skipped) at :meth:`close`."""
        self._server = server
        make, send = server._frame, server._send

        def made(number: int, exposure: float) -> bytes:
            if self.counts is None:
                self.made.append(number)
            return make(number, exposure)

        def sent(datagram: bytes) -> None:
            if self.counts is None:
                self.sent.append(server.frame_number)
                send(datagram)

        server._frame, server._send = made, sent

    def close(self) -> None:
        server = self._server
        self.counts = (server.frame_number, server.frames_lost, server.frames_skipped)


def test_lost_frames_are_counted():
    """Every frame number the client counts lost is one the server dropped on purpose
    (``loss``) or skipped (it falls behind when the shared loop stalls), and every frame it
    sent reached the client: the count is what the server did, not a figure."""

    async def scenario():
        async with FakeNatNetServer(server_config(loss=0.2, seed=3), world) as server:
            ledger = Ledger(server)  # before the server's first frame
            async with NatNetClient(client_config(server)) as client:
                frames = []
                # No await between the handshake and this iterator: it sees the first frame
                # the client accepts, and (one iterator) every frame after it.
                async with contextlib.aclosing(client.frames()) as stream:
                    try:
                        async with asyncio.timeout(WAIT):
                            async for frame in stream:
                                frames.append(frame)
                                if len(frames) == 300:
                                    break
                    except TimeoutError:
                        delivered = f"{len(frames)} of 300 frames delivered within {WAIT} s"
                        raise AssertionError(delivered) from None
                    ledger.close()
                    sequence = client._sequence
                    await until(
                        lambda: ledger.sent[-1] in (sequence.last, sequence._candidate),
                        f"the server's last frame ({ledger.sent[-1]}) read by the client",
                    )
                    while len(frames) < client.statistics().frames:  # those still queued
                        frames.append(await anext(stream))
                return client, frames, ledger

    client, frames, ledger = run(scenario())
    check_accounting(frames, client)
    stats = client.statistics()
    assert stats.frames == len(frames) and stats.stale == 0
    numbers = [f.frame_number for f in frames]
    first, last = numbers[0], numbers[-1]
    # The server's own counts are what it was seen doing.
    frame_number, frames_lost, frames_skipped = ledger.counts
    made, sent = set(ledger.made), set(ledger.sent)
    dropped = made - sent
    skipped = set(range(frame_number + 1)) - made
    assert frames_lost == len(dropped) and frames_skipped == len(skipped)
    # Every frame sent from the client's first on reached it; only those held (the first of
    # a jump past MAX_JUMP, after a stall) were not delivered.
    since_first = [n for n in ledger.sent if n >= first]
    assert set(numbers) <= sent
    assert len(since_first) == len(numbers) + stats.held
    # Each gap between delivered frames is counted lost, unless it is a jump the client took
    # as a restart; every number counted is one the server dropped or skipped.
    pairs = list(itertools.pairwise(numbers))
    counted = [n for a, b in pairs if b - a <= MAX_JUMP for n in range(a + 1, b)]
    assert sum(b - a > MAX_JUMP for a, b in pairs) == stats.restarts
    assert stats.lost == len(counted)
    assert set(counted) <= dropped | skipped
    assert stats.lost <= frames_lost + frames_skipped
    missing = [n for n in range(first, last + 1) if n in dropped or n in skipped]
    if stats.restarts == 0:
        assert stats.lost == len(missing)
    # The configured loss shows: 5–50 % of the frames the server made in the span dropped.
    made_here = [n for n in ledger.made if first <= n <= last]
    assert 0.05 * len(made_here) < len(dropped.intersection(made_here)) < 0.5 * len(made_here)


def test_unknown_ids_are_counted_and_names_refreshed():
    async def scenario():
        async with FakeNatNetServer(server_config(), world) as server:
            complete = server.models
            server.models = ModelDefinitions(complete.datasets[:-1])  # payload2 not yet defined
            async with NatNetClient(client_config(server)) as client:
                assert "payload2" not in client.rigid_bodies
                server.models = complete
                early = await collect(client, 0.2)
                unknown = client.statistics().unknown_bodies
                async for frame in client.frames():  # the client asks again within ~1 s
                    if "payload2" in frame.bodies:
                        return early, unknown, client

    early, unknown, client = run(scenario(), limit=10.0)
    assert all("payload2" not in f.bodies and "bb3" in f.bodies for f in early)
    assert unknown >= len(early)
    assert client.rigid_bodies["payload2"] == 5


def test_missing_rigid_body_refuses_to_connect():
    async def scenario():
        async with FakeNatNetServer(server_config(), world) as server:
            config = client_config(server, required_bodies=("bb3", "bb4"))
            with pytest.raises(LinkError, match="bb4"):
                async with NatNetClient(config):
                    pass

    run(scenario())


def test_no_server_gives_link_error():
    async def scenario():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
            silent.bind((LOCAL, 0))  # a port that never answers
            port = silent.getsockname()[1]
            config = NatNetConfig(
                LOCAL,
                local_address=LOCAL,
                command_port=port,
                data_port=0,
                multicast=False,
                reply_timeout=0.05,
                reply_attempts=2,
            )
            with pytest.raises(LinkError, match="SERVERINFO"):
                async with NatNetClient(config):
                    pass

    run(scenario())


def test_iterator_cleans_up_and_raises_when_frames_stop():
    async def scenario():
        server = FakeNatNetServer(server_config(), world)
        await server.start()
        try:
            async with NatNetClient(client_config(server, frame_timeout=0.2)) as client:
                async with contextlib.aclosing(client.frames()) as frames:
                    async for _ in frames:
                        assert len(client._queues) == 1
                        break
                assert not client._queues
                iterator = client.frames()
                await anext(iterator)
                await server.stop()
                with pytest.raises(LinkError, match="no NatNet frame"):
                    while True:
                        await anext(iterator)
                assert not client._queues
        finally:
            await server.stop()

    run(scenario())


def test_closing_ends_iteration_and_disconnects():
    async def scenario():
        async with FakeNatNetServer(server_config(), world) as server:
            client = NatNetClient(client_config(server))
            await client.__aenter__()
            assert len(server.clients) == 1
            count = 0

            async def close_after_21_frames():
                await until(lambda: count > 20, lambda: f"21 frames delivered ({count})")
                await client.close()

            closer = asyncio.create_task(close_after_21_frames())
            try:
                async with asyncio.timeout(WAIT):
                    async for _ in client.frames():
                        count += 1
            except TimeoutError:
                raise AssertionError(
                    f"iteration not ended by close within {WAIT} s ({count} frames)"
                ) from None
            finally:
                closer.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await closer
            await until(lambda: server.clients == (), "the client's DISCONNECT reached the server")
            assert count > 20
            assert server.clients == ()

    run(scenario())


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((LOCAL, 0))
        return probe.getsockname()[1]


def test_unicast_frames_to_the_clients_data_port():
    data_port = free_udp_port()

    async def scenario():
        config = server_config(unicast_to_data_port=True, data_port=data_port)
        async with connected(config, world, data_port=data_port) as (_server, client):
            return await take(client, 31)

    frames = run(scenario())
    assert len(frames) > 30
    check_poses(frames)


def _multicast_works() -> bool:
    group = "239.255.42.99"
    with contextlib.ExitStack() as stack:
        receiver = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
        sender = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
        try:
            receiver.bind(("", 0))
            membership = socket.inet_aton(group) + socket.inet_aton(LOCAL)
            receiver.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
            sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOCAL))
            sender.sendto(b"probe", (group, receiver.getsockname()[1]))
            receiver.settimeout(0.5)
            return receiver.recv(16) == b"probe"
        except OSError:
            return False


def test_multicast_on_loopback():
    if not _multicast_works():
        pytest.skip("multicast on loopback does not work in this environment")
    data_port = free_udp_port()

    async def scenario():
        config = server_config(multicast=True, data_port=data_port)
        changes = {"multicast": True, "data_port": data_port}
        async with connected(config, world, **changes) as (_server, client):
            assert client.server_info.multicast
            return await take(client, 51)

    frames = run(scenario())
    assert len(frames) > 50
    check_poses(frames)


def test_a_failing_pose_source_stops_the_server_loudly():
    def broken(t: float) -> dict:
        if t > 0.05:
            raise ZeroDivisionError("world blew up")
        return world(t)

    async def scenario():
        async with FakeNatNetServer(server_config(), broken) as server:
            await asyncio.sleep(0.2)
            assert server.frame_number < 0.2 * 360

    with pytest.raises(ZeroDivisionError, match="world blew up"):
        run(scenario())


def test_config_is_validated():
    with pytest.raises(InputError, match="multicast_group"):
        NatNetConfig("host", multicast_group="10.0.0.1")
    with pytest.raises(InputError, match="data_port"):
        NatNetConfig("host", data_port=0, multicast=True)
    with pytest.raises(InputError, match="server_address"):
        NatNetConfig("")
    with pytest.raises(InputError, match="rate"):
        FakeNatNetConfig(bodies=BODIES, rate=60.0)
    with pytest.raises(InputError, match="bodies"):
        FakeNatNetConfig(bodies=("a", "a"))


@pytest.mark.slow
def test_ten_seconds_at_360_hz():
    async def scenario():
        async with connected(server_config(), world) as (_server, client):
            return client, await collect(client, 10.0)

    client, frames = run(scenario(), limit=60.0)
    check_poses(frames)
    check_accounting(frames, client)
    stats = client.statistics()
    assert stats.malformed == 0
    span = frames[-1].frame_number - frames[0].frame_number
    assert 0.8 * 3600 < span < 1.2 * 3600
    assert len(frames) > 0.5 * span
