"""Reading flight logs back: decoded messages by topic, metadata and attachments.

Every file is first walked record by record from the start, and every CRC the format has is
checked: each chunk's (after decompression), each attachment's, the data section's and the
summary's. A finished file (summary and footer written by ``close``) must pass whole: any
damaged record, bad CRC or torn end is a :class:`~logs.errors.LogReadError` that names the
byte offset of the record; its messages are then read through the mcap library's seeking
reader and its index. A file whose writer died (SIGKILL, power cut) has no footer; it is
recovered from the same walk, up to the last record that is complete and sound on disk (a
torn or damaged record and everything after it are left out, a conservative form of what
``mcap recover`` does), and :attr:`FlightLogReader.lost_bytes` says how much of the file
that left unread. What was still in the writer's open chunk or queue is lost (see
:mod:`logs.writer`).

Whatever the bytes, the reader raises :class:`~logs.errors.LogReadError` (or ``OSError`` if
the file cannot be read), never the libraries' own exceptions.

Messages are decoded with mcap-protobuf-support's ``DecoderFactory`` from the schemas
embedded in the file, so a reader needs nothing but the file.
"""

import io
import logging
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zstandard
from google.protobuf.message import DecodeError
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_protobuf.decoder import DecoderFactory

from logs.errors import LogReadError

logger = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
_DAMAGED = (
    McapError,
    DecodeError,
    ValueError,  # UnicodeDecodeError among them
    struct.error,
    zstandard.ZstdError,
    RuntimeError,  # lz4
    KeyError,
    IndexError,
    TypeError,
    AttributeError,
    OverflowError,
    EOFError,
    MemoryError,
)
"""What the mcap, protobuf and compression libraries raise on damaged bytes."""
_RECORD_HEADER = struct.Struct("<BQ")
_CHUNK_OPCODE = 0x06
_FOOTER_CRC_AT = 1 + 8 + 8 + 8
"""Bytes of a footer record before its summary CRC: opcode, length, two offsets."""


@dataclass(frozen=True)
class LoggedMessage:
    """One decoded message.

    Attributes
    ----------
    topic : str
        Channel topic.
    schema_name : str
        Protobuf type, e.g. ``"foxglove.PoseInFrame"``.
    log_time_ns : int
        Station receipt time [ns since the Unix epoch].
    publish_time_ns : int
        Source time [ns since the Unix epoch].
    sequence : int
        Per-topic number given at the call; gaps are dropped messages.
    message : protobuf message
        The decoded message (a class made from the file's own schema).
    """

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    message: Any


@dataclass(frozen=True)
class LoggedAttachment:
    """One attachment: name, media type, times [ns] and bytes."""

    name: str
    media_type: str
    log_time_ns: int
    create_time_ns: int
    data: bytes


@dataclass
class _Recovered:
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[Message]
    metadata: list[Metadata]
    attachments: list[Attachment]


@dataclass
class _Walk:
    """What a walk over a file's records found, and where it stopped [bytes]."""

    found: _Recovered
    end: int
    finished: bool
    damage: str | None
    data_end: bool = False
    """A DataEnd record was passed: the writer was closing the file."""
    torn: bool = False
    """The walk stopped at the file's end or at a record that runs past it."""


def _record_bytes(data: bytes, position: int) -> tuple[int, bytes] | None:
    """The opcode and bytes of the whole record at ``position``, None if torn or absent."""
    if position + _RECORD_HEADER.size > len(data):
        return None
    opcode, length = _RECORD_HEADER.unpack_from(data, position)
    end = position + _RECORD_HEADER.size + length
    if opcode == 0 or end > len(data):
        return None
    return opcode, data[position:end]


def _parse(raw: bytes, data: bytes, position: int) -> list:
    """The records of one top-level record ``raw`` at ``position``, every CRC checked."""
    reader = StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True)
    records = reader.records
    try:
        record = next(records)
    except (StopIteration, EndOfFile) as exc:
        raise McapError("record shorter than its header says") from exc
    if isinstance(record, Chunk):
        return breakup_chunk(record, validate_crc=True)
    if isinstance(record, Attachment):  # its CRC (of the record after the header) ends it
        crc = int.from_bytes(raw[-4:], "little")
        if crc and crc != zlib.crc32(raw[_RECORD_HEADER.size : -4]):
            raise McapError(f"attachment {record.name!r}: CRC mismatch")
    crc = record.data_section_crc if isinstance(record, DataEnd) else 0
    if crc and crc != zlib.crc32(data[:position]):
        raise McapError("data section CRC mismatch")
    if isinstance(record, Footer) and record.summary_crc:
        start = record.summary_start or position
        if record.summary_crc != zlib.crc32(data[start : position + _FOOTER_CRC_AT]):
            raise McapError("summary CRC mismatch")
    return [record]


