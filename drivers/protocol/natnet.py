"""OptiTrack NatNet messages as bytes: connect, server info, model definitions, frames of data.

Pure functions shared by the NatNet client (:mod:`drivers.natnet`) and the fake server
(``sim_bridge.natnet_server``). Every datagram is a little-endian header, uint16 message id
and uint16 payload size, followed by exactly that many payload bytes (protocols.md §3.1).

Supported bitstream versions are NatNet 3.0 to 4.x. What changes with the version:

=============================  ===================================================
from                           change
=============================  ===================================================
3.0                            rigid-body descriptions carry marker offsets and active
                               labels; frames carry the three high-resolution stamps
4.0                            rigid-body descriptions carry marker names; frames carry
                               the precision timestamp (seconds, fraction)
4.1                            every model-definition dataset and every frame section
                               carries its size in bytes; frames carry assets
=============================  ===================================================

The precision timestamp follows the NatNet SDK's own Python sample, which reads it for every
major version ≥ 4 (protocols §3.2 gives 4.1).

A FRAMEOFDATA payload (little-endian, no padding)::

    int32                frame number
    the sections below, in this order, each laid out as
        int32            item count n
        int32            size: bytes of the n items that follow (4.1 and later only)
        n items
    suffix               uint32 timecode, uint32 subframe, float64 timestamp [s],
                         uint64 mid-exposure, data-received and transmit stamps,
                         uint32 precision seconds and fraction (4.0 and later),
                         int16 flags (bit 0 recording, bit 1 models changed)

    section              one item
    marker sets          name (NUL-terminated), int32 m, m × float32 x, y, z [m]
    legacy markers       float32 x, y, z [m]
    rigid bodies         38-byte rigid-body record (below)
    skeletons            int32 id, int32 m, m rigid-body records
    assets (4.1+ only)   int32 id, int32 m, m rigid-body records, int32 k, k × 26-byte markers
    labelled markers     int32 id, float32 x, y, z, float32 size, int16 params,
                         float32 residual (26 bytes)
    force plates         int32 id, int32 channels, each channel: int32 k, k × float32
    devices              as force plates

A MODELDEF payload is int32 dataset count, then per dataset int32 kind (0 marker set,
1 rigid body, 2 skeleton, 3 and up other descriptions), from 4.1 int32 size (bytes of the
dataset that follow), and the dataset.

Rigid-body records in a frame (38 bytes from 3.0): int32 id, float32 x, y, z [m], float32
qx, qy, qz, qw (the quaternion in **x, y, z, w** order, as on the wire; every field here
says ``_xyzw``), float32 mean marker error [m], int16 flags with bit 0 = tracking valid.

From 4.1 a parser looks inside only what the station uses: a frame's rigid-body section and
MODELDEF's rigid-body datasets, whose items must fill exactly their announced size. Every
other frame section is skipped by its size without being read (:attr:`FrameOfData.marker_sets`
stays empty) and every other dataset is kept unread as an :class:`OpaqueDataset`. Before 4.1
there are no sizes, so every item is walked; marker sets are then returned, the other
sections skipped item by item.

Parsers check every count and size against the bytes left before reading its items (in a
frame, against the bytes left less the least its rest needs: the later items, the later
sections' counts and sizes, the suffix; so a count the datagram cannot hold is refused
before any item is walked), every string they read for its NUL and UTF-8, and every float
they read for finiteness (a NaN or infinite pose or timestamp refuses the whole message);
any violation is a :class:`ProtocolError`, and no other exception leaves a parser. Packing
writes the unused sections empty. Trailing bytes after a frame's last field are ignored
(NatNet 2's end-of-data tag).

The module is split for size: framing, versions, connect and server info are in
:mod:`.natnet_base`, model definitions in :mod:`.natnet_models`, frames of data here; every
public name is importable from this module.
"""

from dataclasses import dataclass

