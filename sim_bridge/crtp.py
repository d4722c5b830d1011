"""CRTP packets as the drone side sees them: one header byte, at most 30 payload bytes.

The header (protocols §1.1, cflib ``crtp/crtpstack.py``): bits 7–4 port, bits 3–2 used by
safelink on the radio (cflib sets both to 1), bits 1–0 channel. Over cflib's ``udp://``
driver each datagram is exactly one packet, with no framing and no checksum.
"""

import enum
import errno
import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass

from drivers.errors import ProtocolError

MAX_DATA_SIZE = 30
"""Largest CRTP payload [bytes] (``CRTP_MAX_DATA_SIZE`` in the firmware)."""
NULL_HEADER = 0xFF
"""The null packet (port 15, channel 3): the radio's poll, cflib's UDP scan probe."""


class Port(enum.IntEnum):
    """CRTP port numbers (protocols §1.1)."""

    CONSOLE = 0x00
    APP = 0x01
    """AIMotionLab firmware only: channel 1 carries the rod pose (lab §11)."""
    PARAM = 0x02
    COMMANDER = 0x03
    MEM = 0x04
    LOGGING = 0x05
    LOCALIZATION = 0x06
    COMMANDER_GENERIC = 0x07
    SETPOINT_HL = 0x08
    SUPERVISOR = 0x09
    PLATFORM = 0x0D
    LINKCTRL = 0x0F


@dataclass(frozen=True)
class CrtpPacket:
    """One CRTP packet: port, channel and payload."""

    port: int
    """CRTP port, 0 … 15."""
    channel: int
    """Channel within the port, 0 … 3."""
    data: bytes = b""
    """Payload, 0 … :data:`MAX_DATA_SIZE` bytes."""

    def __post_init__(self) -> None:
        if not (0 <= self.port <= 15 and 0 <= self.channel <= 3):
            raise ProtocolError(f"crtp: port {self.port} or channel {self.channel} out of range")
        if len(self.data) > MAX_DATA_SIZE:
            raise ProtocolError(f"crtp: {len(self.data)} payload bytes, at most {MAX_DATA_SIZE}")

    @property
    def is_null(self) -> bool:
        """True for the null packet (port 15, channel 3)."""
        return self.port == 15 and self.channel == 3


def encode_crtp(packet: CrtpPacket) -> bytes:
    """The datagram of one packet: header byte then payload (safelink bits set as cflib does)."""
    return bytes([packet.port << 4 | 0b1100 | packet.channel]) + bytes(packet.data)


def decode_crtp(raw: bytes) -> CrtpPacket:
    """Parse one datagram; an empty or over-long one raises :class:`ProtocolError`."""
    raw = bytes(raw)
    if not 1 <= len(raw) <= MAX_DATA_SIZE + 1:
        raise ProtocolError(f"crtp: datagram of {len(raw)} bytes, expected 1 … 31")
    return CrtpPacket(raw[0] >> 4, raw[0] & 0b11, raw[1:])


class CType(enum.Enum):
    """C types of log and parameter variables: (log type id, parameter type id, struct code)."""

    UINT8 = (0x01, 0x08, "B")
    UINT16 = (0x02, 0x09, "H")
    UINT32 = (0x03, 0x0A, "I")
    INT8 = (0x04, 0x00, "b")
    INT16 = (0x05, 0x01, "h")
    INT32 = (0x06, 0x02, "i")
    FLOAT = (0x07, 0x06, "f")

    @property
    def log_id(self) -> int:
        """Type id in the log TOC (cflib ``LogTocElement.types``)."""
        return self.value[0]

    @property
    def param_id(self) -> int:
        """Type id in the parameter TOC (cflib ``ParamTocElement.types``)."""
        return self.value[1]

    @property
    def code(self) -> str:
        """The :mod:`struct` code (little-endian with ``<``)."""
        return self.value[2]

    @classmethod
    def from_log_id(cls, ident: int) -> "CType":
        """The type of a log TOC id; unknown ids raise :class:`ProtocolError`."""
        for ctype in cls:
            if ctype.log_id == ident:
                return ctype
        raise ProtocolError(f"log: unknown type id 0x{ident:02X}")


