"""A writer killed with SIGKILL leaves a file the reader opens up to the last finished chunk.

Also the same salvage as a property: a finished file cut at any byte opens (or is refused as
not MCAP) and yields a prefix of the messages, never an exception from deep inside mcap; and
what a cut file lost is reported, by the reader and by ``groundstation review``.
"""

import functools
import io
import os
import signal
import struct
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from groundstation.cli import main
from logs import FlightLog, LogReadError, Topic, WriterOptions, open_log
from logs.reader import MAGIC

CHILD = textwrap.dedent(
    """
    import sys, time
    from logs import FlightLog, Topic, WriterOptions

    options = WriterOptions(chunk_size_bytes=2048, flush_interval_s=0.05)
    log = FlightLog.open(sys.argv[1], {"run": {"kind": "crash test"}}, options)
    log.attach("mission.toml", b"fileversion = 1\\n", "application/toml")
    n = 0

    def burst(count):
        global n
        for _ in range(count):
            n += 1
            log.log_pose(Topic.POSE_DRONE, 10**18 + n, (n, 0.0, 1.0), (0, 0, 0, 1))

    burst(500)
    time.sleep(0.5)  # the writer thread drains the queue and flushes its chunk
    print(n, flush=True)
    while True:  # keep a chunk open and the queue busy until killed
        burst(20)
        time.sleep(0.001)
    """
)


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX signals")
def test_sigkilled_writer_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        flushed = int(child.stdout.readline())
        time.sleep(0.3)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    data = path.read_bytes()
    assert not data.endswith(MAGIC), "the writer never finished the file"

    log = open_log(path)
    poses = list(log.messages(Topic.POSE_DRONE))
    print(
        f"\nkilled writer: {flushed} messages known flushed, {len(poses)} recovered, "
        f"file {len(data)} bytes"
    )
    assert log.recovered
    assert len(poses) >= flushed
    assert [m.publish_time_ns - 10**18 for m in poses] == list(range(1, len(poses) + 1))
    assert [m.sequence for m in poses] == list(range(1, len(poses) + 1))
    assert [m.message.pose.position.x for m in poses] == [
        float(i) for i in range(1, len(poses) + 1)
    ]
    assert log.metadata()["run"] == {"kind": "crash test"}
    assert [a.name for a in log.attachments()] == ["mission.toml"]


@functools.cache
def finished_file() -> tuple[bytes, tuple[int, ...]]:
    """A finished small log with many chunks, and its drone poses' publish times."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "small.mcap"
        options = WriterOptions(chunk_size_bytes=512)
        with FlightLog.open(path, {"run": {"kind": "cut"}}, options) as log:
            for i in range(300):
                log.log_pose(Topic.POSE_DRONE, 10**18 + i, (i, 0.0, 1.0), (0, 0, 0, 1))
        data = path.read_bytes()
    return data, tuple(10**18 + i for i in range(300))


def read_cut(data: bytes) -> tuple[bool, list[int]]:
    """Open ``data`` as a file: whether it was recovered, and its drone poses' publish times."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "cut.mcap"
        path.write_bytes(data)
        log = open_log(path)
        return log.recovered, [m.publish_time_ns for m in log.messages(Topic.POSE_DRONE)]


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_a_cut_file_yields_a_prefix_of_its_messages(data):
    full, times = finished_file()
    cuts = sorted(data.draw(st.integers(0, len(full))) for _ in range(2))
    counts = []
    for end in cuts:
        if end < len(MAGIC):
            with pytest.raises(LogReadError):
                read_cut(full[:end])
            counts.append(0)
            continue
        recovered, got = read_cut(full[:end])
        assert tuple(got) == times[: len(got)]
        assert recovered == (end < len(full))
        counts.append(len(got))
    assert counts[0] <= counts[1]


def test_a_file_cut_after_its_data_section_loses_nothing():
    full, times = finished_file()
    # The footer (29 bytes, then the magic) starts with the summary's offset.
    summary_start = struct.unpack_from("<Q", full, len(full) - len(MAGIC) - 20)[0]
    recovered, got = read_cut(full[:summary_start])
    assert recovered
    assert tuple(got) == times
    recovered, got = read_cut(full)
    assert not recovered
    assert tuple(got) == times


def test_a_log_left_open_is_finished_at_interpreter_exit(tmp_path):
    path = tmp_path / "forgotten.mcap"
    code = (
        "import sys; from logs import FlightLog, Topic; "
        "log = FlightLog.open(sys.argv[1]); "
        "[log.log_pose(Topic.POSE_DRONE, 10**18 + i, (i, 0, 1), (0, 0, 0, 1)) for i in range(100)]"
    )
    subprocess.run([sys.executable, "-c", code, str(path)], check=True, timeout=60)
    log = open_log(path)
    assert not log.recovered
    assert len(list(log.messages(Topic.POSE_DRONE))) == 100


