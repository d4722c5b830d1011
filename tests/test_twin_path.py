"""Tests of the arc-length parametrized reference paths (groundstation.twin.path)."""

import numpy as np
import pytest

from groundstation.errors import ConfigError, ShapeError
from groundstation.twin.path import ClosedPath, paperclip


def test_paperclip_geometry():
    """Perimeter 2·1.4 + 2π·0.8 m, straights at x = ±0.8 m, curvature 0 or 1/0.8 1/m."""
    path = paperclip()
    assert path.length == pytest.approx(2.8 + 1.6 * np.pi)
    np.testing.assert_allclose(path.position(0.0), [0.8, -0.7])
    np.testing.assert_allclose(path.position(0.7), [0.8, 0.0])
    np.testing.assert_allclose(path.position(1.4 + 0.4 * np.pi), [0.0, 1.5], atol=1e-12)
    np.testing.assert_allclose(path.tangent(0.7), [0.0, 1.0])
    assert path.curvature(0.7) == 0.0
    assert path.curvature(2.0) == pytest.approx(1.25)
    np.testing.assert_allclose(path.position(path.length + 0.7), [0.8, 0.0], atol=1e-12)


def test_paperclip_is_unit_speed_and_continuous():
    """Finite differences of c(s) equal the tangent; the curve closes on itself."""
    path = paperclip(start_s=0.3)
    s = np.linspace(0, path.length, 2000, endpoint=False)
    h = 1e-6
    fd = (path.position(s + h) - path.position(s - h)) / (2 * h)
    np.testing.assert_allclose(fd, path.tangent(s), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(path.tangent(s), axis=1), 1.0)
    step = np.linalg.norm(np.diff(path.position(s), axis=0), axis=1)
    assert step.max() < 1.01 * path.length / 2000


def test_projection_signed_lateral_error():
    """A point 3 cm left of the travel direction has error +0.03 m, right −0.03 m."""
    path = paperclip()
    inside = path.project([0.77, 0.1])  # right straight goes +y, left of it is −x
    assert inside.s == pytest.approx(0.8)
    assert inside.lateral_error == pytest.approx(0.03)
    outside = path.project([0.83, 0.1, 0.2])
    assert outside.lateral_error == pytest.approx(-0.03)
    on_arc = path.project([0.0, 0.7 + 0.85])  # outside the top semicircle
    assert on_arc.lateral_error == pytest.approx(-0.05)
    assert on_arc.s == pytest.approx(1.4 + 0.4 * np.pi)
    assert on_arc.curvature == pytest.approx(1.25)


def test_projection_window_and_wrap():
    """Near s = 0 the window search wraps; the result is in [0, length)."""
    path = paperclip()
    proj = path.project([0.81, -0.71], s_guess=0.02)
    assert 0 <= proj.s < path.length
    assert min(proj.s, path.length - proj.s) < 0.02
    full = path.project([0.81, -0.71])
    assert proj.s == pytest.approx(full.s, abs=1e-9)


def test_spline_from_points_matches_circle():
    """A circle through 40 points: length 2πR, curvature 1/R, projection error = r − R."""
    R = 1.3
    phi = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    path = ClosedPath.from_points(np.column_stack([R * np.cos(phi), R * np.sin(phi)]))
    assert path.length == pytest.approx(2 * np.pi * R, rel=1e-5)
    s = np.linspace(0, path.length, 300, endpoint=False)
    np.testing.assert_allclose(path.curvature(s), 1 / R, rtol=3e-3)
    np.testing.assert_allclose(np.linalg.norm(path.position(s), axis=1), R, atol=1e-5)
    proj = path.project([0.0, 1.2])
    assert proj.lateral_error == pytest.approx(0.1, abs=1e-5)  # inside a CCW circle is left


def test_spline_from_points_unit_speed():
    """The spline path is parametrized by arc length: |dc/ds| = 1 to 1e-4."""
    pts = paperclip().position(np.arange(0, 7.8, 1 / 6))
    path = ClosedPath.from_points(pts)
    s = np.linspace(0, path.length, 500, endpoint=False)
    h = 1e-5
    speed = np.linalg.norm(path.position(s + h) - path.position(s - h), axis=1) / (2 * h)
    np.testing.assert_allclose(speed, 1.0, atol=1e-4)
    assert path.length == pytest.approx(paperclip().length, rel=2e-3)


def test_bad_inputs_raise_typed_errors():
    with pytest.raises(ShapeError):
        ClosedPath.from_points([[0, 0], [1, 0], [1, 1]])
    with pytest.raises(ConfigError):
        ClosedPath.from_points([[0, 0], [0, 0], [1, 0], [1, 1]])
    with pytest.raises(ConfigError):
        paperclip(half_width=-1)
    with pytest.raises(ShapeError):
        paperclip().project([1.0])