def _index_fault(seen: dict[int, tuple[type, str]], indexes: list) -> str | None:
    """Where the summary's indexes (CRC-checked) and the records found disagree, or None.

    The data section's record headers have no CRC of their own (the data-section CRC covers
    them only if the writer computed it); a damaged opcode would make a reader skip a chunk,
    an attachment or a metadata record, which this cross-check catches.
    """
    expected = {}
    for index in indexes:
        if isinstance(index, ChunkIndex):
            expected[index.chunk_start_offset] = (Chunk, "")
        elif isinstance(index, AttachmentIndex):
            expected[index.offset] = (Attachment, index.name)
        elif isinstance(index, MetadataIndex):
            expected[index.offset] = (Metadata, index.name)
    for offset in sorted(expected.keys() ^ seen.keys()):
        kind = (expected.get(offset) or seen[offset])[0].__name__
        return f"{kind} at offset {offset} is not where the summary's index says"
    for offset, entry in expected.items():
        if seen[offset] != entry:
            return f"record at offset {offset} does not match the summary's index"
    return None


def _walk(data: bytes, keep_messages: bool) -> _Walk:
    """Every whole, CRC-checked record of ``data`` from the start, up to the first fault."""
    found = _Recovered({}, {}, [], [], [])
    position = len(MAGIC)
    data_end = False
    seen: dict[int, tuple[type, str]] = {}
    indexes: list = []
    while True:
        record = _record_bytes(data, position)
        if record is None:
            fault = "no record" if position == len(data) else "a torn record"
            return _Walk(found, position, False, f"{fault} at offset {position}", data_end, True)
        opcode, raw = record
        try:
            records = _parse(raw, data, position)
        except _DAMAGED as exc:
            damage = f"record of opcode 0x{opcode:02x} at offset {position} is damaged: {exc}"
            return _Walk(found, position, False, damage, data_end)
        first = records[0] if records else None
        if opcode == _CHUNK_OPCODE:
            seen[position] = (Chunk, "")
        elif isinstance(first, Attachment | Metadata):
            seen[position] = (type(first), first.name)
        elif isinstance(first, ChunkIndex | AttachmentIndex | MetadataIndex):
            indexes.append(first)
        start, position = position, position + len(raw)
        for item in records:
            data_end |= isinstance(item, DataEnd)
            if isinstance(item, Schema):
                found.schemas[item.id] = item
            elif isinstance(item, Channel):
                found.channels[item.id] = item
            elif isinstance(item, Message) and keep_messages:
                found.messages.append(item)
            elif isinstance(item, Metadata):
                found.metadata.append(item)
            elif isinstance(item, Attachment):
                found.attachments.append(item)
            elif isinstance(item, Footer):
                if data[position:] != MAGIC:
                    trailing = f"{len(data) - position} bytes after the footer at {position}"
                    damage = f"expected the closing magic: {trailing}"
                    cut = MAGIC.startswith(data[position:])  # the writer died while closing
                    return _Walk(found, position, False, damage, data_end, cut)
                fault = _index_fault(seen, indexes)
                if fault is not None:
                    return _Walk(found, start, False, fault, data_end)
                return _Walk(found, len(data), True, None, data_end)


