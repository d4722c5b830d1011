"""Chunked, acknowledged, CRC-verified transfer of a blob (a mission bundle) over small packets.

One layer for every carrier, parametrized by the carrier's payload size (:class:`Framing`):
30-byte CRTP payloads (:data:`CRTP_FRAMING`, e.g. on the app channel, protocols §1.9) and
128-byte MAVLink ``TUNNEL`` payloads (:data:`TUNNEL_FRAMING`, ``payload_type`` =
:data:`TUNNEL_PAYLOAD_TYPE`, ``payload_length`` = the packet's length, protocols §2.2).
The carrier itself gives no guarantee: packets may be lost, duplicated or reordered.

Two receive slots (0 and 1) allow double buffering: a replan is uploaded into the free slot
while the plan in the other one flies; :meth:`ChunkReceiver.protect` makes the flying slot
refuse uploads. A transfer is named by its slot and a sender-chosen ``tag`` (uint8): a new
tag, length or CRC in a BEGIN starts a new transfer and discards the slot's content; the same
BEGIN again only re-acknowledges, so an identical re-upload is cheap. A slot's bytes become
available (:meth:`ChunkReceiver.verified`) only once every chunk has arrived and the CRC-32
of the reassembled bytes equals the CRC announced in BEGIN.

Packet layout (little-endian; every packet starts with the same 4 bytes and ends with a
2-byte check)::

    offset  size  field
    0       1     bits 7–4: protocol version (2); bit 3: slot; bits 2–0: kind
                  (1 BEGIN, 2 DATA, 3 QUERY, 4 ACK)
    1       1     tag (uint8) of the transfer
    2       2     u16: DATA sequence number; ACK next missing sequence; 0 otherwise

    BEGIN  (sender → receiver), 14 bytes:
    4       4     u32 total length [bytes], ≥ 1
    8       4     u32 CRC-32 (zlib.crc32) of the whole blob
    12      2     u16 chunk size [bytes] = packet size − 6
    DATA   (sender → receiver), 5 … packet size bytes:
    4       …     chunk: bytes [seq · chunk size, …) of the blob; the byte offset is
                  seq × chunk size; every chunk is full except the last
    QUERY  (sender → receiver), 4 bytes: asks for an ACK
    ACK    (receiver → sender), 5 … packet size bytes:
    4       1     status (0 receiving, 1 verified, 2 CRC mismatch, 3 unknown transfer,
                  4 refused)
    5       …     bitmap: bit i (LSB first) of byte i // 8 set ⇔ chunk next + 1 + i arrived;
                  covers at most 8 · (packet size − 7) chunks, never past the last chunk
    last 2  2     u16 check: CRC-16/CCITT-FALSE (:func:`binascii.crc_hqx`, initial value
                  0xFFFF) of every byte before it

The check makes each packet verifiable on its own: a DATA corrupted on the way (bit errors
the carrier's own CRC missed) is dropped like a lost one and resent, instead of spoiling the
whole blob's CRC-32 at the end. There is no offset field: a chunk's byte offset is
seq × chunk size, the chunk size being fixed by BEGIN, which leaves 24 of CRTP's 30 bytes
for data. A receiver refuses (status 4) a
BEGIN into its protected slot, longer than its ``max_length``, or with another chunk size.

The receiver (:class:`ChunkReceiver`, here; the drone's firmware implements the same)
acknowledges every BEGIN and QUERY, every ``ack_every`` new chunks, the last chunk, every
duplicate (a sign that the sender is resending) and completion. The sending side is
:class:`drivers.protocol.chunk_sender.ChunkSender`. Both machines are pure: they take packets
and the time and return packets; no sockets.
"""

import binascii
import enum
import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np

from drivers.errors import ChecksumError, InputError, ProtocolError

PROTOCOL_VERSION = 2
TUNNEL_PAYLOAD_TYPE = 0xC0DE
"""MAVLink ``TUNNEL.payload_type`` of these packets (private range ≥ 32768)."""
HEADER_SIZE = 4
CHECK_SIZE = 2
MAX_CHUNKS = 65535
SLOTS = (0, 1)
_HEADER = struct.Struct("<BBH")
_BEGIN = struct.Struct("<IIH")
_CHECK = struct.Struct("<H")
_BEGIN_SIZE = HEADER_SIZE + _BEGIN.size + CHECK_SIZE


