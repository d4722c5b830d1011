"""Reading flight logs back: decoded messages by topic, metadata and attachments.

A finished file (summary and footer written by ``close``) is read through the mcap library's
seeking reader and its index. A file whose writer died (SIGKILL, power cut) has no summary;
it is recovered by walking its records from the start up to the last one that is complete
on disk: every chunk up to there is decompressed and checked against its CRC, and a torn
record at the end is left out whole (a conservative form of what ``mcap recover`` does).
What was still in the writer's open chunk or queue is lost (see :mod:`logs.writer`).

Messages are decoded with mcap-protobuf-support's ``DecoderFactory`` from the schemas
embedded in the file, so a reader needs nothing but the file.
"""

import io
import logging
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zstandard
from google.protobuf.message import DecodeError
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from logs.errors import LogReadError

logger = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
_DAMAGED = (McapError, ValueError, struct.error, zstandard.ZstdError, RuntimeError)
"""What reading a damaged record raises (lz4 raises RuntimeError)."""
_RECORD_HEADER = struct.Struct("<BQ")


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


def _complete_prefix(data: bytes) -> int:
    """Length of the longest prefix of ``data`` made of magic plus whole records [bytes]."""
    position = len(MAGIC)
    while position + _RECORD_HEADER.size <= len(data):
        opcode, length = _RECORD_HEADER.unpack_from(data, position)
        end = position + _RECORD_HEADER.size + length
        if opcode == 0 or end > len(data):
            break
        position = end
    return position


def _recover(path: Path) -> _Recovered:
    """Read every whole, CRC-checked record of an unfinished file."""
    data = path.read_bytes()
    found = _Recovered({}, {}, [], [], [])
    reader = StreamReader(io.BytesIO(data[: _complete_prefix(data)]), validate_crcs=True)
    records = reader.records
    while True:
        try:
            record = next(records)
        except (StopIteration, EndOfFile):
            break
        except _DAMAGED as exc:
            logger.warning("%s: damaged record after the readable part: %s", path, exc)
            break
        if isinstance(record, Schema):
            found.schemas[record.id] = record
        elif isinstance(record, Channel):
            found.channels[record.id] = record
        elif isinstance(record, Message):
            found.messages.append(record)
        elif isinstance(record, Metadata):
            found.metadata.append(record)
        elif isinstance(record, Attachment):
            found.attachments.append(record)
    return found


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
        with path.open("rb") as stream:
            head = stream.read(len(MAGIC))
            if head != MAGIC:
                raise LogReadError(f"{path}: not an MCAP file (magic {head!r})")
            stream.seek(-len(MAGIC), io.SEEK_END)
            finished = stream.read(len(MAGIC)) == MAGIC and path.stat().st_size > 2 * len(MAGIC)
        self._recovery: _Recovered | None = None
        if finished:
            try:
                with path.open("rb") as stream:
                    finished = make_reader(stream).get_summary() is not None
            except _DAMAGED:
                finished = False
        if not finished:
            self._recovery = _recover(path)
        self.recovered = self._recovery is not None

    def _channels(self) -> tuple[dict[int, Schema], dict[int, Channel]]:
        if self._recovery is not None:
            return self._recovery.schemas, self._recovery.channels
        with self.path.open("rb") as stream:
            summary = make_reader(stream).get_summary()
        return summary.schemas, summary.channels

    def topics(self) -> dict[str, str]:
        """Every topic in the file and its schema name."""
        schemas, channels = self._channels()
        return {
            channel.topic: schemas[channel.schema_id].name if channel.schema_id else ""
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
            except (McapError, DecodeError) as exc:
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
                except McapError as exc:
                    raise LogReadError(f"{self.path}: {channel.topic}: {exc}") from exc
                if decoder is None:
                    raise LogReadError(f"{self.path}: {channel.topic}: no protobuf schema")
                decoders[channel.id] = decoder
            try:
                decoded = decoder(message.data)
            except DecodeError as exc:
                raise LogReadError(f"{self.path}: {channel.topic}: {exc}") from exc
            yield _logged(schema, channel, message, decoded)

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a later record of the same name wins)."""
        if self._recovery is not None:
            records = self._recovery.metadata
        else:
            with self.path.open("rb") as stream:
                records = list(make_reader(stream).iter_metadata())
        return {record.name: dict(record.metadata) for record in records}

    def attachments(self) -> list[LoggedAttachment]:
        """Attachments in file order."""
        if self._recovery is not None:
            records = self._recovery.attachments
        else:
            with self.path.open("rb") as stream:
                records = list(make_reader(stream).iter_attachments())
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