@dataclass(frozen=True)
class TocEntry:
    """One log variable or parameter: ``group.name``, C type, read-only flag, initial value."""

    group: str
    name: str
    ctype: CType
    read_only: bool = False
    value: float = 0.0

    @property
    def full_name(self) -> str:
        """``group.name``."""
        return f"{self.group}.{self.name}"

    def describe(self, *, log: bool) -> bytes:
        """The TOC element bytes after the id: type byte, then ``group\\0name\\0``."""
        kind = self.ctype.log_id if log else self.ctype.param_id | (0x40 * self.read_only)
        return bytes([kind]) + f"{self.group}\0{self.name}\0".encode("ascii")


TOC_INFO_V2 = 3
TOC_ITEM_V2 = 2


def toc_crc(entries: tuple[TocEntry, ...], *, log: bool) -> int:
    """CRC-32 identifying a TOC (cflib caches TOCs by it)."""
    return zlib.crc32(b"".join(e.describe(log=log) for e in entries))


def toc_reply(entries: tuple[TocEntry, ...], request: bytes, *, log: bool) -> bytes | None:
    """The answer to a version-2 TOC request (info or item), or None for anything else."""
    if request[:1] == bytes([TOC_INFO_V2]):
        return struct.pack("<BHIBB", TOC_INFO_V2, len(entries), toc_crc(entries, log=log), 16, 16)
    if len(request) == 3 and request[0] == TOC_ITEM_V2:
        index = request[1] | request[2] << 8
        if index < len(entries):
            return request[:3] + entries[index].describe(log=log)
    return None


MAX_LOG_BLOCK = 26
"""Largest log block payload [bytes] after block id and timestamp."""
LOG_CREATE_V2, LOG_APPEND_V2, LOG_DELETE = 6, 7, 2


@dataclass
class LogBlock:
    """One log block: its variables, each with the type it is fetched as."""

    variables: list[tuple[TocEntry, CType]]

    def size(self) -> int:
        """Payload bytes of one sample."""
        return sum(struct.calcsize("<" + fetch.code) for _, fetch in self.variables)

    def pack(self, block_id: int, values: Mapping[str, float], stamp_ms: int) -> bytes:
        """A LOGDATA payload: id, 24-bit timestamp [ms], then each value (missing ones 0)."""
        body = bytearray([block_id]) + (stamp_ms & 0xFFFFFF).to_bytes(3, "little")
        for entry, fetch in self.variables:
            value = values.get(entry.full_name, 0)
            body += struct.pack(
                "<" + fetch.code, float(value) if fetch is CType.FLOAT else int(value)
            )
        return bytes(body)


def configure_log_block(
    blocks: dict[int, LogBlock], toc: tuple[TocEntry, ...], command: int, data: bytes
) -> int:
    """Apply a version-2 create, append or delete to ``blocks``; the errno status (0 = done).

    ``data`` follows the command byte: block id, then (type byte, u16 TOC id) per variable.
    An empty ``data`` or an unknown type raises :class:`ProtocolError`; a refused command
    leaves ``blocks`` as it was.
    """
    if not data:
        raise ProtocolError("log: block command without a block id")
    block_id, items = data[0], data[1:]
    block = blocks.get(block_id)
    if command == LOG_DELETE:
        return errno.ENOENT if blocks.pop(block_id, None) is None else 0
    if (command == LOG_CREATE_V2) == (block is not None):
        return errno.EEXIST if command == LOG_CREATE_V2 else errno.ENOENT
    variables = list(block.variables) if block else []
    for i in range(0, len(items) - 2, 3):
        ident = items[i + 1] | items[i + 2] << 8
        if ident >= len(toc):
            return errno.ENOENT
        variables.append((toc[ident], CType.from_log_id(items[i] & 0x0F)))
    grown = LogBlock(variables)
    if grown.size() > MAX_LOG_BLOCK:
        return errno.E2BIG
    blocks[block_id] = grown
    return 0