from drivers.errors import ProtocolError
from drivers.protocol.natnet_base import (
    _I16,
    _I32,
    _LABELED_MARKER_SIZE,
    _RIGID_BODY,
    _SUFFIX_PRECISION,
    _SUFFIX_STAMPS,
    _SUFFIX_TIMECODE,
    _VEC3,
    DEFAULT_COMMAND_PORT,
    DEFAULT_DATA_PORT,
    DEFAULT_MULTICAST_GROUP,
    MessageId,
    NatNetVersion,
    ServerInfo,
    _cstring,
    _expect_size,
    _frame_version,
    _has_sizes,
    _pack,
    _read_count,
    _read_size,
    _Reader,
    _sized_reader,
    pack_connect,
    pack_message,
    pack_server_info,
    parse_connect,
    parse_server_info,
    split_message,
)
from drivers.protocol.natnet_models import (
    Dataset,
    MarkerDescription,
    MarkerSetDescription,
    ModelDefinitions,
    OpaqueDataset,
    RigidBodyDescription,
    SkeletonDescription,
    pack_model_definitions,
    parse_model_definitions,
)

__all__ = [
    "DEFAULT_COMMAND_PORT",
    "DEFAULT_DATA_PORT",
    "DEFAULT_MULTICAST_GROUP",
    "Dataset",
    "FrameOfData",
    "MarkerDescription",
    "MarkerSetData",
    "MarkerSetDescription",
    "MessageId",
    "ModelDefinitions",
    "NatNetVersion",
    "OpaqueDataset",
    "RigidBodyData",
    "RigidBodyDescription",
    "ServerInfo",
    "SkeletonDescription",
    "pack_connect",
    "pack_frame",
    "pack_message",
    "pack_model_definitions",
    "pack_server_info",
    "parse_connect",
    "parse_frame",
    "parse_model_definitions",
    "parse_server_info",
    "split_message",
]

# ---------------------------------------------------------------------------------------------
# Frames of data


@dataclass(frozen=True)
class RigidBodyData:
    """One rigid body in a frame.

    Attributes
    ----------
    id
        Streaming id (names come from the model definitions).
    position
        x, y, z [m, mocap world frame].
    quaternion_xyzw
        Orientation as qx, qy, qz, qw (wire order; the scalar is last).
    mean_error
        Mean marker error [m].
    tracking_valid
        Flag bit 0: the body was tracked in this frame.
    """

    id: int
    position: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]
    mean_error: float = 0.0
    tracking_valid: bool = True


@dataclass(frozen=True)
class MarkerSetData:
    """A marker set in a frame: name and marker positions [m]."""

    name: str
    markers: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class FrameOfData:
    """FRAMEOFDATA: one mocap frame (the fields the station uses).

    Attributes
    ----------
    frame_number
        The server's frame counter.
    rigid_bodies
        Rigid bodies in wire order.
    marker_sets
        Marker sets in wire order; always empty when parsed from NatNet ≥ 4.1, whose
        marker-set section is skipped by its size.
    timecode, timecode_sub
        SMPTE timecode words.
    timestamp
        Server time of the frame [s, server clock].
    stamp_mid_exposure, stamp_data_received, stamp_transmit
        Camera mid-exposure, camera data received by the server, frame transmitted
        [ticks of the server's high-resolution clock, :attr:`ServerInfo.clock_frequency`].
    precision_seconds, precision_fraction
        Precision (PTP) timestamp, NatNet ≥ 4 (0 if unused).
    recording
        Flag bit 0: the server is recording.
    models_changed
        Flag bit 1: the tracked models changed; request the model definitions again.
    """

    frame_number: int
    rigid_bodies: tuple[RigidBodyData, ...] = ()
    marker_sets: tuple[MarkerSetData, ...] = ()
    timecode: int = 0
    timecode_sub: int = 0
    timestamp: float = 0.0
    stamp_mid_exposure: int = 0
    stamp_data_received: int = 0
    stamp_transmit: int = 0
    precision_seconds: int = 0
    precision_fraction: int = 0
    recording: bool = False
    models_changed: bool = False


