"""Damaged flight logs (issue 14): only LogReadError, CRCs checked, nothing silently changed.

A damaged file either reads back exactly what was written (a flip the format cannot see,
e.g. in padding), or is refused with :class:`LogReadError`, or (a file without its closing
magic) recovers a prefix of what was written. Never another exception, never a changed value.
A hostile chunk (one that decompresses to far more than it should) is refused without being
decompressed whole.
"""

import functools
import random
import re
import struct
import tempfile
import time
import tracemalloc
from pathlib import Path

import lz4.frame
import pytest
import zstandard
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk

from logs import FlightLog, Topic, open_log
from logs.errors import LogReadError
from logs.mcap_sink import WriterOptions
from logs.reader import MAX_CHUNK_BYTES


@functools.cache
def small_log(compression: str) -> bytes:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "small.mcap"
        options = WriterOptions(chunk_size_bytes=700, compression=compression)
        with FlightLog.open(path, {"run": {"kind": "fuzz"}}, options) as log:
            for i in range(40):
                log.log_pose(Topic.POSE_DRONE, 10**18 + i, (1000.0 + i, 0.5, 1.0), (0, 0, 0, 1))
            log.attach("mission.toml", b"[mission]\nname = 'x'\n")
        return path.read_bytes()


def read(data: bytes) -> tuple[list, dict, list] | LogReadError:
    """What a reader sees in ``data``: poses, metadata, attachments; or its refusal."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "damaged.mcap"
        path.write_bytes(data)
        try:
            log = open_log(path)
            poses = [
                (m.log_time_ns, m.sequence, tuple(_xyz(m.message)))
                for m in log.messages(Topic.POSE_DRONE)
            ]
            return poses, log.metadata(), [(a.name, a.data) for a in log.attachments()]
        except LogReadError as error:
            return error


@functools.cache
def _truth(original: bytes):
    return read(original)


def _xyz(message):
    position = message.pose.position
    return position.x, position.y, position.z


def data_crc(data: bytes) -> int:
    """The DataEnd record's data-section CRC (0: the writer did not compute one)."""
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    return struct.unpack_from("<I", data, summary_start - 4)[0]


def records(data: bytes) -> list[tuple[int, int, int]]:
    """The top-level records of an intact file: (offset, opcode, end offset) each."""
    found = []
    position = 8  # after the magic
    while position < len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, position)
        found.append((position, opcode, position + 9 + length))
        position += 9 + length
    return found


def chunks(data: bytes) -> list[tuple[int, int]]:
    """The chunks of an intact file: (offset, end offset) each."""
    return [(start, end) for start, opcode, end in records(data) if opcode == 0x06]


def named_offset(error: LogReadError) -> int:
    """The byte offset a refusal names."""
    found = re.search(r"at offset (\d+)", str(error))
    assert found, f"no offset named in {error}"
    return int(found.group(1))


def check_damaged(original: bytes, damaged: bytes) -> str:
    """The outcome of reading ``damaged``: "same", "refused", "prefix", or "metadata" (a
    changed metadata record, which only the data-section CRC protects, when the writer
    wrote none); fails otherwise."""
    truth = _truth(original)
    seen = read(damaged)
    if isinstance(seen, LogReadError):
        return "refused"
    if seen == truth:
        return "same"
    poses, _metadata, attachments = seen
    if poses == truth[0] and attachments == truth[2] and data_crc(original) == 0:
        return "metadata"
    closed = len(damaged) > 16 and damaged.endswith(original[-8:])  # a magic at each end
    assert not closed, "a closed file was read with changed content"
    assert poses == truth[0][: len(poses)], "recovered poses are not a prefix"
    return "prefix"


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_an_intact_log_reads_back(compression):
    poses, metadata, attachments = read(small_log(compression))
    assert [p[2][0] for p in poses] == [1000.0 + i for i in range(40)]
    assert metadata["run"] == {"kind": "fuzz"}
    assert attachments == [("mission.toml", b"[mission]\nname = 'x'\n")]


def test_the_flip_that_once_changed_a_pose_is_refused_naming_the_offset():
    original = small_log("none")
    data = bytearray(original)
    at = original.index(struct.pack("<d", 1037.0))
    data[at + 7] ^= 0x01  # 1037.0 -> 518.5: the exponent's lowest bit
    error = read(bytes(data))
    assert isinstance(error, LogReadError)
    [chunk] = [start for start, end in chunks(original) if start <= at < end]
    assert named_offset(error) == chunk


