"""NatNet 4.1 byte counts: sections skipped by their size, sizes checked, the fake server's frames.

The 4.1 sections are located here by walking the counts and sizes alone (count, size, then
``size`` bytes), independently of the decoder.
"""

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_natnet_protocol import FAST, frames

from drivers.errors import ProtocolError
from drivers.protocol.natnet import (
    FrameOfData,
    MarkerSetData,
    MarkerSetDescription,
    MessageId,
    ModelDefinitions,
    NatNetVersion,
    OpaqueDataset,
    RigidBodyData,
    RigidBodyDescription,
    pack_frame,
    pack_model_definitions,
    parse_frame,
    parse_model_definitions,
    parse_server_info,
    split_message,
)
from sim_bridge.natnet_server import FakeNatNetConfig, FakeNatNetServer

V30, V40, V41 = NatNetVersion(3, 0), NatNetVersion(4, 0), NatNetVersion(4, 1)
LEAST = {  # the sections of a 4.1 frame in wire order: the smallest item of each [bytes]
    "marker sets": 5,
    "legacy markers": 12,
    "rigid bodies": 38,
    "skeletons": 8,
    "assets": 12,
    "labelled markers": 26,
    "force plates": 8,
    "devices": 8,
}
SECTIONS = tuple(LEAST)
SKIPPED = [s for s in SECTIONS if s != "rigid bodies"]
RIGID_BODIES = SECTIONS.index("rigid bodies")
SUFFIX_41 = 4 + 4 + 8 + 3 * 8 + 2 * 4 + 2  # timecodes, timestamp, stamps, precision, flags
BODIES = (
    RigidBodyData(1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.125),
    RigidBodyData(2, (-4.0, 5.5, 0.25), (0.5, 0.5, 0.5, 0.5), 0.0625, False),
)


def frame_payload(frame: FrameOfData, version: NatNetVersion = V41) -> bytes:
    message_id, body = split_message(pack_frame(frame, version))
    assert message_id == MessageId.FRAMEOFDATA
    return body


def walk(payload: bytes) -> tuple[list[tuple[int, int, int]], int]:
    """(offset of the count, count, size) of each section of a 4.1 frame, and where they end."""
    at, found = 4, []
    for _ in SECTIONS:
        count, size = struct.unpack_from("<ii", payload, at)
        found.append((at, count, size))
        at += 8 + size
    return found, at


def with_section(payload: bytes, index: int, count: int, content: bytes) -> bytes:
    """``payload`` with section ``index`` replaced by ``count`` and ``content`` (size to match)."""
    at, _, size = walk(payload)[0][index]
    head = struct.pack("<ii", count, len(content))
    return payload[:at] + head + content + payload[at + 8 + size :]


def with_size(payload: bytes, index: int, size: int) -> bytes:
    at = walk(payload)[0][index][0]
    return payload[: at + 4] + struct.pack("<i", size) + payload[at + 8 :]


# -- skipped by size -------------------------------------------------------------------------


def test_a_large_marker_set_section_is_skipped_and_the_rigid_bodies_are_right():
    markers = tuple((float(i), 0.5, -1.0) for i in range(100))
    marker_sets = tuple(MarkerSetData(f"set{i}", markers) for i in range(50))
    frame = FrameOfData(9, BODIES, marker_sets, timestamp=2.5)
    payload = frame_payload(frame)
    (_, count, size), *_ = walk(payload)[0]
    assert (count, size) == (50, sum(len(s.name) + 1 + 4 + 12 * 100 for s in marker_sets))
    assert size > 60_000
    parsed = parse_frame(payload, V41)
    assert parsed.rigid_bodies == BODIES and parsed.marker_sets == ()
    assert (parsed.frame_number, parsed.timestamp) == (9, 2.5)
    assert parse_frame(frame_payload(frame, V40), V40).marker_sets == marker_sets


@pytest.mark.parametrize("section", SKIPPED)
def test_a_skipped_section_is_not_read(section):
    # No NUL, not UTF-8, NaN floats and absurd inner counts: fatal to any parse of the items.
    garbage = b"\xff\xff\xc0\x7f" * 16
    payload = with_section(
        frame_payload(FrameOfData(3, BODIES)), SECTIONS.index(section), 1, garbage
    )
    assert parse_frame(payload, V41).rigid_bodies == BODIES


def test_unterminated_marker_set_names_are_read_and_refused_before_41():
    payload = struct.pack("<ii", 0, 1) + b"x" * 60_000
    with pytest.raises(ProtocolError, match="NUL"):
        parse_frame(payload, V40)


def test_a_skipped_model_dataset_is_kept_unread():
    body = RigidBodyDescription("bb3", 1)
    models = pack_model_definitions(ModelDefinitions((MarkerSetDescription("all"), body)), V41)
    _, payload = split_message(models)
    at = 4 + 8  # dataset count, kind 0 and its size
    size = struct.unpack_from("<i", payload, at - 4)[0]
    garbage = b"\xff" * size  # no NUL: a marker-set name would be unterminated
    parsed = parse_model_definitions(payload[:at] + garbage + payload[at + size :], V41)
    assert parsed.datasets == (OpaqueDataset(0, garbage), body)
    assert parsed.rigid_body_ids() == {"bb3": 1}


# -- sizes checked ---------------------------------------------------------------------------


@pytest.mark.parametrize("delta", [-38, -1, 1, 2, 38])
def test_a_wrong_rigid_body_section_size_is_refused_naming_the_section(delta):
    payload = frame_payload(FrameOfData(3, BODIES))
    size = walk(payload)[0][RIGID_BODIES][2]
    with pytest.raises(ProtocolError, match="FRAMEOFDATA rigid bodies"):
        parse_frame(with_size(payload, RIGID_BODIES, size + delta), V41)