def pack_frame(frame: FrameOfData, version: NatNetVersion) -> bytes:
    """FRAMEOFDATA for the given bitstream version (3.x or 4.x)."""
    version = _frame_version(version)
    sized = _has_sizes(version)

    def section(count: int, body: bytes = b"") -> bytes:
        return _I32.pack(count) + (_I32.pack(len(body)) if sized else b"") + body

    marker_sets = b"".join(
        _cstring(s.name, "marker set name")
        + _I32.pack(len(s.markers))
        + b"".join(_pack(_VEC3, *m) for m in s.markers)
        for s in frame.marker_sets
    )
    bodies = b"".join(_pack_rigid_body(body) for body in frame.rigid_bodies)
    parts = [
        _pack(_I32, frame.frame_number),
        section(len(frame.marker_sets), marker_sets),
        section(0),  # legacy unlabelled markers
        section(len(frame.rigid_bodies), bodies),
        section(0),  # skeletons
    ]
    if sized:
        parts.append(section(0))  # assets
    parts += [section(0), section(0), section(0)]  # labelled markers, force plates, devices
    parts.append(_pack(_SUFFIX_TIMECODE, frame.timecode, frame.timecode_sub, frame.timestamp))
    parts.append(
        _pack(
            _SUFFIX_STAMPS,
            frame.stamp_mid_exposure,
            frame.stamp_data_received,
            frame.stamp_transmit,
        )
    )
    if version.major >= 4:
        parts.append(_pack(_SUFFIX_PRECISION, frame.precision_seconds, frame.precision_fraction))
    parts.append(_pack(_I16, int(frame.recording) | int(frame.models_changed) << 1))
    return pack_message(MessageId.FRAMEOFDATA, b"".join(parts))


def parse_frame(payload: bytes, version: NatNetVersion) -> FrameOfData:
    """A FRAMEOFDATA payload encoded with the given bitstream version (3.x or 4.x)."""
    version = _frame_version(version)
    reader = _Reader(payload, "NatNet FRAMEOFDATA")
    (frame_number,) = reader.unpack(_I32)
    suffix = _SUFFIX_TIMECODE.size + _SUFFIX_STAMPS.size + _I16.size
    suffix += _SUFFIX_PRECISION.size if version.major >= 4 else 0
    if _has_sizes(version):
        marker_sets, bodies = (), _read_sized_sections(reader, suffix)
    else:
        marker_sets, bodies = _read_sections(reader, suffix)
    timecode, timecode_sub, timestamp = reader.finite(_SUFFIX_TIMECODE, "timestamp")
    exposure, received, transmit = reader.unpack(_SUFFIX_STAMPS)
    precision = reader.unpack(_SUFFIX_PRECISION) if version.major >= 4 else (0, 0)
    (flags,) = reader.unpack(_I16)
    return FrameOfData(
        frame_number=frame_number,
        rigid_bodies=bodies,
        marker_sets=marker_sets,
        timecode=timecode,
        timecode_sub=timecode_sub,
        timestamp=timestamp,
        stamp_mid_exposure=exposure,
        stamp_data_received=received,
        stamp_transmit=transmit,
        precision_seconds=precision[0],
        precision_fraction=precision[1],
        recording=bool(flags & 1),
        models_changed=bool(flags & 2),
    )


_SIZED_SECTIONS = (
    # section, smallest item [bytes]
    ("marker sets", 5),
    ("legacy markers", _VEC3.size),
    ("rigid bodies", _RIGID_BODY.size),
    ("skeletons", 8),
    ("assets", 12),
    ("labelled markers", _LABELED_MARKER_SIZE),
    ("force plates", 8),
    ("devices", 8),
)


