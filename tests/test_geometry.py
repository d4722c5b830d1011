"""The numeric geometry of station and simulator: quaternions, angles, the rod."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from groundstation.errors import ConfigError, ModelDomainError, ShapeError
from groundstation.geometry import (
    hook_position,
    hook_positions,
    quaternion_from_matrix,
    quaternion_from_rotation_vector,
    quaternion_product,
    reorder_quaternion,
    rod_angles,
    rod_direction,
    rod_direction_from_quaternion,
    roll_pitch_yaw,
    rotation_matrix,
    rotation_vector_between,
    wrap_angle,
    yaw_angles,
    yaw_quaternion,
)

COMPONENT = st.floats(-1.0, 1.0)
QUATERNION = st.tuples(COMPONENT, COMPONENT, COMPONENT, COMPONENT).filter(
    lambda q: sum(v * v for v in q) > 0.01
)


def _unit(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q)


@settings(max_examples=50, deadline=None)
@given(QUATERNION, QUATERNION)
def test_the_product_composes_the_rotations_in_both_orders(a, b):
    a, b = _unit(a), _unit(b)
    product = quaternion_product(a, b, "xyzw")
    matrix = rotation_matrix(a, "xyzw") @ rotation_matrix(b, "xyzw")
    assert rotation_matrix(product, "xyzw") == pytest.approx(matrix, abs=1e-12)
    a_wxyz, b_wxyz = (reorder_quaternion(q, "xyzw", "wxyz") for q in (a, b))
    assert reorder_quaternion(quaternion_product(a_wxyz, b_wxyz, "wxyz"), "wxyz", "xyzw") == (
        pytest.approx(product, abs=0)
    )
    assert rotation_matrix(a_wxyz, "wxyz") == pytest.approx(rotation_matrix(a, "xyzw"), abs=0)


@settings(max_examples=50, deadline=None)
@given(QUATERNION)
def test_matrix_and_angles_invert_each_other(q):
    q = _unit(q)
    matrix = rotation_matrix(q, "xyzw")
    back = quaternion_from_matrix(matrix, "xyzw")
    assert rotation_matrix(back, "xyzw") == pytest.approx(matrix, abs=1e-12)
    assert reorder_quaternion(back, "xyzw", "wxyz") == pytest.approx(
        quaternion_from_matrix(matrix, "wxyz"), abs=0
    )
    roll, pitch, yaw = roll_pitch_yaw(q, "xyzw")
    assume(abs(pitch) < 1.5)  # at ±π/2 only roll − yaw (or roll + yaw) is defined
    c, s = np.cos, np.sin
    rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    assert rz @ ry @ rx == pytest.approx(matrix, abs=1e-9)
    assert float(yaw_angles(q, "xyzw")) == pytest.approx(yaw, abs=1e-15)
    assert yaw_angles(np.array([q, q]), "xyzw") == pytest.approx([yaw, yaw], abs=1e-15)


def test_a_yaw_quaternion_turns_about_z():
    q = yaw_quaternion(0.7, "wxyz")
    assert q.tolist() == [math.cos(0.35), 0.0, 0.0, math.sin(0.35)]
    assert roll_pitch_yaw(q, "wxyz") == pytest.approx([0.0, 0.0, 0.7], abs=1e-15)


@settings(max_examples=50, deadline=None)
@given(QUATERNION, st.tuples(COMPONENT, COMPONENT, COMPONENT))
def test_the_rotation_vector_between_two_attitudes_is_the_turn(earlier, turn):
    earlier = _unit(earlier)
    vector = 2.5 * np.array(turn)  # angles up to 2.5·√3 > π: the shorter way is taken
    later = quaternion_product(quaternion_from_rotation_vector(vector, "wxyz"), earlier, "wxyz")
    measured = rotation_vector_between(earlier, later, "wxyz")
    assert np.linalg.norm(measured) <= math.pi + 1e-12
    turned = quaternion_product(quaternion_from_rotation_vector(measured, "wxyz"), earlier, "wxyz")
    assert rotation_matrix(turned, "wxyz") == pytest.approx(
        rotation_matrix(later, "wxyz"), abs=1e-9
    )


def test_wrapping_a_float_gives_the_bits_of_the_array_form():
    rng = np.random.default_rng(3)
    angles = np.concatenate([rng.normal(0, 10, 1000), [math.pi, -math.pi, 3 * math.pi, 0.0]])
    wrapped = wrap_angle(angles)
    assert [wrap_angle(a) for a in angles.tolist()] == wrapped.tolist()
    assert np.all((-math.pi < wrapped) & (wrapped <= math.pi))
    assert wrap_angle(-math.pi) == math.pi
    assert isinstance(wrap_angle(1.0), float) and wrap_angle([1.0, 7.0]).shape == (2,)


@settings(max_examples=50, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-3.1, 3.1), st.floats(-3.1, 3.1))
def test_rod_angles_invert_the_rod_direction_and_its_quaternion(alpha, beta, spin):
    direction = rod_direction(alpha, beta)
    assert rod_angles(2.0 * direction) == pytest.approx([alpha, beta], abs=1e-9)
    # the rod's body z axis is −q; any spin about it is the same rod
    z_axis = -direction
    x_axis = np.cross([math.cos(spin), math.sin(spin), 0.3], z_axis)
    assume(np.linalg.norm(x_axis) > 0.1)
    x_axis /= np.linalg.norm(x_axis)
    frame = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
    for order in ("xyzw", "wxyz"):
        q = 3.0 * quaternion_from_matrix(frame, order)  # need not be normalized
        assert rod_direction_from_quaternion(q, order) == pytest.approx(direction, abs=1e-12)
    assert hook_position([1.0, 2.0, 3.0], (alpha, beta), 0.5) == pytest.approx(
        np.array([1.0, 2.0, 3.0]) + 0.5 * direction, abs=0
    )


def test_the_array_form_of_the_hook_is_the_hook_of_each_point():
    rng = np.random.default_rng(7)
    positions, angles = rng.uniform(-1, 1, (4, 5, 3)), rng.uniform(-1.5, 1.5, (4, 5, 2))
    hooks = hook_positions(positions, angles, 0.5)
    assert hooks.shape == (4, 5, 3)
    for index in np.ndindex(4, 5):
        assert hooks[index] == pytest.approx(
            hook_position(positions[index], angles[index], 0.5), abs=1e-15
        )


def test_what_has_no_rotation_or_direction_is_refused():
    with pytest.raises(ModelDomainError):
        rod_direction_from_quaternion([0, 0, 0, 0], "xyzw")
    with pytest.raises(ModelDomainError):
        rod_angles(np.zeros(3))
    with pytest.raises(ShapeError):
        rod_angles([0.0, math.nan, 1.0])
    with pytest.raises(ShapeError):
        rod_direction_from_quaternion([0, 0, 1], "xyzw")
    with pytest.raises(ConfigError):
        rotation_matrix([0, 0, 0, 1], "zyxw")
