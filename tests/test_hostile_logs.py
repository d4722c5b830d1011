"""Damaged flight logs (issue 14): only LogReadError, CRCs checked, nothing silently changed.

A damaged file either reads back exactly what was written (a flip the format cannot see,
e.g. in padding), or is refused with :class:`LogReadError`, or (a file without its closing
magic) recovers a prefix of what was written. Never another exception, never a changed value.
"""

import functools
import random
import struct
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from logs import FlightLog, Topic, open_log
from logs.errors import LogReadError
from logs.mcap_sink import WriterOptions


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
    assert not damaged.endswith(original[-8:]), "a closed file was read with changed content"
    assert poses == truth[0][: len(poses)], "recovered poses are not a prefix"
    return "prefix"


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_an_intact_log_reads_back(compression):
    poses, metadata, attachments = read(small_log(compression))
    assert [p[2][0] for p in poses] == [1000.0 + i for i in range(40)]
    assert metadata["run"] == {"kind": "fuzz"}
    assert attachments == [("mission.toml", b"[mission]\nname = 'x'\n")]


def test_the_flip_that_once_changed_a_pose_is_refused_naming_the_offset():
    data = bytearray(small_log("none"))
    at = bytes(data).index(struct.pack("<d", 1037.0))
    data[at + 7] ^= 0x01  # 1037.0 -> 518.5: the exponent's lowest bit
    error = read(bytes(data))
    assert isinstance(error, LogReadError)
    assert "offset" in str(error)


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