@pytest.mark.skipif(not hasattr(signal, "SIGXFSZ"), reason="needs POSIX file size limits")
def test_a_full_disk_is_reported_at_close_not_hidden(tmp_path):
    """The file may not grow past 64 KiB (RLIMIT_FSIZE): writes fail in the writer thread."""
    code = textwrap.dedent(
        """
        import resource, signal, sys, time
        from logs import FlightLog, LogWriteError, Topic, WriterOptions

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (65536, 65536))
        log = FlightLog.open(sys.argv[1], options=WriterOptions(chunk_size_bytes=1024))
        for i in range(20000):
            log.log_pose(Topic.POSE_DRONE, 10**18 + i, (i, 0.0, 1.0), (0, 0, 0, 1))
            if i % 1000 == 0:
                time.sleep(0.01)
        for _ in range(1000):  # give the writer thread up to 10 s to reach the limit
            if log.error is not None:
                break
            time.sleep(0.01)
        assert isinstance(log.error, OSError), log.error
        try:
            log.close()
        except LogWriteError as exc:
            print("LogWriteError", type(exc.__cause__).__name__, exc.__cause__.errno)
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "full.mcap")],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert done.stdout.split()[:2] == ["LogWriteError", "OSError"]
    assert "Traceback" not in done.stderr
    recovered = open_log(tmp_path / "full.mcap")
    assert recovered.recovered
    assert list(recovered.messages(Topic.POSE_DRONE))  # what fit is still readable


def test_a_file_cut_in_its_closing_magic_is_a_cut_file_not_a_corrupted_one():
    """Found by the cut-file property above: the writer died after the footer, before or
    inside the closing magic; every message is there."""
    full, times = finished_file()
    for end in range(len(full) - len(MAGIC), len(full)):
        recovered, got = read_cut(full[:end])
        assert recovered and tuple(got) == times, end


def streamed_messages(data: bytes) -> int:
    """How many messages the mcap library's streaming reader yields from ``data`` before it
    runs out of bytes: those of the chunks that are whole."""
    count = 0
    try:
        for record in StreamReader(io.BytesIO(data)).records:
            count += isinstance(record, Message)
    except EndOfFile:
        pass
    return count


def test_a_cut_file_is_read_to_its_last_intact_message_and_the_loss_reported(tmp_path):
    full, times = finished_file()
    chunk_indexes = make_reader(io.BytesIO(full)).get_summary().chunk_indexes
    assert len(chunk_indexes) > 10
    for index in chunk_indexes[2::4]:
        start = index.chunk_start_offset
        cut = start + index.chunk_length // 2  # inside this chunk's records
        path = tmp_path / "cut.mcap"
        path.write_bytes(full[:cut])
        log = open_log(path)
        poses = list(log.messages(Topic.POSE_DRONE))
        assert log.recovered
        assert 1 < len(poses) == streamed_messages(full[:cut])
        assert tuple(m.publish_time_ns for m in poses) == times[: len(poses)]
        assert log.lost_bytes == cut - start
        span_s = (poses[-1].log_time_ns - poses[0].log_time_ns) / 1e9
        assert log.loss_report() == (
            f"log cut short at byte {cut}: {len(poses)} messages recovered, the last at "
            f"t = {span_s:.3f} s after the first; the {cut - start} bytes from byte {start} on "
            f"are unreadable (a torn record at offset {start})"
        )
    path.write_bytes(full)
    assert open_log(path).loss_report() is None


def test_review_of_a_cut_file_opens_what_survived_and_says_what_was_lost(tmp_path, capsys):
    full, _times = finished_file()
    cut = len(full) * 2 // 3
    path = tmp_path / "cut.mcap"
    path.write_bytes(full[:cut])
    report = open_log(path).loss_report()
    assert report.startswith(f"log cut short at byte {cut}: ")
    assert main(["review", str(path), "--save", str(tmp_path / "cut.rrd")]) == 0
    out, err = capsys.readouterr()
    assert f"warning: {path}: {report}" in err
    assert "recording written" in out
    assert (tmp_path / "cut.rrd").stat().st_size > 1000

    path.write_bytes(full)
    assert main(["review", str(path), "--save", str(tmp_path / "full.rrd")]) == 0
    assert "cut short" not in capsys.readouterr().err
