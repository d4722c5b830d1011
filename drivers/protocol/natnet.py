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
                               is preceded by its size in bytes; frames carry assets
=============================  ===================================================

The precision timestamp follows the NatNet SDK's own Python sample, which reads it for every
major version ≥ 4 (protocols.md gives 4.1).

Rigid-body records in a frame (38 bytes from 3.0): int32 id, float32 x, y, z [m], float32
qx, qy, qz, qw (the quaternion in **x, y, z, w** order, as on the wire; every field here
says ``_xyzw``), float32 mean marker error [m], int16 flags with bit 0 = tracking valid.

Parsers check every count against the bytes left, every string for its NUL and UTF-8, and
every 4.1 size prefix against what it announces; any violation is a :class:`ProtocolError`.
Frame sections the station does not use (skeletons, assets, labelled markers, force plates,
devices) are checked for length and skipped; packing writes them empty. Trailing bytes after
a frame's last field are ignored (NatNet 2's end-of-data tag).
"""

import struct
from dataclasses import dataclass
from enum import IntEnum

from drivers.errors import InputError, ProtocolError
from drivers.protocol.spline import Reader

DEFAULT_COMMAND_PORT = 1510
"""Motive's command port (UDP) [protocols.md §3.1]."""
DEFAULT_DATA_PORT = 1511
"""Motive's data port (UDP)."""
DEFAULT_MULTICAST_GROUP = "239.255.42.99"
"""Motive's default multicast group."""


class MessageId(IntEnum):
    """NatNet message ids (the header's first field)."""

    CONNECT = 0
    SERVERINFO = 1
    REQUEST = 2
    RESPONSE = 3
    REQUEST_MODELDEF = 4
    MODELDEF = 5
    REQUEST_FRAMEOFDATA = 6
    FRAMEOFDATA = 7
    MESSAGESTRING = 8
    DISCONNECT = 9
    KEEPALIVE = 10
    UNRECOGNIZED_REQUEST = 100


_HEADER = struct.Struct("<HH")
_I32 = struct.Struct("<i")
_I16 = struct.Struct("<h")
_VERSION = struct.Struct("<4B")
_VEC3 = struct.Struct("<3f")
_RIGID_BODY = struct.Struct("<i3f4ffh")
_RB_DESCRIPTION = struct.Struct("<ii3f")
_SERVER_TAIL = struct.Struct("<QH?4s")
_SUFFIX_TIMECODE = struct.Struct("<IId")
_SUFFIX_STAMPS = struct.Struct("<QQQ")
_SUFFIX_PRECISION = struct.Struct("<II")
_NAME_FIELD = 256
_CONNECT_PAYLOAD = 271
_CONNECT_VERSION_AT = 265
_MAX_PAYLOAD = 0xFFFF
_ASSET_MARKER_SIZE = 26
_LABELED_MARKER_SIZE = 26


class _Reader(Reader):
    """The shared byte cursor, plus NUL-terminated UTF-8 strings."""

    def cstring(self, what: str) -> str:
        """The next NUL-terminated string (the NUL is consumed); truncation if none."""
        raw = bytearray()
        while (byte := self.take(1)) != b"\0":
            raw += byte
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as error:
            raise ProtocolError(f"NatNet {what} is not UTF-8: {error}") from None


@dataclass(frozen=True, order=True)
class NatNetVersion:
    """A four-part version number (major, minor, build, revision), ordered."""

    major: int
    minor: int
    build: int = 0
    revision: int = 0

    def __post_init__(self) -> None:
        for name in ("major", "minor", "build", "revision"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
                raise InputError(f"NatNetVersion.{name}: expected an integer 0…255, got {value!r}")

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.build}.{self.revision}"


def _frame_version(version: NatNetVersion) -> NatNetVersion:
    if not isinstance(version, NatNetVersion):
        raise InputError(f"version: expected a NatNetVersion, got {type(version).__name__}")
    if not 3 <= version.major <= 4:
        raise InputError(f"version: NatNet {version} unsupported; supported: 3.x and 4.x")
    return version


def _has_sizes(version: NatNetVersion) -> bool:
    return (version.major, version.minor) >= (4, 1)