@pytest.mark.parametrize("delta", [-1, 1])
def test_a_wrong_rigid_body_dataset_size_is_refused_naming_the_dataset(delta):
    models = ModelDefinitions((MarkerSetDescription("all", ("a",)), RigidBodyDescription("b", 1)))
    _, payload = split_message(pack_model_definitions(models, V41))
    at = 4 + 8 + struct.unpack_from("<i", payload, 8)[0] + 4  # the rigid body's size field
    size = struct.unpack_from("<i", payload, at)[0]
    wrong = payload[:at] + struct.pack("<i", size + delta) + payload[at + 4 :] + b"\0"
    with pytest.raises(ProtocolError, match=r"MODELDEF dataset 1 \(kind 1\)"):
        parse_model_definitions(wrong, V41)


@pytest.mark.parametrize("section", SECTIONS)
@pytest.mark.parametrize("size", ["past the end", 2**31 - 1, -1])
def test_a_size_past_the_datagram_is_refused(section, size):
    payload = frame_payload(FrameOfData(3, BODIES))
    index = SECTIONS.index(section)
    if size == "past the end":
        size = len(payload) - walk(payload)[0][index][0] - 8 + 1
    with pytest.raises(ProtocolError, match=f"FRAMEOFDATA {section}"):
        parse_frame(with_size(payload, index, size), V41)


def test_a_model_dataset_size_past_the_datagram_is_refused():
    _, payload = split_message(pack_model_definitions(ModelDefinitions(), V41))
    forged = struct.pack("<iii", 1, 3, 2**31 - 1) + bytes(100)
    assert parse_model_definitions(payload, V41) == ModelDefinitions()
    with pytest.raises(ProtocolError, match="impossible"):
        parse_model_definitions(forged, V41)


def test_every_truncated_count_or_size_is_refused():
    payload = frame_payload(FrameOfData(3, BODIES))
    for at, _, _ in walk(payload)[0]:
        for cut in range(at, at + 8):
            with pytest.raises(ProtocolError):
                parse_frame(payload[:cut], V41)
    defined = (RigidBodyDescription("bb3", 1), MarkerSetDescription("all", ("a", "b")))
    _, models = split_message(pack_model_definitions(ModelDefinitions(defined), V41))
    for cut in range(len(models)):
        with pytest.raises(ProtocolError):
            parse_model_definitions(models[:cut], V41)


# -- the fake server -------------------------------------------------------------------------


@pytest.mark.parametrize("version", [V30, V40, V41], ids=str)
def test_the_fake_servers_frames_and_models_round_trip(version):
    config = FakeNatNetConfig(bodies=("bb3", "hook3"), natnet_version=version)
    poses = {"bb3": ((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))}
    server = FakeNatNetServer(config, lambda t: poses, clock=lambda: 10.0, wall_clock=lambda: 1e9)
    server.epoch = 10.0
    info = parse_server_info(split_message(server._server_info())[1])
    assert info.natnet_version == version
    message_id, payload = split_message(server._frame(4, 10.0))
    assert message_id == MessageId.FRAMEOFDATA
    frame = parse_frame(payload, version)
    assert [(b.id, b.position, b.tracking_valid) for b in frame.rigid_bodies] == [
        (1, (1.0, 2.0, 3.0), True),
        (2, (0.0, 0.0, 0.0), False),
    ]
    if version >= V41:
        sections, end = walk(payload)
        expected = [(0, 0), (0, 0), (2, 2 * 38), *[(0, 0)] * 5]
        assert [(count, size) for _, count, size in sections] == expected
        assert len(payload) - end == SUFFIX_41
    else:  # no sizes: frame number, 7 counts, 2 bodies, suffix (precision from 4.0)
        assert len(payload) == 4 + 7 * 4 + 2 * 38 + 42 + 8 * (version.major >= 4)
    models = pack_model_definitions(server.models, version)
    assert parse_model_definitions(split_message(models)[1], version) == server.models


# -- properties ------------------------------------------------------------------------------


@FAST
@given(frame=frames())
def test_the_encoders_sizes_announce_their_sections(frame):
    payload = frame_payload(frame)
    sections, end = walk(payload)
    marker_sets = sum(len(s.name.encode()) + 5 + 12 * len(s.markers) for s in frame.marker_sets)
    expected = [(len(frame.marker_sets), marker_sets), (0, 0), (len(frame.rigid_bodies), 0)]
    expected[RIGID_BODIES] = (len(frame.rigid_bodies), 38 * len(frame.rigid_bodies))
    assert [(c, s) for _, c, s in sections] == expected + [(0, 0)] * 5
    assert len(payload) - end == SUFFIX_41


@FAST
@given(
    frame=frames(),
    section=st.sampled_from(SKIPPED),
    content=st.binary(max_size=600),
    data=st.data(),
)
def test_any_skipped_content_leaves_the_rest_of_the_frame(frame, section, content, data):
    count = data.draw(st.integers(0, len(content) // LEAST[section]))
    payload = with_section(frame_payload(frame), SECTIONS.index(section), count, content)
    parsed = parse_frame(payload, V41)
    assert parsed == FrameOfData(**{**frame.__dict__, "marker_sets": ()})


@FAST
@given(frame=frames(), delta=st.integers(-200, 200).filter(bool))
def test_any_wrong_rigid_body_size_is_refused(frame, delta):
    payload = frame_payload(frame)
    size = walk(payload)[0][RIGID_BODIES][2]
    with pytest.raises(ProtocolError, match="FRAMEOFDATA rigid bodies"):
        parse_frame(with_size(payload, RIGID_BODIES, size + delta), V41)