def test_a_flip_in_the_metadata_is_refused():
    """Metadata records carry no CRC of their own; the data section's CRC covers them."""
    original = small_log("none")
    assert data_crc(original) != 0  # the writer computes it
    data = bytearray(original)
    at = original.index(b"fuzz")
    data[at] ^= 0x01  # "fuzz" -> "guzz": the run's kind in the metadata
    assert isinstance(read(bytes(data)), LogReadError)


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_flip_in_a_compressed_chunk_is_refused_naming_its_offset(compression):
    original = small_log(compression)
    for start, end in chunks(original):
        for at in (start + 60, (start + end) // 2, end - 2):  # past the chunk's header fields
            data = bytearray(original)
            data[at] ^= 0x10
            error = read(bytes(data))
            assert isinstance(error, LogReadError), (start, at)
            assert named_offset(error) == start, (start, at, error)


def hostile(original: bytes, compression: str, payload: bytes, stated_size: int) -> bytes:
    """``original`` with its first chunk replaced by one holding ``payload``, compressed."""
    if compression == "zstd":
        packed = zstandard.ZstdCompressor().compress(payload)
    else:
        packed = lz4.frame.compress(payload)
    builder = RecordBuilder()
    Chunk(
        compression=compression,
        data=packed,
        message_end_time=0,
        message_start_time=0,
        uncompressed_crc=0,
        uncompressed_size=stated_size,
    ).write(builder)
    start, end = chunks(original)[0]
    return original[:start] + builder.end() + original[end:]


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
@pytest.mark.parametrize("stated_size", [1000, 2 * MAX_CHUNK_BYTES, 2**63])
def test_a_decompression_bomb_is_refused_in_bounded_time_and_memory(compression, stated_size):
    """A chunk of zeros that decompresses to twice the largest chunk accepted, its size
    stated small, as it is, or absurd: refused (or, cut short, recovered up to it) without
    holding more than a fraction of it in memory."""
    bomb = 2 * MAX_CHUNK_BYTES
    original = small_log(compression)
    data = hostile(original, compression, bytes(bomb), stated_size)
    start = chunks(original)[0][0]
    for damaged in (data, data[:-100]):
        tracemalloc.start()
        began = time.perf_counter()
        try:
            seen = read(damaged)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert time.perf_counter() - began < 5.0
        assert peak < bomb / 8, f"{peak} bytes held"
        if damaged is data:
            assert isinstance(seen, LogReadError)
            assert named_offset(seen) == start
        else:
            assert seen[0] == []  # the bomb was the first chunk: nothing before it


@settings(max_examples=40)
@given(st.sampled_from(["none", "zstd", "lz4"]), st.data())
def test_a_bit_flip_anywhere_is_refused_or_harmless(compression, data):
    original = small_log(compression)
    at = data.draw(st.integers(0, len(original) * 8 - 1))
    damaged = bytearray(original)
    damaged[at // 8] ^= 1 << (at % 8)
    check_damaged(original, bytes(damaged))


@settings(max_examples=30)
@given(st.sampled_from(["none", "zstd"]), st.integers(8, 4000), st.binary(min_size=1, max_size=64))
def test_overwritten_bytes_are_refused_or_harmless(compression, at, junk):
    original = small_log(compression)
    at = min(at, len(original) - 1)
    damaged = original[:at] + junk + original[at + len(junk) :]
    check_damaged(original, damaged[: len(original)])


def mutate(original: bytes, kind: str, at: int, junk: bytes) -> bytes:
    """``original`` damaged once, at byte ``at``: one of the ways a file gets broken."""
    at = min(at, len(original) - 1)
    if kind == "flip":
        return original[:at] + bytes([original[at] ^ (1 << junk[0] % 8)]) + original[at + 1 :]
    if kind == "overwrite":
        return original[:at] + junk + original[at + len(junk) :]
    if kind == "insert":
        return original[:at] + junk + original[at:]
    if kind == "delete":
        return original[:at] + original[at + len(junk) :]
    if kind == "repeat":  # a stretch written twice
        return original[:at] + original[at : at + 8 * len(junk)] + original[at:]
    if kind == "cut":
        return original[:at]
    # "huge": a length, size or offset field (or anything else) set to an absurd value
    value = (2**64 - 1, 2**63, 2**32 + 7, 1 << (8 * len(junk) % 64))[junk[0] % 4]
    return original[:at] + value.to_bytes(8, "little") + original[at + 8 :]


@settings(max_examples=200)
@given(
    st.sampled_from(["none", "zstd", "lz4"]),
    st.sampled_from(["flip", "overwrite", "insert", "delete", "repeat", "cut", "huge"]),
    st.integers(0, 20_000),
    st.binary(min_size=1, max_size=40),
)
def test_any_single_mutation_is_refused_or_harmless(compression, kind, at, junk):
    original = small_log(compression)
    check_damaged(original, mutate(original, kind, at, junk))


@pytest.mark.slow
@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_every_single_bit_flip_of_a_small_log(compression, capsys):
    original = small_log(compression)
    outcomes = {"same": 0, "refused": 0, "prefix": 0, "metadata": 0}
    for at in range(len(original) * 8):
        damaged = bytearray(original)
        damaged[at // 8] ^= 1 << (at % 8)
        outcomes[check_damaged(original, bytes(damaged))] += 1
    rng = random.Random(14)
    for _ in range(2000):
        damaged = bytearray(original)
        start = rng.randrange(8, len(original))
        damaged[start : start + 16] = rng.randbytes(16)
        outcomes[check_damaged(original, bytes(damaged[: len(original)]))] += 1
    with capsys.disabled():
        crc = data_crc(original)
        print(f"\nlog fuzz ({compression}, {len(original)} B, data CRC {crc:#x}): {outcomes}")
    assert outcomes["refused"] > 0