class Kind(enum.IntEnum):
    """Packet kinds (bits 2–0 of byte 0)."""

    BEGIN = 1
    DATA = 2
    QUERY = 3
    ACK = 4


class Status(enum.IntEnum):
    """A receive slot's state as reported in an ACK."""

    RECEIVING = 0
    VERIFIED = 1
    CRC_MISMATCH = 2
    UNKNOWN_TRANSFER = 3
    REFUSED = 4


@dataclass(frozen=True)
class Framing:
    """The carrier's payload size, from which every other size follows."""

    packet_size: int
    """Largest packet [bytes] including the 4-byte header and the 2-byte check: 30 for CRTP,
    128 for TUNNEL."""

    def __post_init__(self) -> None:
        if type(self.packet_size) is not int or not _BEGIN_SIZE <= self.packet_size <= 4096:
            raise InputError(
                f"packet_size: expected {_BEGIN_SIZE} … 4096, got {self.packet_size!r}"
            )

    @property
    def chunk_size(self) -> int:
        """Blob bytes per DATA packet."""
        return self.packet_size - HEADER_SIZE - CHECK_SIZE

    @property
    def bitmap_bits(self) -> int:
        """Chunks an ACK's bitmap can report."""
        return 8 * (self.chunk_size - 1)

    @property
    def max_length(self) -> int:
        """Largest blob [bytes] one transfer carries."""
        return MAX_CHUNKS * self.chunk_size

    def chunk_count(self, length: int) -> int:
        """Number of chunks of a blob of ``length`` bytes."""
        return math.ceil(length / self.chunk_size)


CRTP_FRAMING = Framing(30)
TUNNEL_FRAMING = Framing(128)


@dataclass(frozen=True)
class Begin:
    """Announce a transfer: its slot, tag, length [bytes], CRC-32 and chunk size [bytes]."""

    slot: int
    tag: int
    length: int
    crc: int
    chunk_size: int


@dataclass(frozen=True)
class Data:
    """One chunk: bytes [seq · chunk_size, …) of the blob."""

    slot: int
    tag: int
    seq: int
    chunk: bytes


@dataclass(frozen=True)
class Query:
    """Ask the receiver for an ACK of this transfer."""

    slot: int
    tag: int


@dataclass(frozen=True)
class Ack:
    """The receiver's state of a transfer: status, first missing chunk and a bitmap after it."""

    slot: int
    tag: int
    status: Status
    next_missing: int
    bitmap: bytes = b""

    def received(self, count: int) -> np.ndarray:
        """Per chunk of a ``count``-chunk transfer: 1 received, 0 missing, −1 not reported."""
        state = np.full(count, -1, dtype=np.int8)
        state[: min(self.next_missing, count)] = 1
        bits = np.unpackbits(np.frombuffer(self.bitmap, dtype=np.uint8), bitorder="little")
        window = state[self.next_missing + 1 : self.next_missing + 1 + bits.size]
        window[:] = bits[: window.size]
        if self.next_missing < count:
            state[self.next_missing] = 0
        return state


Packet = Begin | Data | Query | Ack


def _check_fields(slot: int, tag: int, word: int = 0) -> None:
    if slot not in SLOTS or not 0 <= tag <= 255 or not 0 <= word <= 0xFFFF:
        raise ProtocolError(f"packet: slot {slot}, tag {tag} or u16 field {word} out of range")


def encode_packet(packet: Packet, framing: Framing) -> bytes:
    """The bytes of one packet (module docstring); raises :class:`ProtocolError` if it won't fit."""
    word = 0
    if isinstance(packet, Data):
        word = packet.seq
        body = bytes(packet.chunk)
        if not 1 <= len(body) <= framing.chunk_size:
            raise ProtocolError(
                f"data: chunk of {len(body)} bytes, expected 1 … {framing.chunk_size}"
            )
    elif isinstance(packet, Begin):
        if not (1 <= packet.length < 2**32 and 0 <= packet.crc < 2**32 and packet.chunk_size >= 1):
            raise ProtocolError(f"begin: fields out of range: {packet}")
        if math.ceil(packet.length / packet.chunk_size) > MAX_CHUNKS or packet.chunk_size > 0xFFFF:
            raise ProtocolError(f"begin: more than {MAX_CHUNKS} chunks: {packet}")
        body = _BEGIN.pack(packet.length, packet.crc, packet.chunk_size)
    elif isinstance(packet, Ack):
        word = packet.next_missing
        if packet.status not in Status._value2member_map_:
            raise ProtocolError(f"ack: unknown status {packet.status!r}")
        body = bytes([packet.status]) + bytes(packet.bitmap)
        if len(body) > framing.chunk_size:
            raise ProtocolError(f"ack: bitmap of {len(packet.bitmap)} bytes does not fit")
    elif isinstance(packet, Query):
        body = b""
    else:
        raise ProtocolError(f"packet: unknown type {type(packet).__name__}")
    kind = {Begin: Kind.BEGIN, Data: Kind.DATA, Query: Kind.QUERY, Ack: Kind.ACK}[type(packet)]
    _check_fields(packet.slot, packet.tag, word)
    first = PROTOCOL_VERSION << 4 | packet.slot << 3 | kind
    unchecked = _HEADER.pack(first, packet.tag, word) + body
    return unchecked + _CHECK.pack(binascii.crc_hqx(unchecked, 0xFFFF))


