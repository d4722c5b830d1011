"""The onboard core's mixer (``hg_mix``, ``firmware/src/hg_law.c``) against its rule.

The rule, kept here in float64 as the oracle (:func:`prioritized`): the rotor thrusts
f = A⁻¹ u if every rotor is in [0, f_max] (the total thrust clamped to [0, 4 f_max] first);
else the yaw torque is given up first, then roll and pitch, the total thrust kept. The core
computes in float32, so "agree" means within a few float32 ulps of the largest term of its
sums, away from the boundaries between the rule's cases, where the rule jumps (a tilt that
fits exactly keeps some yaw, one a hair too large keeps none) and float32 rounding may land
on either side; there only the properties every answer has are checked.
"""

import ctypes

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_sim_firmware import feed, hovering_firmware

from drivers.errors import InputError
from groundstation.errors import ShapeError
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.model.rotors import RotorLimits, allocation_matrix
from sim_bridge.firmware import Mode
from sim_bridge.onboard_core import NOT_FINITE, CoreMixer, core

MODEL = HookedQuadrotor()
ALLOCATION = allocation_matrix(MODEL.params.quadrotor)
INVERSE = np.linalg.inv(ALLOCATION)
F_MAX = RotorLimits().thrust_max
EPS32 = float(np.finfo(np.float32).eps)
ULPS = 16
FITS, YAW_GIVES_WAY, TILT_GIVES_WAY = "fits", "yaw gives way", "tilt gives way"
MANY = settings(max_examples=500, deadline=None)


def _largest_scale(base: np.ndarray, direction: np.ndarray, high: float) -> float:
    """Largest s in [0, 1] with 0 ≤ base + s·direction ≤ high on every rotor (base inside)."""
    scale = 1.0
    for f0, d in zip(base, direction, strict=True):
        if d > 0 and f0 + d > high:
            scale = min(scale, (high - f0) / d)
        elif d < 0 and f0 + d < 0:
            scale = min(scale, -f0 / d)
    return max(scale, 0.0)


def prioritized(u, inverse: np.ndarray, f_max: float) -> tuple[np.ndarray, str, float]:
    """The oracle: the rotor thrusts of the rule (module docstring), which of its cases gave
    them, and how far [N] the rotor thrusts that decide the case are from a bound."""
    u = np.array(u, dtype=float)
    u[0] = min(max(u[0], 0.0), 4 * f_max)
    wanted = inverse @ u
    thrust_only = inverse @ np.array([u[0], 0.0, 0.0, 0.0])
    tilt = inverse @ np.array([0.0, u[1], u[2], 0.0])
    deciding = np.concatenate([wanted, thrust_only + tilt])
    margin = float(np.min(np.minimum(np.abs(deciding), np.abs(deciding - f_max))))
    if np.all((wanted >= 0.0) & (wanted <= f_max)):
        return wanted, FITS, margin
    s_tilt = _largest_scale(thrust_only, tilt, f_max)
    base = thrust_only + s_tilt * tilt
    yaw = inverse @ np.array([0.0, 0.0, 0.0, u[3]])
    s_yaw = _largest_scale(base, yaw, f_max) if s_tilt == 1.0 else 0.0
    case = YAW_GIVES_WAY if s_tilt == 1.0 else TILT_GIVES_WAY
    return np.clip(base + s_yaw * yaw, 0.0, f_max), case, margin


def tolerance(u, inverse: np.ndarray, f_max: float) -> float:
    """ULPS float32 ulps of the largest rotor term of A⁻¹ u or of f_max [N]."""
    clamped = np.array(u, dtype=float)
    clamped[0] = min(max(clamped[0], 0.0), 4 * f_max)
    return ULPS * EPS32 * max(f_max, float(np.max(np.abs(inverse) @ np.abs(clamped))))