# ---------------------------------------------------------------------------------------------
# Envelope and small messages


def pack_message(message_id: int, payload: bytes = b"") -> bytes:
    """One datagram: header (id, size) and payload.

    Raises
    ------
    ProtocolError
        If the payload is longer than the header's uint16 size can say (65535 bytes).
    """
    if len(payload) > _MAX_PAYLOAD:
        raise ProtocolError(f"NatNet payload of {len(payload)} bytes exceeds {_MAX_PAYLOAD}")
    return _HEADER.pack(int(message_id), len(payload)) + bytes(payload)


def split_message(datagram: bytes) -> tuple[int, bytes]:
    """The message id and payload of one datagram.

    The id is returned as a plain int (unknown ids are not an error here); the payload size
    in the header must equal the bytes that follow it.
    """
    reader = _Reader(datagram, "NatNet datagram")
    message_id, size = reader.unpack(_HEADER)
    if size != reader.remaining:
        raise ProtocolError(
            f"NatNet datagram: header says {size} payload bytes, {reader.remaining} follow"
        )
    return message_id, reader.take(size)


def pack_connect(requested: NatNetVersion) -> bytes:
    """CONNECT as the SDK 4 sample sends it: "Ping", NULs, requested version at 265–268."""
    payload = bytearray(_CONNECT_PAYLOAD)
    payload[0:4] = b"Ping"
    payload[_CONNECT_VERSION_AT : _CONNECT_VERSION_AT + 4] = _VERSION.pack(
        requested.major, requested.minor, requested.build, requested.revision
    )
    return pack_message(MessageId.CONNECT, bytes(payload))


def parse_connect(payload: bytes) -> NatNetVersion | None:
    """The version a CONNECT payload requests, or None if it requests none (older clients)."""
    reader = _Reader(payload, "NatNet CONNECT")
    if reader.remaining < _CONNECT_VERSION_AT + 4:
        return None
    reader.take(_CONNECT_VERSION_AT)
    version = NatNetVersion(*reader.unpack(_VERSION))
    return None if version == NatNetVersion(0, 0) else version


# ---------------------------------------------------------------------------------------------
# Server info


@dataclass(frozen=True)
class ServerInfo:
    """SERVERINFO: who the server is and how it streams.

    Attributes
    ----------
    application_name
        Server application, e.g. ``"Motive"`` (≤ 255 bytes of UTF-8).
    application_version
        Server application version.
    natnet_version
        The bitstream version frames and model definitions are encoded with.
    clock_frequency
        Ticks per second of the server's high-resolution clock [Hz] (0 before NatNet 3).
    data_port
        The server's data port [UDP port].
    multicast
        True if frames go to a multicast group, False for unicast.
    multicast_group
        Dotted IPv4 multicast group.
    """

    application_name: str
    application_version: NatNetVersion
    natnet_version: NatNetVersion
    clock_frequency: int
    data_port: int
    multicast: bool
    multicast_group: str


def pack_server_info(info: ServerInfo) -> bytes:
    """SERVERINFO in the NatNet 3+ layout (name[256], versions, clock, port, mode, group)."""
    name = _cstring(info.application_name, "application_name")
    if len(name) > _NAME_FIELD:
        raise ProtocolError(f"application_name {info.application_name!r}: over 255 bytes")
    group = info.multicast_group.split(".") if isinstance(info.multicast_group, str) else ()
    if len(group) != 4 or not all(part.isdecimal() and int(part) < 256 for part in group):
        raise ProtocolError(f"multicast_group {info.multicast_group!r}: expected dotted IPv4")
    tail = _pack(
        _SERVER_TAIL, info.clock_frequency, info.data_port, info.multicast, bytes(map(int, group))
    )
    versions = _pack_version(info.application_version) + _pack_version(info.natnet_version)
    return pack_message(MessageId.SERVERINFO, name.ljust(_NAME_FIELD, b"\0") + versions + tail)