def decode_packet(raw: bytes, framing: Framing) -> Packet:
    """Parse one packet; anything malformed raises :class:`ProtocolError`, a packet whose check
    does not match its bytes :class:`ChecksumError` (a subclass)."""
    if not isinstance(raw, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"packet: expected bytes, got {type(raw).__name__}")
    raw = bytes(raw)
    if not HEADER_SIZE + CHECK_SIZE <= len(raw) <= framing.packet_size:
        raise ProtocolError(
            f"packet: {len(raw)} bytes, expected {HEADER_SIZE + CHECK_SIZE} … {framing.packet_size}"
        )
    (check,) = _CHECK.unpack_from(raw, len(raw) - CHECK_SIZE)
    raw = raw[:-CHECK_SIZE]
    if binascii.crc_hqx(raw, 0xFFFF) != check:
        raise ChecksumError(f"packet: check {check:#06x} does not match its {len(raw)} bytes")
    first, tag, word = _HEADER.unpack_from(raw)
    version, slot, kind = first >> 4, (first >> 3) & 1, first & 0b111
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f"packet: protocol version {version}, expected {PROTOCOL_VERSION}")
    body = raw[HEADER_SIZE:]
    if kind == Kind.DATA:
        if not body:
            raise ProtocolError("data: empty chunk")
        return Data(slot, tag, word, body)
    if kind == Kind.ACK:
        if not body or body[0] not in Status._value2member_map_:
            raise ProtocolError(f"ack: missing or unknown status {body[:1]!r}")
        return Ack(slot, tag, Status(body[0]), word, body[1:])
    if word != 0:
        raise ProtocolError(f"packet: kind {kind} with non-zero u16 field {word}")
    if kind == Kind.QUERY:
        if body:
            raise ProtocolError(f"query: {len(body)} unexpected bytes")
        return Query(slot, tag)
    if kind == Kind.BEGIN:
        if len(body) != _BEGIN.size:
            raise ProtocolError(f"begin: {len(body)} bytes of fields, expected {_BEGIN.size}")
        length, crc, chunk_size = _BEGIN.unpack(body)
        if length == 0 or chunk_size == 0 or math.ceil(length / chunk_size) > MAX_CHUNKS:
            raise ProtocolError(f"begin: length {length} with chunk size {chunk_size}")
        return Begin(slot, tag, length, crc, chunk_size)
    raise ProtocolError(f"packet: unknown kind {kind}")


class _Transfer:
    """One slot's reassembly buffer."""

    def __init__(self, begin: Begin) -> None:
        self.begin = begin
        self.count = math.ceil(begin.length / begin.chunk_size)
        self.buffer = bytearray(begin.length)
        self.have = bytearray(self.count)
        self.received = 0
        self.unacknowledged = 0
        self.status = Status.RECEIVING

    def chunk_length(self, seq: int) -> int:
        size = self.begin.chunk_size
        return min(size, self.begin.length - seq * size)

    def next_missing(self) -> int:
        index = self.have.find(0)
        return self.count if index < 0 else index