def single(values) -> np.ndarray:
    """``values`` rounded to float32, as the core gets them."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def check_properties(rotors: np.ndarray, u: np.ndarray, tol: float) -> None:
    """What every answer has: each rotor in range; and where the rotors can give the total
    thrust without torques, that thrust, each torque never grown or turned round."""
    assert np.all(rotors >= 0.0) and np.all(rotors <= F_MAX)
    thrust_only = INVERSE[:, 0] * u[0]
    if not (np.all(thrust_only >= 0.0) and np.all(thrust_only <= F_MAX - tol)):
        return  # beyond (a thrust of over 54.4 N on this frame): each rotor clipped
    out = ALLOCATION @ rotors
    assert out[0] == pytest.approx(u[0], abs=tol)
    for axis in (1, 2, 3):
        assert abs(out[axis]) <= abs(u[axis]) + tol
        assert out[axis] * u[axis] >= -tol * abs(u[axis])


def check_agrees(mixer: CoreMixer, u) -> str:
    """The core's rotor thrusts for ``u`` against the oracle's; the oracle's case."""
    u = single(u)
    inverse = single(INVERSE)
    got = mixer(u)
    expected, case, margin = prioritized(u, inverse, F_MAX)
    tol = tolerance(u, inverse, F_MAX)
    check_properties(got, u, tol)
    if margin > tol:
        np.testing.assert_allclose(got, expected, rtol=0, atol=tol, err_msg=f"{case}: u = {u}")
    return case


@pytest.fixture(scope="module")
def mixer() -> CoreMixer:
    return CoreMixer(INVERSE, F_MAX)


@MANY
@given(
    st.floats(-5.0, 70.0),
    st.floats(-3.0, 3.0),
    st.floats(-3.0, 3.0),
    st.floats(-1.5, 1.5),
)
def test_the_core_mixer_follows_the_rule(thrust, tx, ty, tz):
    check_agrees(CoreMixer(INVERSE, F_MAX), [thrust, tx, ty, tz])


def test_the_core_mixer_follows_the_rule_in_every_case_of_it(mixer):
    """Random inputs around hover and far beyond what the rotors can do: every case of the
    rule is met many times, and hardly one lies on a boundary between two."""
    rng = np.random.default_rng(16)
    count = 20_000
    inputs = np.column_stack(
        [
            rng.uniform(-5.0, 70.0, count),
            rng.normal(0.0, 0.8, count),
            rng.normal(0.0, 0.8, count),
            rng.normal(0.0, 0.15, count),
        ]
    )
    cases = [check_agrees(mixer, u) for u in inputs]
    for case in (FITS, YAW_GIVES_WAY, TILT_GIVES_WAY):
        assert cases.count(case) > 1000, case
    inverse = single(INVERSE)
    near = sum(
        prioritized(single(u), inverse, F_MAX)[2] <= tolerance(single(u), inverse, F_MAX)
        for u in inputs
    )
    assert near < count // 1000


def test_saturated_inputs_give_way_in_the_rules_order(mixer):
    hover = 4 * 0.25 * MODEL.params.hover_thrust(MODEL.params.hook.hook_mass)
    # in range: f = A⁻¹ u
    u = np.array([hover, 0.02, -0.03, 0.004])
    np.testing.assert_allclose(mixer(u), INVERSE @ u, rtol=1e-6)
    # a yaw torque the rotors cannot give: thrust, roll and pitch kept, yaw only what fits
    u = np.array([hover, 0.05, -0.04, 0.3])
    out = ALLOCATION @ mixer(u)
    np.testing.assert_allclose(out[:3], u[:3], rtol=1e-5, atol=1e-6)
    assert 0.0 < out[3] < 0.1 * u[3]
    assert np.isclose(mixer(u), 0.0, atol=1e-5).any() or np.isclose(mixer(u), F_MAX).any()
    # roll and pitch beyond reach: thrust kept, tilt scaled along its direction, yaw gone
    u = np.array([hover, 3.0, -2.0, 0.2])
    out = ALLOCATION @ mixer(u)
    assert out[0] == pytest.approx(u[0], rel=1e-5)
    assert 0.0 < out[1] / u[1] < 1.0 and out[2] / u[2] == pytest.approx(out[1] / u[1], rel=1e-4)
    assert out[3] == pytest.approx(0.0, abs=1e-6)
    # the total thrust clamped to [0, 4 f_max] first (then, on this frame with its centre of
    # mass nearer the front rotors, those at their largest)
    most = np.clip(INVERSE[:, 0] * 4 * F_MAX, 0.0, F_MAX)
    np.testing.assert_allclose(mixer([80.0, 0.0, 0.0, 0.0]), most, rtol=1e-6)
    assert most[0] == most[1] == F_MAX and most[2] < F_MAX
    np.testing.assert_array_equal(mixer([-3.0, 0.5, -0.5, 0.1]), [0.0] * 4)
    np.testing.assert_array_equal(mixer([0.0, 0.0, 0.0, 0.0]), [0.0] * 4)
    for u in ([hover, 0.05, -0.04, 0.3], [hover, 3.0, -2.0, 0.2], [59.0, 0.4, 0.4, 0.05]):
        assert check_agrees(mixer, u) != FITS


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-2.0, 70.0),
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
    st.floats(-1.0, 1.0),
)
def test_prioritized_inputs_are_reachable_and_keep_what_they_can(thrust, tx, ty, tz):
    u = single([thrust, tx, ty, tz])
    rotors = CoreMixer(INVERSE, F_MAX)(u)
    out = ALLOCATION @ rotors
    tol = tolerance(u, INVERSE, F_MAX)
    assert np.all(rotors >= 0.0) and np.all(rotors <= F_MAX)
    wanted = np.linalg.solve(ALLOCATION, u)
    if np.all(wanted >= tol) and np.all(wanted <= F_MAX - tol):
        np.testing.assert_allclose(out, u, atol=tol)
    elif 0 <= u[0] <= 4 * F_MAX:
        tilt_ok = np.linalg.solve(ALLOCATION, [u[0], u[1], u[2], 0.0])
        if np.all(tilt_ok >= tol) and np.all(tilt_ok <= F_MAX - tol):
            np.testing.assert_allclose(out[:3], u[:3], atol=tol)  # only yaw gave way
            assert abs(out[3]) <= abs(u[3]) + tol