def parse_server_info(payload: bytes) -> ServerInfo:
    """A SERVERINFO payload (264 bytes before NatNet 3, 279 from 3.0)."""
    reader = _Reader(payload, "NatNet SERVERINFO")
    raw_name = reader.take(_NAME_FIELD).split(b"\0", 1)[0]
    try:
        name = raw_name.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ProtocolError(f"NatNet SERVERINFO: application name not UTF-8: {error}") from None
    application_version = NatNetVersion(*reader.unpack(_VERSION))
    natnet_version = NatNetVersion(*reader.unpack(_VERSION))
    clock, port, multicast, group = 0, 0, False, b"\0\0\0\0"
    if natnet_version.major >= 3:
        clock, port, multicast, group = reader.unpack(_SERVER_TAIL)
    if reader.remaining:
        raise ProtocolError(f"NatNet SERVERINFO: {reader.remaining} unexpected trailing bytes")
    return ServerInfo(
        application_name=name,
        application_version=application_version,
        natnet_version=natnet_version,
        clock_frequency=clock,
        data_port=port,
        multicast=bool(multicast),
        multicast_group=".".join(str(b) for b in group),
    )


# ---------------------------------------------------------------------------------------------
# Model definitions


@dataclass(frozen=True)
class MarkerDescription:
    """A marker of a rigid body's definition: offset [m, body frame], active label, name."""

    offset: tuple[float, float, float]
    active_label: int
    name: str = ""


@dataclass(frozen=True)
class RigidBodyDescription:
    """A rigid body's definition: its streaming name and id, parent, offset [m], markers."""

    name: str
    id: int
    parent_id: int = -1
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    markers: tuple[MarkerDescription, ...] = ()


@dataclass(frozen=True)
class MarkerSetDescription:
    """A marker set's definition: name and marker names."""

    name: str
    marker_names: tuple[str, ...] = ()


@dataclass(frozen=True)
class SkeletonDescription:
    """A skeleton's definition: name, id and bones (rigid-body descriptions)."""

    name: str
    id: int
    bones: tuple[RigidBodyDescription, ...] = ()


@dataclass(frozen=True)
class OpaqueDataset:
    """A dataset this module does not interpret (kind 3–6 …), kept as bytes; needs ≥ 4.1."""

    kind: int
    payload: bytes


Dataset = MarkerSetDescription | RigidBodyDescription | SkeletonDescription | OpaqueDataset
_KIND = {MarkerSetDescription: 0, RigidBodyDescription: 1, SkeletonDescription: 2}


@dataclass(frozen=True)
class ModelDefinitions:
    """MODELDEF: the datasets in the order the server sent them."""

    datasets: tuple[Dataset, ...] = ()

    @property
    def rigid_bodies(self) -> tuple[RigidBodyDescription, ...]:
        """The top-level rigid-body definitions (skeleton bones excluded)."""
        return tuple(d for d in self.datasets if isinstance(d, RigidBodyDescription))

    def rigid_body_ids(self) -> dict[str, int]:
        """Streaming id of each top-level rigid body, by name."""
        return {body.name: body.id for body in self.rigid_bodies}


def pack_model_definitions(models: ModelDefinitions, version: NatNetVersion) -> bytes:
    """MODELDEF for the given bitstream version."""
    version = _frame_version(version)
    parts = [_I32.pack(len(models.datasets))]
    for dataset in models.datasets:
        if isinstance(dataset, OpaqueDataset):
            if not _has_sizes(version) or dataset.kind in _KIND.values():
                raise ProtocolError(
                    f"opaque dataset kind {dataset.kind}: needs NatNet ≥ 4.1 "
                    "and a kind other than 0, 1, 2"
                )
            kind, body = dataset.kind, bytes(dataset.payload)
        elif type(dataset) in _KIND:
            kind, body = _KIND[type(dataset)], _pack_dataset(dataset, version)
        else:
            raise ProtocolError(f"not a NatNet dataset: {type(dataset).__name__}")
        parts.append(_I32.pack(kind))
        if _has_sizes(version):
            parts.append(_I32.pack(len(body)))
        parts.append(body)
    return pack_message(MessageId.MODELDEF, b"".join(parts))


