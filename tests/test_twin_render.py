"""Tests of the contact-sheet renderer and its PNG writer (twin.render)."""

import os
import subprocess
import sys

import matplotlib.image
import pytest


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
    image = matplotlib.image.imread(out)[..., :3]
    assert image.shape == (60, 160, 3)
    assert image.std() > 5 / 255  # a picture, not a blank
