"""Hostile NatNet input (issue 14): forged sources and frame numbers, NaN poses.

The socket cases run the real client against the fake server on loopback; a forger that
can spoof the stream's source port is played by sending through the server's own data
transport. Nothing here asserts a duration.
"""

import asyncio
import math
import socket
import struct

import numpy as np
import pytest
from natnet_waits import WAIT, paused, take, until
from test_natnet_client import (
    LOCAL,
    check_poses,
    client_config,
    connected,
    free_udp_port,
    run,
    server_config,
    world,
)

from drivers.errors import ProtocolError
from drivers.natnet import NatNetClient
from drivers.natnet.guard import (
    MAX_JUMP,
    REORDER_WINDOW,
    FrameSequence,
    Source,
    SourceGuard,
    Verdict,
)
from drivers.protocol import natnet
from drivers.protocol.natnet import (
    FrameOfData,
    ModelDefinitions,
    NatNetVersion,
    RigidBodyData,
    RigidBodyDescription,
    pack_frame,
    pack_model_definitions,
    parse_frame,
    split_message,
)
from groundstation.errors import ModelDomainError
from groundstation.estimate.tracks import TrackingFilter, track_body, track_rod
from sim_bridge.natnet_server import FakeNatNetServer

V41 = NatNetVersion(4, 1)
BAD = [math.nan, math.inf, -math.inf]


def frame_bytes(number: int, position=(1.0, 2.0, 3.0), quaternion=(0, 0, 0, 1), error=0.0) -> bytes:
    body = RigidBodyData(1, position, quaternion, error)
    return pack_frame(FrameOfData(number, (body,)), V41)


# -- the decoder ---------------------------------------------------------------------------