def parse_model_definitions(payload: bytes, version: NatNetVersion) -> ModelDefinitions:
    """A MODELDEF payload encoded with the given bitstream version.

    Before 4.1 only marker sets, rigid bodies and skeletons can be read (other kinds have no
    size prefix to skip them by); from 4.1 other kinds are kept as :class:`OpaqueDataset`.
    """
    version = _frame_version(version)
    reader = _Reader(payload, "NatNet MODELDEF")
    count = _read_count(reader, "dataset count", 8 if _has_sizes(version) else 4)
    datasets = []
    for _ in range(count):
        (kind,) = reader.unpack(_I32)
        if _has_sizes(version):
            size = _read_count(reader, f"dataset kind {kind} size", 1)
            body = _Reader(reader.take(size), f"NatNet MODELDEF dataset kind {kind}")
            if kind in (0, 1, 2):
                datasets.append(_read_dataset(body, kind, version))
                _expect_end(body)
            else:
                datasets.append(OpaqueDataset(kind, body.take(body.remaining)))
        elif kind in (0, 1, 2):
            datasets.append(_read_dataset(reader, kind, version))
        else:
            raise ProtocolError(f"NatNet MODELDEF: cannot skip dataset kind {kind} before 4.1")
    _expect_end(reader)
    return ModelDefinitions(tuple(datasets))


def _pack_dataset(dataset: Dataset, version: NatNetVersion) -> bytes:
    if isinstance(dataset, MarkerSetDescription):
        names = b"".join(_cstring(n, "marker name") for n in dataset.marker_names)
        return (
            _cstring(dataset.name, "marker set name") + _I32.pack(len(dataset.marker_names)) + names
        )
    if isinstance(dataset, SkeletonDescription):
        bones = b"".join(_pack_rigid_body_description(b, version) for b in dataset.bones)
        head = _cstring(dataset.name, "skeleton name") + _pack(_I32, dataset.id)
        return head + _I32.pack(len(dataset.bones)) + bones
    return _pack_rigid_body_description(dataset, version)


def _pack_rigid_body_description(body: RigidBodyDescription, version: NatNetVersion) -> bytes:
    parts = [
        _cstring(body.name, "rigid body name"),
        _pack(_RB_DESCRIPTION, body.id, body.parent_id, *body.offset),
        _I32.pack(len(body.markers)),
    ]
    parts += [_pack(_VEC3, *marker.offset) for marker in body.markers]
    parts += [_pack(_I32, marker.active_label) for marker in body.markers]
    if version.major >= 4:
        parts += [_cstring(marker.name, "marker name") for marker in body.markers]
    elif any(marker.name for marker in body.markers):
        raise ProtocolError(f"marker names need NatNet ≥ 4.0, not {version}")
    return b"".join(parts)


def _read_dataset(reader: _Reader, kind: int, version: NatNetVersion) -> Dataset:
    if kind == 0:
        name = reader.cstring("marker set name")
        count = _read_count(reader, "marker name count", 1)
        return MarkerSetDescription(
            name, tuple(reader.cstring("marker name") for _ in range(count))
        )
    if kind == 2:
        name = reader.cstring("skeleton name")
        (skeleton_id,) = reader.unpack(_I32)
        count = _read_count(reader, "bone count", _RB_DESCRIPTION.size + 5)
        bones = tuple(_read_rigid_body_description(reader, version) for _ in range(count))
        return SkeletonDescription(name, skeleton_id, bones)
    return _read_rigid_body_description(reader, version)


