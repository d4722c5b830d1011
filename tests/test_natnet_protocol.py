"""NatNet wire format: round trips for 3.x and 4.x, byte layout, malformed bytes, clock map."""

import contextlib
import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.errors import InputError, ProtocolError
from drivers.natnet.clock import ClockMap
from drivers.protocol.natnet import (
    FrameOfData,
    MarkerDescription,
    MarkerSetData,
    MarkerSetDescription,
    MessageId,
    ModelDefinitions,
    NatNetVersion,
    OpaqueDataset,
    RigidBodyData,
    RigidBodyDescription,
    ServerInfo,
    SkeletonDescription,
    pack_connect,
    pack_frame,
    pack_message,
    pack_model_definitions,
    pack_server_info,
    parse_connect,
    parse_frame,
    parse_model_definitions,
    parse_server_info,
    split_message,
)

FAST = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
VERSIONS = [NatNetVersion(3, 0), NatNetVersion(3, 1), NatNetVersion(4, 0), NatNetVersion(4, 1)]
V3, V41 = NatNetVersion(3, 0), NatNetVersion(4, 1)

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
i32 = st.integers(-(2**31), 2**31 - 1)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
names = st.text(st.characters(blacklist_characters="\0", blacklist_categories=("Cs",)), max_size=12)
vec3 = st.tuples(f32, f32, f32)


@st.composite
def frames(draw) -> FrameOfData:
    bodies = st.builds(RigidBodyData, i32, vec3, st.tuples(f32, f32, f32, f32), f32, st.booleans())
    return FrameOfData(
        frame_number=draw(i32),
        rigid_bodies=tuple(draw(st.lists(bodies, max_size=6))),
        marker_sets=tuple(
            draw(st.lists(st.builds(MarkerSetData, names, st.lists(vec3, max_size=3).map(tuple))))
        ),
        timecode=draw(u32),
        timecode_sub=draw(u32),
        timestamp=draw(st.floats(allow_nan=False, allow_infinity=False)),
        stamp_mid_exposure=draw(u64),
        stamp_data_received=draw(u64),
        stamp_transmit=draw(u64),
        precision_seconds=draw(u32),
        precision_fraction=draw(u32),
        recording=draw(st.booleans()),
        models_changed=draw(st.booleans()),
    )


def rigid_body_descriptions(with_marker_names: bool):
    marker = st.builds(MarkerDescription, vec3, i32, names if with_marker_names else st.just(""))
    return st.builds(
        RigidBodyDescription, names, i32, i32, vec3, st.lists(marker, max_size=3).map(tuple)
    )


def model_definitions(version: NatNetVersion):
    body = rigid_body_descriptions(version.major >= 4)
    datasets = [
        body,
        st.builds(MarkerSetDescription, names, st.lists(names, max_size=3).map(tuple)),
        st.builds(SkeletonDescription, names, i32, st.lists(body, max_size=2).map(tuple)),
    ]
    if version >= V41:
        kinds = st.integers(0, 9).filter(lambda kind: kind != 1)
        datasets.append(st.builds(OpaqueDataset, kinds, st.binary(max_size=20)))
    return st.lists(st.one_of(datasets), max_size=5).map(lambda d: ModelDefinitions(tuple(d)))


def payload(datagram: bytes, expected: MessageId) -> bytes:
    message_id, body = split_message(datagram)
    assert message_id == expected
    return body


def as_parsed(models: ModelDefinitions, version: NatNetVersion) -> ModelDefinitions:
    """What parsing gives back: from 4.1 every dataset but a rigid body comes back as bytes."""
    if version < V41:
        return models
    kept = []
    for dataset in models.datasets:
        if isinstance(dataset, RigidBodyDescription | OpaqueDataset):
            kept.append(dataset)
        else:
            alone = payload(
                pack_model_definitions(ModelDefinitions((dataset,)), version), MessageId.MODELDEF
            )
            kind, size = struct.unpack_from("<ii", alone, 4)
            kept.append(OpaqueDataset(kind, alone[12 : 12 + size]))
    return ModelDefinitions(tuple(kept))


# -- round trips ---------------------------------------------------------------------------


@pytest.mark.parametrize("version", VERSIONS, ids=str)
@FAST
@given(frame=frames())
def test_frame_round_trip(version, frame):
    if version.major < 4:  # no precision timestamp on the wire before 4.0
        frame = FrameOfData(**{**frame.__dict__, "precision_seconds": 0, "precision_fraction": 0})
    datagram = pack_frame(frame, version)
    if version >= V41:  # the marker-set section is skipped by its size
        frame = FrameOfData(**{**frame.__dict__, "marker_sets": ()})
    assert parse_frame(payload(datagram, MessageId.FRAMEOFDATA), version) == frame


@pytest.mark.parametrize("version", VERSIONS, ids=str)
@FAST
@given(data=st.data())
def test_model_definitions_round_trip(version, data):
    models = data.draw(model_definitions(version))
    datagram = pack_model_definitions(models, version)
    parsed = parse_model_definitions(payload(datagram, MessageId.MODELDEF), version)
    assert parsed == as_parsed(models, version)
    assert parsed.rigid_bodies == models.rigid_bodies
    assert pack_model_definitions(parsed, version) == datagram