@pytest.mark.parametrize("bad", BAD)
@pytest.mark.parametrize("field", range(8))
def test_a_non_finite_pose_number_refuses_the_frame(bad, field):
    values = [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    values[field] = bad
    raw = frame_bytes(7, tuple(values[:3]), tuple(values[3:7]), values[7])
    with pytest.raises(ProtocolError, match="non-finite"):
        parse_frame(split_message(raw)[1], V41)


@pytest.mark.parametrize("bad", BAD)
def test_a_non_finite_timestamp_refuses_the_frame(bad):
    _, payload = split_message(frame_bytes(7))
    at = len(payload) - 2 - 8 - 24 - 8  # flags, precision, stamps, then the double
    payload = payload[:at] + struct.pack("<d", bad) + payload[at + 8 :]
    with pytest.raises(ProtocolError, match="non-finite"):
        parse_frame(payload, V41)


def test_an_unterminated_string_is_truncation_not_a_crash():
    """Before 4.1 the marker sets' names are read (from 4.1 they are skipped by size)."""
    payload = struct.pack("<ii", 0, 1) + b"x" * 60_000
    with pytest.raises(ProtocolError, match="NUL"):
        parse_frame(payload, NatNetVersion(4, 0))


SUFFIX_40 = 16 + 24 + 8 + 2
"""Bytes of a 4.0 frame's suffix: timecode and timestamp, stamps, precision, flags."""


def counting(monkeypatch, name: str) -> list:
    """Count the calls of the frame parser's item reader ``name`` (the list grows by one each)."""
    calls, read = [], getattr(natnet, name)

    def counted(*args):
        calls.append(None)
        return read(*args)

    monkeypatch.setattr(natnet, name, counted)
    return calls


@pytest.mark.parametrize("version", [NatNetVersion(3, 0), NatNetVersion(4, 0)])
def test_marker_sets_leaving_no_room_for_the_rest_of_the_frame_are_refused_unwalked(
    version, monkeypatch
):
    """13,105 empty marker sets (a NUL and a zero count, the least a marker set takes) fill
    a 64 KB datagram: there is no room left for the later sections and the suffix, so the
    count is refused before one marker set is read."""
    count = (65535 - 8) // 5
    payload = struct.pack("<ii", 1, count) + b"\0\0\0\0\0" * count
    calls = counting(monkeypatch, "_read_marker_set")
    with pytest.raises(ProtocolError, match=rf"marker sets count {count}: .* needed after"):
        parse_frame(payload, version)
    assert calls == []


def test_a_marker_count_leaving_no_room_for_the_rest_of_the_frame_is_refused_unread(monkeypatch):
    """Two marker sets, the first claiming every marker the datagram could hold: its markers
    would leave no room for the second set, the later counts and the suffix."""
    room = 65535 - 8 - 2 - 4
    markers = room // 12
    payload = struct.pack("<ii", 1, 2) + b"a\0" + struct.pack("<i", markers) + bytes(12 * markers)
    calls = counting(monkeypatch, "_read_marker_set")
    with pytest.raises(ProtocolError, match=rf"marker count {markers}: .* needed after"):
        parse_frame(payload, NatNetVersion(4, 0))
    assert len(calls) == 1  # the first set's name and count only: no marker was read


@pytest.mark.parametrize(
    "padding, refusal",
    [
        (0, r"rigid bodies count 1000: .* needed after the items"),
        (200, r"rigid bodies: announced size 38200 impossible .* needed after it"),
    ],
)
def test_a_sized_section_leaving_no_room_for_the_later_ones_is_refused_unread(
    padding, refusal, monkeypatch
):
    """4.1: a rigid-body section of 1000 well-formed bodies (and ``padding`` bytes) that
    takes every byte left: its count, or else its size, leaves no room for the later
    sections and the suffix."""
    bodies = b"".join(struct.pack("<i3f4ffh", i, 0, 0, 0, 0, 0, 0, 1, 0, 1) for i in range(1000))
    section = struct.pack("<ii", 1000, len(bodies) + padding) + bodies + bytes(padding)
    payload = struct.pack("<i", 1) + struct.pack("<ii", 0, 0) * 2 + section
    calls = counting(monkeypatch, "_read_rigid_body")
    with pytest.raises(ProtocolError, match=refusal):
        parse_frame(payload, V41)
    assert calls == []


def test_a_frame_that_just_holds_its_items_is_read():
    """The least bytes a 4.0 frame with one empty and one named marker set can take."""
    sets = b"\0" + struct.pack("<i", 0) + b"all\0" + struct.pack("<i", 1) + bytes(12)
    payload = struct.pack("<ii", 5, 2) + sets + struct.pack("<i", 0) * 6 + bytes(SUFFIX_40)
    frame = parse_frame(payload, NatNetVersion(4, 0))
    assert [(s.name, len(s.markers)) for s in frame.marker_sets] == [("", 0), ("all", 1)]
    with pytest.raises(ProtocolError):
        parse_frame(payload[:-1], NatNetVersion(4, 0))


# -- frame numbers ---------------------------------------------------------------------------


def test_one_forged_frame_far_ahead_withholds_no_real_frame():
    sequence = FrameSequence()
    assert sequence.admit(1000) is Verdict.ACCEPT
    assert sequence.admit(1000 + 360) is Verdict.HELD
    verdicts = [sequence.admit(n) for n in range(1001, 1301)]
    assert verdicts == [Verdict.ACCEPT] * 300
    assert (sequence.held, sequence.stale, sequence.lost) == (1, 0, 0)


def test_two_forged_frames_cost_at_most_two_real_ones():
    sequence = FrameSequence()
    sequence.admit(1000)
    assert [sequence.admit(n) for n in (5000, 5001)] == [Verdict.HELD, Verdict.ACCEPT]
    verdicts = [sequence.admit(n) for n in range(1001, 1101)]
    assert verdicts[:2] == [Verdict.HELD, Verdict.ACCEPT]
    assert set(verdicts[2:]) == {Verdict.ACCEPT}


def test_a_restarted_counter_or_a_long_gap_costs_one_frame():
    for after in (0, 1000 + MAX_JUMP + 1):
        sequence = FrameSequence()
        sequence.admit(1000)
        assert sequence.admit(after) is Verdict.HELD
        assert sequence.admit(after + 1) is Verdict.ACCEPT
        assert sequence.admit(after + 2) is Verdict.ACCEPT
        assert sequence.restarts == 1


def test_repeats_and_small_reordering_are_stale_gaps_are_lost():
    sequence = FrameSequence()
    verdicts = [sequence.admit(n) for n in (10, 12, 11, 12, 12 - REORDER_WINDOW, 20)]
    assert verdicts == [Verdict.ACCEPT, Verdict.ACCEPT] + [Verdict.STALE] * 3 + [Verdict.ACCEPT]
    assert sequence.lost == 1 + 7


# -- sources -----------------------------------------------------------------------------------


def test_sources_by_address_and_port():
    guard = SourceGuard(("10.0.0.5", 1510))
    assert guard.classify(("10.0.0.6", 1510), False, 0.0) is Source.FOREIGN
    assert guard.classify(("10.0.0.5", 1510), False, 0.0) is Source.COMMAND
    assert guard.classify(("10.0.0.5", 40000), False, 0.0) is Source.FOREIGN  # no stream yet
    assert guard.classify(("10.0.0.5", 40000), True, 0.0) is Source.FOREIGN  # no handshake
    guard.answered()
    assert guard.classify(("10.0.0.5", 40000), True, 0.0) is Source.STREAM  # learnt
    assert guard.classify(("10.0.0.5", 40000), False, 0.1) is Source.STREAM
    assert guard.classify(("10.0.0.5", 40001), True, 0.2) is Source.FOREIGN  # stream alive
    assert guard.classify(("10.0.0.5", 40001), True, 1.0) is Source.STREAM  # after silence
    assert guard.classify(("10.0.0.5", 40000), True, 1.1) is Source.FOREIGN


def test_a_stranger_sending_before_the_handshake_does_not_take_the_stream():
    """Unconfigured: the stranger's frames before SERVERINFO claim nothing, and once the
    real stream is learnt the stranger's frames never take it over while it flows."""
    guard = SourceGuard(("10.0.0.5", 1510))
    stranger, real = ("10.0.0.5", 5000), ("10.0.0.5", 1511)
    times = [k * 0.01 for k in range(200)]
    assert {guard.classify(stranger, True, t) for t in times[:50]} == {Source.FOREIGN}
    guard.answered()
    assert guard.classify(real, True, times[50]) is Source.STREAM
    for t in times[51:]:
        assert guard.classify(stranger, True, t) is Source.FOREIGN
        assert guard.classify(real, True, t + 0.005) is Source.STREAM
    assert guard.stream_port == 1511


def test_a_configured_stream_port_is_the_only_stream_whatever_comes_first():
    guard = SourceGuard(("10.0.0.5", 1510), stream_port=1511)
    stranger, real = ("10.0.0.5", 5000), ("10.0.0.5", 1511)
    assert guard.classify(real, True, 0.0) is Source.STREAM  # before the handshake too
    guard.answered()
    for t in (0.1, 5.0, 60.0):  # the real stream silent for a minute: still nobody else
        assert guard.classify(stranger, True, t) is Source.FOREIGN
    assert guard.classify(real, True, 61.0) is Source.STREAM
    assert guard.stream_port == 1511


# -- over sockets --------------------------------------------------------------------------
#
# The fake server shares the test's event loop and numbers its frames by time, so on a busy
# machine nothing can be said of how many frames come in a given time: the scenarios wait for
# conditions (a count of frames, a counter reached), each bounded by WAIT.


def swapped_models(server) -> bytes:
    bodies = server.models.rigid_bodies
    names = [b.name for b in bodies]
    names[0], names[1] = names[1], names[0]
    swapped = ModelDefinitions(
        tuple(RigidBodyDescription(n, b.id) for n, b in zip(names, bodies, strict=True))
    )
    return pack_model_definitions(swapped, server.config.natnet_version)


def test_unsolicited_model_definitions_relabel_nothing():
    async def scenario():
        async with connected(server_config(), world) as (server, client):
            await take(client, 1)  # the stream's port is known from its first frame
            names = dict(client.rigid_bodies)
            forged = swapped_models(server)
            stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            stranger.bind((LOCAL, 0))
            command = client._command.get_extra_info("sockname")[:2]
            for target in (client.data_address, command):
                stranger.sendto(forged, target)  # the server's address, another port
                server._command.sendto(forged, target)  # its command port, unasked
            stranger.close()
            await until(
                lambda: client.statistics().foreign >= 2 and client.statistics().unsolicited >= 2,
                "the four forged MODELDEFs read",
            )
            frames = await take(client, 100)
            return names, client, frames

    names, client, frames = run(scenario())
    assert client.rigid_bodies == names
    stats = client.statistics()
    assert stats.foreign == 2 and stats.unsolicited == 2
    for frame in frames:
        assert frame.bodies["bb3"].id == names["bb3"]


def withheld_frames(server: FakeNatNetServer) -> asyncio.Event:
    """Make ``server`` send no frame (it still answers commands) until the event is set."""
    send, release = server._send, asyncio.Event()
    server._send = lambda datagram: send(datagram) if release.is_set() else None
    return release


def test_a_stranger_that_sends_first_and_keeps_sending_never_takes_the_stream():
    """A stranger on the server's address sends frames (plausibly numbered, at 9, 9, 9) to
    the client's data port from before the client exists to the end. The client, given
    the server's stream port, drops them after the handshake while the server is still
    silent, and then delivers the real frames and none of the stranger's."""
    data_port = free_udp_port()
    forged_at = (9.0, 9.0, 9.0)

    async def scenario():
        config = server_config(unicast_to_data_port=True, data_port=data_port)
        async with FakeNatNetServer(config, world) as server:
            release = withheld_frames(server)
            sent = 0

            async def stranger():
                nonlocal sent
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                    sock.bind((LOCAL, 0))
                    while True:
                        forged = frame_bytes(max(server.frame_number, 0) + 1, forged_at)
                        sock.sendto(forged, (LOCAL, data_port))
                        sent += 1
                        await asyncio.sleep(0.005)

            task = asyncio.create_task(stranger())
            await until(lambda: sent >= 3, "the stranger's first three frames sent")
            changes = dict(data_port=data_port, stream_port=server.data_address[1])
            try:
                async with NatNetClient(client_config(server, **changes)) as client:
                    await until(
                        lambda: client.statistics().foreign >= 3,
                        "three of the stranger's frames dropped before the server streams",
                    )
                    before_stream = client.statistics().foreign
                    release.set()
                    frames = await take(client, 31)
                    await until(
                        lambda: client.statistics().foreign > before_stream,
                        "a stranger's frame dropped while the server streams",
                    )
            finally:
                task.cancel()
            return frames

    frames = run(scenario())
    assert len(frames) > 30
    check_poses(frames)  # every body of every frame is the real scene's
    assert all(f.bodies["bb3"].position != forged_at for f in frames)


def test_a_forged_far_ahead_frame_from_the_stream_port_withholds_nothing():
    async def scenario():
        async with connected(server_config(), world) as (server, client):
            first = (await take(client, 1))[-1].frame_number
            server._data.sendto(frame_bytes(first + 360, (9.0, 9.0, 9.0)), client.data_address)
            statistics = client.statistics
            await until(
                lambda: statistics().held - statistics().restarts >= 1,
                "the forged frame held",
            )
            frames = await take(client, 101)
            return client, frames

    client, frames = run(scenario())
    assert len(frames) > 100  # all delivered after the forged frame was held
    assert all(f.bodies["bb3"].position != (9.0, 9.0, 9.0) for f in frames if "bb3" in f.bodies)
    statistics = client.statistics()
    # A stall of the loop longer than MAX_JUMP frames makes the server skip numbers, and the
    # real frame after it is held once and then taken as a restart; the forged one never is.
    assert statistics.held - statistics.restarts == 1


def test_a_nan_frame_is_malformed_and_the_frames_after_it_are_delivered():
    async def scenario():
        async with connected(server_config(), world) as (server, client):
            first = (await take(client, 1))[-1].frame_number
            nan_frame = frame_bytes(first + 1, (math.nan, 0.0, 0.0))
            server._data.sendto(nan_frame, client.data_address)
            await until(lambda: client.statistics().malformed >= 1, "the NaN frame read")
            frames = await take(client, 101)
            return client, frames

    client, frames = run(scenario())
    assert client.statistics().malformed == 1
    assert len(frames) > 100  # all delivered after the NaN frame was read
    assert all(math.isfinite(v) for f in frames for b in f.bodies.values() for v in b.position)


def test_a_tracked_body_with_a_zero_quaternion_is_delivered_untracked():
    """The zero-quaternion frame must be the only frame with its number: one the server also
    sends is a repeat of whichever of the two arrives first, and the real one may (on a
    loaded machine) be first. So the server is paused, its last frame is let reach the
    client, and the forged frame is numbered right after it."""

    async def scenario():
        async with connected(server_config(), world, frame_timeout=WAIT) as (server, client):
            await take(client, 1)  # the stream's port is known from its first frame
            last = paused(server)
            sequence = client._sequence
            await until(
                lambda: last in (sequence.last, sequence._candidate),
                f"the server's last frame ({last}) read by the client",
            )
            zero = frame_bytes(last + 1, quaternion=(0.0, 0.0, 0.0, 0.0))
            server._data.sendto(zero, client.data_address)
            return client, (await take(client, 1))[0], last + 1

    client, frame, number = run(scenario())
    assert frame.frame_number == number
    assert not frame.bodies["bb3"].tracking_valid
    assert client.statistics().non_rotation == 1


# -- the trackers ----------------------------------------------------------------------------

FILTER = TrackingFilter()


@pytest.mark.parametrize("bad", BAD)
def test_one_bad_rod_frame_does_not_poison_the_frames_after_it(bad):
    q = np.array([0.1, 0.2, 0.0, 1.0]) / np.linalg.norm([0.1, 0.2, 0.0, 1.0])
    rod = track_rod(None, q, 0.0, FILTER)
    rod = track_rod(rod, [bad, 0, 0, 1], 1 / 240, FILTER)
    for k in range(2, 301):
        rod = track_rod(rod, q, k / 240, FILTER)
        assert np.all(np.isfinite(rod.angles)) and np.all(np.isfinite(rod.rates))
    assert rod.time == 300 / 240


@pytest.mark.parametrize(
    "position, quaternion, t",
    [
        ([math.nan, 0, 0], [0, 0, 0, 1], 0.01),
        ([0, 0, 0], [0, math.inf, 0, 1], 0.01),
        ([0, 0, 0], [0, 0, 0, 0], 0.01),
        ([0, 0, 0], [0, 0, 0, 1], math.nan),
    ],
)
def test_a_bad_body_frame_leaves_the_track_as_it_was(position, quaternion, t):
    track = track_body(None, [1, 2, 3], [0, 0, 0, 1], 0.0, FILTER)
    assert track_body(track, position, quaternion, t, FILTER) is track
    with pytest.raises(ModelDomainError):
        track_body(None, position, quaternion, t, FILTER)
    later = track_body(track, [1, 2, 3], [0, 0, 0, 1], 0.02, FILTER)
    assert np.all(np.isfinite(later.velocity))