def _read_rigid_body_description(reader: _Reader, version: NatNetVersion) -> RigidBodyDescription:
    name = reader.cstring("rigid body name")
    body_id, parent_id, *offset = reader.unpack(_RB_DESCRIPTION)
    count = _read_count(reader, "marker count", 16 + (version.major >= 4))
    offsets = [reader.unpack(_VEC3) for _ in range(count)]
    labels = [reader.unpack(_I32)[0] for _ in range(count)]
    names = [reader.cstring("marker name") if version.major >= 4 else "" for _ in labels]
    markers = tuple(
        MarkerDescription(o, lab, n) for o, lab, n in zip(offsets, labels, names, strict=True)
    )
    return RigidBodyDescription(name, body_id, parent_id, tuple(offset), markers)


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
        Marker sets in wire order.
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
    marker_sets = _read_section(reader, version, "marker sets", 5, _read_marker_set)
    _read_section(reader, version, "legacy markers", 12, lambda r: r.take(12))
    bodies = _read_section(reader, version, "rigid bodies", 38, _read_rigid_body)
    _read_section(reader, version, "skeletons", 8, _skip_skeleton)
    if _has_sizes(version):
        _read_section(reader, version, "assets", 12, _skip_asset)
    _read_section(reader, version, "labelled markers", 26, lambda r: r.take(_LABELED_MARKER_SIZE))
    _read_section(reader, version, "force plates", 8, _skip_channels)
    _read_section(reader, version, "devices", 8, _skip_channels)
    timecode, timecode_sub, timestamp = reader.unpack(_SUFFIX_TIMECODE)
    exposure, received, transmit = reader.unpack(_SUFFIX_STAMPS)
    precision = reader.unpack(_SUFFIX_PRECISION) if version.major >= 4 else (0, 0)
    (flags,) = reader.unpack(_I16)
    return FrameOfData(
        frame_number=frame_number,
        rigid_bodies=tuple(bodies),
        marker_sets=tuple(marker_sets),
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
    body_id, x, y, z, qx, qy, qz, qw, error, flags = reader.unpack(_RIGID_BODY)
    return RigidBodyData(body_id, (x, y, z), (qx, qy, qz, qw), error, bool(flags & 1))


def _read_marker_set(reader: _Reader) -> MarkerSetData:
    name = reader.cstring("marker set name")
    count = _read_count(reader, "marker count", 12)
    return MarkerSetData(name, tuple(reader.unpack(_VEC3) for _ in range(count)))


def _skip_skeleton(reader: _Reader) -> None:
    reader.unpack(_I32)
    count = _read_count(reader, "skeleton bone count", _RIGID_BODY.size)
    reader.take(count * _RIGID_BODY.size)


def _skip_asset(reader: _Reader) -> None:
    reader.unpack(_I32)
    bodies = _read_count(reader, "asset rigid body count", _RIGID_BODY.size)
    reader.take(bodies * _RIGID_BODY.size)
    markers = _read_count(reader, "asset marker count", _ASSET_MARKER_SIZE)
    reader.take(markers * _ASSET_MARKER_SIZE)


def _skip_channels(reader: _Reader) -> None:
    reader.unpack(_I32)
    channels = _read_count(reader, "channel count", 4)
    for _ in range(channels):
        reader.take(4 * _read_count(reader, "channel frame count", 4))


def _read_section(reader: _Reader, version: NatNetVersion, what: str, min_size: int, read) -> list:
    count = _read_count(reader, f"{what} count", min_size)
    if not _has_sizes(version):
        return [read(reader) for _ in range(count)]
    size = _read_count(reader, f"{what} size", 1)
    body = _Reader(reader.take(size), f"NatNet FRAMEOFDATA {what}")
    if count * min_size > size:
        raise ProtocolError(f"NatNet FRAMEOFDATA {what}: {count} items cannot fit {size} bytes")
    items = [read(body) for _ in range(count)]
    _expect_end(body)
    return items


# ---------------------------------------------------------------------------------------------
# Helpers


def _pack(layout: struct.Struct, *values) -> bytes:
    try:
        return layout.pack(*values)
    except (struct.error, TypeError, OverflowError) as error:
        raise ProtocolError(f"NatNet field cannot be encoded: {error}") from error


def _pack_version(version: NatNetVersion) -> bytes:
    return _VERSION.pack(version.major, version.minor, version.build, version.revision)


def _cstring(text: str, what: str) -> bytes:
    if not isinstance(text, str):
        raise ProtocolError(f"{what}: expected a string, got {type(text).__name__}")
    raw = text.encode("utf-8", errors="strict")
    if b"\0" in raw:
        raise ProtocolError(f"{what} {text!r}: contains NUL")
    return raw + b"\0"


def _read_count(reader: _Reader, what: str, min_size: int) -> int:
    (count,) = reader.unpack(_I32)
    if count < 0 or count * min_size > reader.remaining:
        raise ProtocolError(f"NatNet {what} {count}: impossible with {reader.remaining} bytes left")
    return count


def _expect_end(reader: _Reader) -> None:
    if reader.remaining:
        raise ProtocolError(f"NatNet: {reader.remaining} bytes left over after the last field")