@FAST
@given(
    name=names,
    versions=st.tuples(*[st.integers(0, 255)] * 4),
    clock=u64,
    port=st.integers(0, 65535),
    multicast=st.booleans(),
    group=st.tuples(*[st.integers(0, 255)] * 4),
)
def test_server_info_round_trip(name, versions, clock, port, multicast, group):
    info = ServerInfo(
        application_name=name,
        application_version=NatNetVersion(*versions),
        natnet_version=NatNetVersion(3 + versions[0] % 2, versions[1]),
        clock_frequency=clock,
        data_port=port,
        multicast=multicast,
        multicast_group=".".join(map(str, group)),
    )
    assert parse_server_info(payload(pack_server_info(info), MessageId.SERVERINFO)) == info


@FAST
@given(version=st.tuples(*[st.integers(0, 255)] * 4).filter(any))
def test_connect_round_trip(version):
    requested = NatNetVersion(*version)
    assert parse_connect(payload(pack_connect(requested), MessageId.CONNECT)) == requested


def test_connect_without_version_requests_none():
    assert parse_connect(b"Ping\0") is None


def test_model_definitions_name_lookup():
    models = ModelDefinitions(
        (
            MarkerSetDescription("all", ("a",)),
            RigidBodyDescription("bb3", 1),
            SkeletonDescription("sk", 9, (RigidBodyDescription("bone", 10),)),
            RigidBodyDescription("hook3", 2),
        )
    )
    assert models.rigid_body_ids() == {"bb3": 1, "hook3": 2}


# -- the byte layout, written out independently of the encoder -----------------------------


def _reference_frame_bytes(version: NatNetVersion) -> bytes:
    """One rigid body, no markers, laid out field by field from protocols.md §3.2."""
    sized = version >= V41
    sections_before = 2  # marker sets, legacy markers
    body = struct.pack("<i3f4ffh", 7, 1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.9, 0.0005, 1)
    assert len(body) == 38
    out = struct.pack("<i", 42)
    empty = struct.pack("<ii", 0, 0) if sized else struct.pack("<i", 0)
    out += empty * sections_before
    out += struct.pack("<i", 1) + (struct.pack("<i", 38) if sized else b"") + body
    out += empty * (5 if sized else 4)  # skeletons, [assets], labelled, force plates, devices
    out += struct.pack("<IId", 5, 6, 1.25)
    out += struct.pack("<QQQ", 1000, 2000, 3000)
    if version.major >= 4:
        out += struct.pack("<II", 77, 88)
    out += struct.pack("<h", 0b10)
    return struct.pack("<HH", 7, len(out)) + out


@pytest.mark.parametrize("version", VERSIONS, ids=str)
def test_frame_layout_matches_reference_bytes(version):
    reference = _reference_frame_bytes(version)
    frame = parse_frame(payload(reference, MessageId.FRAMEOFDATA), version)
    body = frame.rigid_bodies[0]
    assert (frame.frame_number, body.id, body.tracking_valid) == (42, 7, True)
    assert body.position == pytest.approx((1.0, 2.0, 3.0))
    assert body.quaternion_xyzw == pytest.approx((0.1, 0.2, 0.3, 0.9))  # scalar last
    assert (frame.stamp_mid_exposure, frame.stamp_data_received, frame.stamp_transmit) == (
        1000,
        2000,
        3000,
    )
    assert frame.models_changed and not frame.recording
    assert pack_frame(frame, version) == reference


def test_server_info_layout():
    info = ServerInfo("Motive", NatNetVersion(3, 1), V41, 10_000_000, 1511, True, "239.255.42.99")
    body = payload(pack_server_info(info), MessageId.SERVERINFO)
    assert len(body) == 279
    assert body[:7] == b"Motive\0" and body[256:264] == bytes([3, 1, 0, 0, 4, 1, 0, 0])
    assert struct.unpack("<QH?4B", body[264:]) == (10_000_000, 1511, True, 239, 255, 42, 99)


def test_connect_layout_is_the_sdk_samples():
    datagram = pack_connect(V41)
    assert struct.unpack("<HH", datagram[:4]) == (0, 271)
    assert datagram[4:8] == b"Ping" and datagram[4 + 265 : 4 + 269] == bytes([4, 1, 0, 0])


def test_trailing_end_of_data_tag_is_ignored():
    datagram = _reference_frame_bytes(V41)
    padded = struct.pack("<HH", 7, len(datagram) - 4 + 4) + datagram[4:] + b"\0\0\0\0"
    assert parse_frame(payload(padded, MessageId.FRAMEOFDATA), V41).frame_number == 42


# -- malformed bytes -----------------------------------------------------------------------


def _parse_any(data: bytes, version: NatNetVersion) -> None:
    """Every parser on the same bytes; each may return a value or raise ProtocolError only."""
    for parse in (
        lambda d: parse_frame(d, version),
        lambda d: parse_model_definitions(d, version),
        parse_server_info,
        parse_connect,
        split_message,
    ):
        with contextlib.suppress(ProtocolError):
            parse(data)


