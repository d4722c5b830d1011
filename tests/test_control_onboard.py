"""The onboard law and the rod angles from the rod's own pose."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from test_control_cases import feasible_plan, make_bundle

from drivers.protocol.bundle import decode_bundle, encode_bundle
from groundstation.bundling import bundle_tracking_source
from groundstation.control.lqr import Linearization, solve_lqr
from groundstation.control.onboard import (
    OnboardController,
    TrackingSource,
    control_law,
    saturate,
    tracking_error,
)
from groundstation.control.reference import ControlError, reference_from_plan
from groundstation.errors import ShapeError
from groundstation.geometry import rod_angles, rod_direction_from_quaternion, wrap_angle
from groundstation.model.dynamics import HookedQuadrotor, rod_direction
from groundstation.model.params import ActuatorLimits

LIMITS = ActuatorLimits()
angles = st.floats(-1e4, 1e4, allow_nan=False)


def model_direction(alpha: float, beta: float) -> np.ndarray:
    """q(α, β) of eq. (2b) from the model's own CasADi expression."""
    return np.asarray(rod_direction(alpha, beta), dtype=float).ravel()


@given(angles)
def test_wrap_angle_lands_in_half_open_interval(angle):
    wrapped = float(wrap_angle(angle))
    assert -np.pi < wrapped <= np.pi
    turns = (angle - wrapped) / (2 * np.pi)
    assert abs(turns - round(turns)) < 1e-9


def test_wrap_angle_edges():
    assert wrap_angle(np.pi) == pytest.approx(np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)


def test_yaw_error_is_wrapped_across_pi():
    xi, xi_ref = np.zeros(16), np.zeros(16)
    xi[8], xi_ref[8] = np.pi - 0.01, -np.pi + 0.01
    assert tracking_error(xi, xi_ref)[8] == pytest.approx(-0.02)
    gain = np.zeros((4, 16))
    gain[3, 8] = 0.5
    u_ref = np.array([6.0, 0.0, 0.0, 0.0])
    u = control_law(xi, xi_ref, u_ref, gain, LIMITS)
    assert u[3] == pytest.approx(0.01)  # − 0.5 · (−0.02), not − 0.5 · (2π − 0.02)
    xi[8], xi_ref[8] = -np.pi + 0.01, np.pi - 0.01
    assert control_law(xi, xi_ref, u_ref, gain, LIMITS)[3] == pytest.approx(-0.01)


def test_control_law_is_feedforward_minus_feedback():
    rng = np.random.default_rng(3)
    xi, xi_ref = rng.normal(size=16) * 0.01, rng.normal(size=16) * 0.01
    gain = rng.normal(size=(4, 16)) * 0.1
    u_ref = np.array([6.0, 0.01, -0.01, 0.002])
    expected = u_ref - gain @ (xi - xi_ref)
    assert np.allclose(control_law(xi, xi_ref, u_ref, gain, LIMITS), expected, atol=1e-15)


def test_saturation():
    limits = ActuatorLimits(thrust_min=0.0, thrust_max=8.0, torque_max=(0.1, 0.2, 0.3))
    assert np.array_equal(saturate([9.0, 0.5, -0.5, 0.05], limits), [8.0, 0.1, -0.2, 0.05])
    assert np.array_equal(saturate([-1.0, 0.05, 0.05, 0.05], limits), [0.0, 0.0, 0.0, 0.0])
    assert np.array_equal(saturate([0.0, 0.05, 0.05, 0.05], limits), [0.0, 0.0, 0.0, 0.0])
    floor = ActuatorLimits(thrust_min=0.5)
    assert np.array_equal(saturate([-1.0, 0.05, 0, 0], floor), [0.5, 0.05, 0, 0])
    with pytest.raises(ShapeError):
        saturate([1.0, 0.0, 0.0], limits)


@given(st.floats(-1.4, 1.4), st.floats(-np.pi + 1e-6, np.pi))
def test_rod_angles_invert_eq_2b(alpha, beta):
    assert np.allclose(rod_angles(model_direction(alpha, beta)), [alpha, beta], atol=1e-9)
    # any length
    assert np.allclose(rod_angles(3.0 * model_direction(alpha, beta)), [alpha, beta], atol=1e-9)


@given(st.floats(-1.4, 1.4), st.floats(-3.1, 3.1), st.floats(-np.pi, np.pi))
def test_rod_angles_from_the_rods_quaternion(alpha, beta, spin):
    """The rod frame R_y(β) R_x(α) R_z(spin): spinning about its own axis changes nothing."""
    rotation = Rotation.from_euler("YXZ", [beta, alpha, spin])
    xyzw = rotation.as_quat()
    wxyz = np.roll(xyzw, 1)
    for quaternion, order in ((xyzw, "xyzw"), (wxyz, "wxyz"), (2.0 * xyzw, "xyzw")):
        direction = rod_direction_from_quaternion(quaternion, order)
        assert np.allclose(direction, model_direction(alpha, beta), atol=1e-9)
        assert np.allclose(rod_angles(direction), [alpha, beta], atol=1e-7)


@pytest.fixture(scope="module")
def flight():
    model = HookedQuadrotor()
    plan = feasible_plan(model)
    reference = reference_from_plan(
        model, plan.times, plan.hook_states, plan.inputs, plan.load_masses
    )
    return reference, solve_lqr(reference, Linearization(model))


def test_controller_from_schedule_and_from_bundle_agree(flight):
    """The same law reads a bundle (compressed, quantized, CRC'd) or the schedule directly."""
    reference, solution = flight
    schedule = solution.schedule
    bundle = make_bundle(reference, schedule)
    uploaded = decode_bundle(encode_bundle(bundle))
    on_station = OnboardController(TrackingSource.from_schedule(reference, schedule), LIMITS)
    on_drone = OnboardController(bundle_tracking_source(uploaded), LIMITS)
    assert on_drone.period == pytest.approx(0.002)
    rng = np.random.default_rng(0)
    worst = 0.0
    for t in np.linspace(0.0, reference.end_time, 97):
        xi = reference.state(t) + rng.normal(size=16) * 0.01
        worst = max(worst, np.abs(on_station.command(t, xi) - on_drone.command(t, xi)).max())
    print(f"\nbundle {len(encode_bundle(bundle))} B; |u_bundle − u_schedule| ≤ {worst:.1e}")
    assert worst < 5e-3
    # exactly on the reference the law gives the feed-forward
    assert np.allclose(on_station.command(1.0, reference.state(1.0)), reference.input(1.0))


def test_custom_callables_are_a_source():
    gain = np.zeros((4, 16))
    gain[0, 2] = 2.0
    source = TrackingSource(lambda t: (np.zeros(16), np.array([6.0, 0, 0, 0])), lambda t: gain)
    controller = OnboardController(source, LIMITS, rate_hz=250.0)
    xi = np.zeros(16)
    xi[2] = 0.1
    assert np.allclose(controller.command(0.0, xi), [5.8, 0, 0, 0])
    assert controller.period == pytest.approx(0.004)
    with pytest.raises(ControlError):
        OnboardController(source, LIMITS, rate_hz=0.0)