class ChunkReceiver:
    """The receiving side (drone, fake firmware): feed packets, send back what it returns.

    Parameters
    ----------
    framing
        The carrier's packet size.
    max_length
        Largest blob accepted [bytes]; a bigger BEGIN is refused.
    ack_every
        New chunks between two unprompted ACKs.

    Notes
    -----
    Corrupted packets (their check does not match) are counted in :attr:`corrupted`,
    malformed ones, and DATA that contradicts its transfer (sequence past the end, wrong
    chunk length), in :attr:`malformed`; both are dropped, so a corrupted chunk is resent.
    """

    def __init__(self, framing: Framing, max_length: int = 1 << 20, ack_every: int = 8) -> None:
        if max_length < 1 or ack_every < 1:
            raise InputError(f"max_length {max_length} and ack_every {ack_every} must be ≥ 1")
        self.framing = framing
        self.max_length = max_length
        self.ack_every = ack_every
        self.malformed = 0
        """Packets dropped as malformed."""
        self.corrupted = 0
        """Packets dropped because their check did not match."""
        self._slots: dict[int, _Transfer] = {}
        self._protected: int | None = None

    def protect(self, slot: int | None) -> None:
        """Refuse uploads into ``slot`` (the one flying), or into none with ``None``."""
        if slot is not None and slot not in SLOTS:
            raise InputError(f"slot: expected one of {SLOTS} or None, got {slot!r}")
        self._protected = slot

    def status(self, slot: int) -> Status | None:
        """The state of ``slot``'s transfer, ``None`` if there never was one."""
        transfer = self._slots.get(slot)
        return None if transfer is None else transfer.status

    def verified(self, slot: int) -> bytes | None:
        """The slot's bytes if complete and CRC-verified, else ``None``."""
        transfer = self._slots.get(slot)
        if transfer is None or transfer.status is not Status.VERIFIED:
            return None
        return bytes(transfer.buffer)

    def feed(self, raw: bytes) -> list[bytes]:
        """Take one packet from the sender; returns the ACK packets to send back (0 or 1)."""
        try:
            packet = decode_packet(raw, self.framing)
        except ChecksumError:
            self.corrupted += 1
            return []
        except ProtocolError:
            self.malformed += 1
            return []
        if isinstance(packet, Ack):
            self.malformed += 1
            return []
        if isinstance(packet, Begin):
            return [self._begin(packet)]
        transfer = self._slots.get(packet.slot)
        if transfer is None or transfer.begin.tag != packet.tag:
            return [self._encode(Ack(packet.slot, packet.tag, Status.UNKNOWN_TRANSFER, 0))]
        if isinstance(packet, Query) or transfer.status is not Status.RECEIVING:
            return [self._ack(transfer)]
        return self._data(transfer, packet)

    def _begin(self, begin: Begin) -> bytes:
        if (
            begin.slot == self._protected
            or begin.length > self.max_length
            or begin.chunk_size != self.framing.chunk_size
        ):
            return self._encode(Ack(begin.slot, begin.tag, Status.REFUSED, 0))
        transfer = self._slots.get(begin.slot)
        if transfer is None or transfer.begin != begin:
            transfer = self._slots[begin.slot] = _Transfer(begin)
        return self._ack(transfer)

    def _data(self, transfer: _Transfer, data: Data) -> list[bytes]:
        if data.seq >= transfer.count or len(data.chunk) != transfer.chunk_length(data.seq):
            self.malformed += 1
            return []
        if transfer.have[data.seq]:
            return [self._ack(transfer)]
        start = data.seq * transfer.begin.chunk_size
        transfer.buffer[start : start + len(data.chunk)] = data.chunk
        transfer.have[data.seq] = 1
        transfer.received += 1
        transfer.unacknowledged += 1
        if transfer.received == transfer.count:
            match = zlib.crc32(transfer.buffer) == transfer.begin.crc
            transfer.status = Status.VERIFIED if match else Status.CRC_MISMATCH
        if (
            transfer.status is not Status.RECEIVING
            or transfer.unacknowledged >= self.ack_every
            or data.seq == transfer.count - 1
        ):
            return [self._ack(transfer)]
        return []

    def _ack(self, transfer: _Transfer) -> bytes:
        transfer.unacknowledged = 0
        begin = transfer.begin
        first = transfer.next_missing()
        window = transfer.have[first + 1 : first + 1 + self.framing.bitmap_bits]
        bitmap = np.packbits(np.frombuffer(bytes(window), dtype=np.uint8), bitorder="little")
        return self._encode(Ack(begin.slot, begin.tag, transfer.status, first, bitmap.tobytes()))

    def _encode(self, packet: Packet) -> bytes:
        return encode_packet(packet, self.framing)
