"""NatNet's common wire pieces: message framing, versions, connect, server info, helpers.

Part of :mod:`drivers.protocol.natnet` (import from there; the layout of every message is
described in that module's docstring); :mod:`.natnet_models` and the frame code build on it.
"""

import math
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
_LABELED_MARKER_SIZE = 26


class _Reader(Reader):
    """The shared byte cursor, plus skipping, NUL-terminated UTF-8 strings and finite floats."""

    def skip(self, count: int, what: str) -> None:
        """Move past the next ``count`` bytes without reading or copying them."""
        if count < 0 or count > self.remaining:
            raise ProtocolError(
                f"NatNet {what}: cannot skip {count} bytes at offset {self.position}, "
                f"{self.remaining} left"
            )
        self._position += count

    def cstring(self, what: str) -> str:
        """The next NUL-terminated string (the NUL is consumed); truncation if none."""
        end = self._data.find(b"\0", self.position)
        if end < 0:
            raise ProtocolError(
                f"NatNet {what}: no NUL terminator after offset {self.position} "
                f"({self.remaining} bytes left)"
            )
        raw = self.take(end - self.position)
        self.take(1)
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as error:
            raise ProtocolError(f"NatNet {what} is not UTF-8: {error}") from None

    def finite(self, layout: struct.Struct, what: str) -> tuple:
        """The next fields of ``layout``; :class:`ProtocolError` if a float is NaN or ±inf."""
        values = self.unpack(layout)
        if not all(math.isfinite(v) for v in values if isinstance(v, float)):
            raise ProtocolError(f"NatNet {what}: non-finite number in {values}")
        return values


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


def _read_count(reader: _Reader, what: str, min_size: int, after: int = 0) -> int:
    """An item count whose items, of at least ``min_size`` bytes each, fit in what is left
    less the ``after`` bytes that the rest of the message needs at least; checked before any
    item is read, so a count no message could hold costs nothing."""
    (count,) = reader.unpack(_I32)
    if count < 0 or count * min_size + after > reader.remaining:
        raise ProtocolError(
            f"NatNet {what} {count}: impossible with {reader.remaining} bytes left"
            + (f", {after} of them needed after the items" if after else "")
        )
    return count


def _read_size(reader: _Reader, least: int, what: str, after: int = 0) -> int:
    """A 4.1 byte count: at least ``least`` (what its item count needs), at most what is left
    less the ``after`` bytes that the rest of the message needs at least."""
    (size,) = reader.unpack(_I32)
    if not least <= size <= reader.remaining - after:
        raise ProtocolError(
            f"NatNet {what}: announced size {size} impossible "
            f"(needs ≥ {least} bytes, {reader.remaining} left"
            + (f", {after} of them needed after it)" if after else ")")
        )
    return size


def _sized_reader(reader: _Reader, size: int, what: str) -> _Reader:
    """A reader over the next ``size`` bytes (a section or dataset of announced size)."""
    return _Reader(reader.take(size), f"NatNet {what}")


def _expect_size(body: _Reader, size: int, what: str) -> None:
    """:class:`ProtocolError` unless the content of ``body`` filled its announced ``size``."""
    if body.remaining:
        raise ProtocolError(
            f"NatNet {what}: announced {size} bytes, its content ends after {size - body.remaining}"
        )