def test_the_mixer_refuses_what_it_cannot_mix(mixer):
    for bad in ([np.nan, 0.0, 0.0, 0.0], [5.0, 0.0, np.inf, 0.0]):
        with pytest.raises(ShapeError, match="not finite"):
            mixer(bad)
    with pytest.raises(ShapeError, match=r"\(4,\)"):
        mixer([5.0, 0.0, 0.0])
    with pytest.raises(InputError, match="rotor_max"):
        CoreMixer(INVERSE, 0.0)
    with pytest.raises(InputError, match="rotor_max"):
        CoreMixer(INVERSE, float("nan"))
    with pytest.raises(InputError, match="inverse"):
        CoreMixer(np.full((4, 4), np.inf), F_MAX)
    with pytest.raises(ShapeError, match="inverse"):
        CoreMixer(np.eye(3), F_MAX)
    # the C call itself: the thrusts are zeroed (motors off), whatever they held
    u = np.array([5.0, 0.0, 0.0, np.nan], dtype=np.float32)
    inverse = INVERSE.astype(np.float32)
    thrusts = np.full(4, 7.0, dtype=np.float32)
    mix = core().hg_mix
    assert mix(u.ctypes.data, inverse.ctypes.data, F_MAX, thrusts.ctypes.data) == NOT_FINITE
    np.testing.assert_array_equal(thrusts, 0.0)
    assert mix(None, inverse.ctypes.data, F_MAX, thrusts.ctypes.data) != 0
    u[3] = 0.0
    for rotor_max in (0.0, -1.0, float("inf")):
        thrusts[:] = 7.0
        status = mix(u.ctypes.data, inverse.ctypes.data, ctypes.c_float(rotor_max),
                     thrusts.ctypes.data)  # fmt: skip
        assert status == NOT_FINITE and not thrusts.any()


def test_the_fake_firmware_sends_the_core_mixers_thrusts(monkeypatch):
    """Every tick's rotor thrusts are hg_mix's of the law's input (here one far beyond the
    rotors), and the input the firmware reports is what they make."""
    firmware = hovering_firmware()
    asked = np.array([20.0, 1.5, -1.0, 0.4])
    monkeypatch.setattr(firmware, "_hover", lambda xi: asked)
    feed(firmware, 0.002)
    thrusts = firmware.tick(0.002)
    assert firmware.mode is Mode.HOVER
    np.testing.assert_array_equal(thrusts, CoreMixer(INVERSE, F_MAX)(asked))
    np.testing.assert_allclose(firmware.input, ALLOCATION @ thrusts)
    assert not np.allclose(firmware.input, asked, atol=1e-3)
