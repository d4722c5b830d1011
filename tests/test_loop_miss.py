"""The miss at the planned grasp: interpolated between exposures, in the loop's frame."""

import numpy as np
import pytest

from groundstation.mission.miss import LoopMiss, MissRecorder


def yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_the_offset_is_interpolated_at_the_instant_and_turned_into_the_loop_frame():
    recorder = MissRecorder(span_s=0.5)
    turn = yaw(np.pi / 2)  # the payload's body x (through the loop) is world y
    ring = np.array([1.0, 2.0, 0.3])
    for t in np.arange(0.0, 1.0, 1 / 120):
        cup = ring + np.array([0.01, -0.2 + 0.4 * t, 0.004])  # crosses the loop along world y
        recorder.add(float(t), cup, ring, turn)
    miss = recorder.at(0.5)
    assert isinstance(miss, LoopMiss)
    assert miss.along == pytest.approx(0.0, abs=1e-9)  # world y at t = 0.5
    assert miss.across == pytest.approx(-0.01)  # body y is world −x
    assert miss.up == pytest.approx(0.004)
    assert miss.distance == pytest.approx(np.hypot(0.01, 0.004))


def test_an_instant_outside_the_frames_kept_has_no_miss():
    recorder = MissRecorder(span_s=0.2)
    for t in np.arange(0.0, 1.0, 0.01):
        recorder.add(float(t), np.zeros(3), np.zeros(3), np.eye(3))
    assert recorder.at(0.5) is None  # older than the span
    assert recorder.at(1.5) is None  # not exposed yet
    assert recorder.at(0.95) is not None
    recorder.add(0.5, np.ones(3), np.zeros(3), np.eye(3))  # out of order: ignored
    assert recorder.at(0.95).distance == 0.0