def _read_sized_sections(reader: _Reader, suffix: int) -> tuple[RigidBodyData, ...]:
    """The rigid bodies of a ≥ 4.1 frame; every other section is skipped by its size.

    Every count and size must leave room for the later sections' count and size fields and
    the ``suffix`` bytes.
    """
    bodies = ()
    for index, (section, least) in enumerate(_SIZED_SECTIONS):
        what = f"FRAMEOFDATA {section}"
        after = suffix + 2 * _I32.size * (len(_SIZED_SECTIONS) - 1 - index)
        count = _read_count(reader, f"{what} count", least, _I32.size + after)
        size = _read_size(reader, count * least, what, after)
        if section != "rigid bodies":
            reader.skip(size, what)
            continue
        body = _sized_reader(reader, size, what)
        bodies = tuple(_read_rigid_body(body) for _ in range(count))
        _expect_size(body, size, what)
    return bodies


def _read_sections(
    reader: _Reader, suffix: int
) -> tuple[tuple[MarkerSetData, ...], tuple[RigidBodyData, ...]]:
    """The marker sets and rigid bodies of a frame before 4.1, walking every section.

    Every count, of a section or inside an item, must leave room for what follows it at
    least (the section's later items, the later sections' counts and the ``suffix`` bytes),
    so one no datagram could hold is refused before any of its items is walked.
    """

    def after(later_sections: int) -> int:
        return suffix + _I32.size * later_sections

    marker_sets = _read_items(reader, "marker sets", 5, _read_marker_set, after(6))
    _skip_items(reader, "legacy markers", _VEC3.size, after(5))
    count = _read_count(reader, "rigid bodies count", _RIGID_BODY.size, after(4))
    bodies = tuple(_read_rigid_body(reader) for _ in range(count))
    _read_items(reader, "skeletons", 8, _skip_skeleton, after(3))
    _skip_items(reader, "labelled markers", _LABELED_MARKER_SIZE, after(2))
    _read_items(reader, "force plates", 8, _skip_channels, after(1))
    _read_items(reader, "devices", 8, _skip_channels, after(0))
    return marker_sets, bodies


def _read_items(reader: _Reader, what: str, least: int, read, after: int) -> tuple:
    """A section of items of at least ``least`` bytes, each read by ``read(reader, rest)``,
    ``rest`` being what the later items and the ``after`` bytes need at least."""
    count = _read_count(reader, f"{what} count", least, after)
    return tuple(read(reader, least * (count - 1 - index) + after) for index in range(count))


def _skip_items(reader: _Reader, what: str, item_size: int, after: int) -> None:
    reader.skip(item_size * _read_count(reader, f"{what} count", item_size, after), what)


def _pack_rigid_body(body: RigidBodyData) -> bytes:
    if len(body.position) != 3 or len(body.quaternion_xyzw) != 4:
        raise ProtocolError(
            f"rigid body {body.id}: position needs 3 and quaternion_xyzw 4 numbers, got "
            f"{len(body.position)} and {len(body.quaternion_xyzw)}"
        )
    return _pack(
        _RIGID_BODY,
        body.id,
        *body.position,
        *body.quaternion_xyzw,
        body.mean_error,
        int(body.tracking_valid),
    )


def _read_rigid_body(reader: _Reader) -> RigidBodyData:
    body_id, x, y, z, qx, qy, qz, qw, error, flags = reader.finite(_RIGID_BODY, "rigid body")
    return RigidBodyData(body_id, (x, y, z), (qx, qy, qz, qw), error, bool(flags & 1))


def _read_marker_set(reader: _Reader, after: int) -> MarkerSetData:
    name = reader.cstring("marker set name")
    count = _read_count(reader, "marker count", _VEC3.size, after)
    return MarkerSetData(name, tuple(reader.finite(_VEC3, "marker") for _ in range(count)))


def _skip_skeleton(reader: _Reader, after: int) -> None:
    reader.unpack(_I32)
    count = _read_count(reader, "skeleton bone count", _RIGID_BODY.size, after)
    reader.skip(count * _RIGID_BODY.size, "skeleton bones")


def _skip_channels(reader: _Reader, after: int) -> None:
    reader.unpack(_I32)
    channels = _read_count(reader, "channel count", 4, after)
    for index in range(channels):
        rest = 4 * (channels - 1 - index) + after
        reader.skip(4 * _read_count(reader, "channel frame count", 4, rest), "channel frames")