class FlightLogReader:
    """A flight log opened for reading; see :func:`open_log`.

    Attributes
    ----------
    path : Path
        The file.
    recovered : bool
        True if the file had no summary (its writer died) and was read by recovery.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        data = path.read_bytes()
        if data[: len(MAGIC)] != MAGIC:
            raise LogReadError(f"{path}: not an MCAP file (magic {data[: len(MAGIC)]!r})")
        closed = len(data) > 2 * len(MAGIC) and data.endswith(MAGIC)
        walk = _walk(data, keep_messages=not closed)
        if not walk.finished and (closed or (walk.data_end and not walk.torn)):
            raise LogReadError(f"{path}: corrupted: {walk.damage}")
        self._found = walk.found
        self._recovery: _Recovered | None = None
        self.lost_bytes = 0
        """Bytes at the end of an unfinished file that could not be read (0 if finished)."""
        if not walk.finished:
            self.lost_bytes = len(data) - walk.end
            logger.warning(
                "%s: unfinished log read up to offset %d; %d bytes after it lost (%s)",
                path,
                walk.end,
                self.lost_bytes,
                walk.damage,
            )
            self._recovery = walk.found
        self.recovered = self._recovery is not None

    def _channels(self) -> tuple[dict[int, Schema], dict[int, Channel]]:
        return self._found.schemas, self._found.channels

    def topics(self) -> dict[str, str]:
        """Every topic in the file and its schema name."""
        schemas, channels = self._channels()
        return {
            channel.topic: schemas[channel.schema_id].name if channel.schema_id in schemas else ""
            for channel in channels.values()
        }

    def messages(
        self, topics: str | Iterable[str] | None = None, *, log_time_order: bool = True
    ) -> Iterator[LoggedMessage]:
        """Decoded messages of ``topics`` (all if None).

        Parameters
        ----------
        topics : str or iterable of str, optional
            Topics to read; all if None.
        log_time_order : bool
            Sort by log time (stable, so file order among equal times; holds the selected
            messages in memory). If False, stream them in file order, which is log-time
            order unless callers gave receipt times out of order.

        Raises
        ------
        LogReadError
            If a message cannot be decoded with its channel's schema.
        """
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        found = self._file_order(wanted)
        if log_time_order:
            found = iter(sorted(found, key=lambda message: message.log_time_ns))
        yield from found

    def _file_order(self, wanted: set[str] | None) -> Iterator[LoggedMessage]:
        if self._recovery is not None:
            yield from self._recovered_messages(wanted)
            return
        with self.path.open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            # The library's own log-time ordering merges chunks in a Python heap and is
            # several times slower than decoding; we sort afterwards instead.
            try:
                for schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=None if wanted is None else sorted(wanted), log_time_order=False
                ):
                    yield _logged(schema, channel, message, decoded)
            except _DAMAGED as exc:
                raise LogReadError(f"{self.path}: {exc}") from exc

    def _recovered_messages(self, wanted: set[str] | None) -> Iterator[LoggedMessage]:
        recovery = self._recovery
        factory = DecoderFactory()
        decoders = {}
        for message in recovery.messages:
            channel = recovery.channels.get(message.channel_id)
            if channel is None:
                raise LogReadError(f"{self.path}: message on unknown channel {message.channel_id}")
            if wanted is not None and channel.topic not in wanted:
                continue
            schema = recovery.schemas.get(channel.schema_id)
            decoder = decoders.get(channel.id)
            if decoder is None:
                try:
                    decoder = factory.decoder_for(channel.message_encoding, schema)
                except _DAMAGED as exc:
                    raise LogReadError(f"{self.path}: {channel.topic}: {exc}") from exc
                if decoder is None:
                    raise LogReadError(f"{self.path}: {channel.topic}: no protobuf schema")
                decoders[channel.id] = decoder
            try:
                decoded = decoder(message.data)
            except _DAMAGED as exc:
                raise LogReadError(f"{self.path}: {channel.topic}: {exc}") from exc
            yield _logged(schema, channel, message, decoded)

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a later record of the same name wins)."""
        records = self._found.metadata
        return {record.name: dict(record.metadata) for record in records}

    def attachments(self) -> list[LoggedAttachment]:
        """Attachments in file order."""
        records = self._found.attachments
        return [
            LoggedAttachment(a.name, a.media_type, a.log_time, a.create_time, bytes(a.data))
            for a in records
        ]


def _logged(schema: Schema | None, channel: Channel, message: Message, decoded) -> LoggedMessage:
    return LoggedMessage(
        topic=channel.topic,
        schema_name=schema.name if schema is not None else "",
        log_time_ns=message.log_time,
        publish_time_ns=message.publish_time,
        sequence=message.sequence,
        message=decoded,
    )


def open_log(path: str | Path) -> FlightLogReader:
    """Open a flight log, finished or left behind by a crashed writer.

    Raises
    ------
    LogReadError
        If the file is not MCAP.
    OSError
        If it cannot be read.
    """
    return FlightLogReader(Path(path))