@pytest.mark.parametrize("version", VERSIONS, ids=str)
@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=400))
def test_random_bytes_give_a_value_or_protocol_error(version, data):
    _parse_any(data, version)


@pytest.mark.parametrize("version", VERSIONS, ids=str)
@FAST
@given(frame=frames(), data=st.data())
def test_mutated_frames_give_a_value_or_protocol_error(version, frame, data):
    body = payload(pack_frame(frame, version), MessageId.FRAMEOFDATA)
    mutated = bytearray(body)
    for _ in range(data.draw(st.integers(1, 4))):
        position = data.draw(st.integers(0, len(mutated) - 1))
        mutated[position] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(mutated)))
    _parse_any(bytes(mutated), version)
    _parse_any(bytes(mutated[:cut]), version)


@pytest.mark.parametrize("version", VERSIONS, ids=str)
@FAST
@given(data=st.data())
def test_mutated_model_definitions_give_a_value_or_protocol_error(version, data):
    models = data.draw(model_definitions(version))
    body = bytearray(payload(pack_model_definitions(models, version), MessageId.MODELDEF))
    position = data.draw(st.integers(0, len(body) - 1))
    body[position] = data.draw(st.integers(0, 255))
    _parse_any(bytes(body), version)
    _parse_any(bytes(body[: data.draw(st.integers(0, len(body)))]), version)


@pytest.mark.parametrize("version", VERSIONS, ids=str)
@FAST
@given(frame=frames(), cut=st.integers(1, 40))
def test_truncated_frames_are_refused(version, frame, cut):
    body = payload(pack_frame(frame, version), MessageId.FRAMEOFDATA)
    with pytest.raises(ProtocolError):
        parse_frame(body[:-cut], version)


def test_header_size_must_match():
    datagram = pack_message(MessageId.KEEPALIVE, b"abc")
    with pytest.raises(ProtocolError, match="header says 3"):
        split_message(datagram + b"x")
    with pytest.raises(ProtocolError):
        split_message(datagram[:3])


def test_huge_counts_are_refused_before_allocating():
    body = struct.pack("<ii", 1, 2**31 - 1) + bytes(8)
    with pytest.raises(ProtocolError, match="impossible"):
        parse_frame(body, V3)


def test_section_size_prefix_must_match_its_content():
    datagram = bytearray(_reference_frame_bytes(V41))
    rigid_body_size_at = 4 + 4 + 8 + 8 + 4  # header, frame number, two empty sections, count
    struct.pack_into("<i", datagram, rigid_body_size_at, 39)
    with pytest.raises(ProtocolError):
        parse_frame(payload(bytes(datagram), MessageId.FRAMEOFDATA), V41)


def test_unsupported_versions_and_unencodable_fields():
    frame = FrameOfData(1)
    with pytest.raises(InputError, match="unsupported"):
        pack_frame(frame, NatNetVersion(2, 9))
    with pytest.raises(InputError):
        parse_frame(b"", NatNetVersion(5, 0))
    with pytest.raises(ProtocolError):
        pack_frame(FrameOfData(2**31), V41)
    with pytest.raises(ProtocolError):
        pack_frame(FrameOfData(1, (RigidBodyData(1, (0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),)), V41)
    with pytest.raises(ProtocolError, match=r"4\.1"):
        pack_model_definitions(ModelDefinitions((OpaqueDataset(3, b""),)), NatNetVersion(4, 0))
    with pytest.raises(ProtocolError, match="RigidBodyDescription"):
        pack_model_definitions(ModelDefinitions((OpaqueDataset(1, b""),)), V41)
    with pytest.raises(ProtocolError, match="NUL"):
        pack_model_definitions(ModelDefinitions((RigidBodyDescription("a\0b", 1),)), V41)
    with pytest.raises(InputError):
        NatNetVersion(256, 0)


def test_dataset_kinds_before_41_cannot_be_skipped():
    body = struct.pack("<ii", 1, 3) + bytes(16)
    with pytest.raises(ProtocolError, match="cannot skip"):
        parse_model_definitions(body, NatNetVersion(4, 0))


# -- clock map -----------------------------------------------------------------------------


def test_clock_map_takes_the_fastest_frame_and_restarts_with_the_server():
    clock = ClockMap(frequency=1000, window=4)
    # Server tick 0 at station 100 s; network delays 3, 1, 2 ms.
    for ticks, delay in ((0, 0.003), (10, 0.001), (20, 0.002)):
        clock.update(ticks, 100.0 + ticks / 1000 + delay)
    assert clock.to_station(15) == pytest.approx(100.016)
    assert clock.duration(5) == pytest.approx(0.005)
    clock.update(5, 300.0)  # transmit stamps went backwards: a new server clock
    assert clock.to_station(5) == pytest.approx(300.0)
    with pytest.raises(InputError):
        ClockMap(0)
    with pytest.raises(InputError):
        ClockMap(10).to_station(1)
    assert not math.isnan(clock.to_station(0))
