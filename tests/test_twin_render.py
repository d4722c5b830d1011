"""Tests of the contact-sheet renderer and its PNG writer (twin.render)."""

import os
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest

from groundstation.errors import ConfigError
from groundstation.twin.render import write_png


def _read_png(data: bytes) -> np.ndarray:
    """Decode the 8-bit RGB, filter-0 PNGs that write_png makes."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, {}
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        chunks.setdefault(kind, b"")
        chunks[kind] += data[pos + 8 : pos + 8 + length]
        pos += 12 + length
    width, height = struct.unpack(">II", chunks[b"IHDR"][:8])
    raw = np.frombuffer(zlib.decompress(chunks[b"IDAT"]), dtype=np.uint8)
    rows = raw.reshape(height, 1 + 3 * width)
    assert np.all(rows[:, 0] == 0)
    return rows[:, 1:].reshape(height, width, 3)


def test_png_round_trip(tmp_path):
    image = np.random.default_rng(0).integers(0, 256, size=(7, 11, 3), dtype=np.uint8)
    write_png(tmp_path / "x.png", image)
    np.testing.assert_array_equal(_read_png((tmp_path / "x.png").read_bytes()), image)
    with pytest.raises(ConfigError):
        write_png(tmp_path / "y.png", np.zeros((4, 4), dtype=np.uint8))


def test_render_lap_off_screen(tmp_path):
    """Two snapshots of a short drive, rendered with EGL in a fresh process."""
    out = tmp_path / "lap.png"
    code = (
        "from groundstation.twin.render import render_lap\n"
        f"render_lap({str(out)!r}, frames=2, size=(60, 80), duration=0.5)\n"
    )
    env = dict(os.environ, MUJOCO_GL="egl")
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    if result.returncode != 0 and ("EGL" in result.stderr or "OpenGL" in result.stderr):
        pytest.skip(f"no off-screen OpenGL here: {result.stderr.strip().splitlines()[-1]}")
    assert result.returncode == 0, result.stderr
    image = _read_png(out.read_bytes())
    assert image.shape == (60, 160, 3)
    assert image.std() > 5  # a picture, not a blank
