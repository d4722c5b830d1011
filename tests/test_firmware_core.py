"""The onboard core (``firmware/``, C99) against the station's Python, to float32 rounding.

The core must accept exactly the bundles ``drivers.protocol.bundle.decode_bundle`` accepts,
evaluate ξ*(t), u*(t) and K(t) as ``reference_at`` and ``gains_at`` do, and compute the law
of ``groundstation.control.onboard.control_law``, the fake firmware's flown reference
(shift, feed-forward lead, "no payload") and its shift filter. It computes in float32, so
"agree" means within a few float32 ulps of each channel's largest coefficient, or of the
terms of the law's sums.
Hostile bytes are refused with a status, in process and in a build with AddressSanitizer and
UndefinedBehaviorSanitizer that reports any read outside the bytes given.
"""

import struct
import subprocess
import zlib
from dataclasses import replace

import numpy as np
import pytest
from c_fixtures import COMPILER, CORE_SOURCES, ROOT, STRICT
from hypothesis import given, settings
from hypothesis import strategies as st
from link_fixtures import mission_bundle_bytes
from plan_fixtures import planned_bundle_bytes
from test_protocol_bundle import bundles, named_faults, patch, recrc, simple_bundle

from drivers.errors import InputError, ProtocolError
from drivers.protocol.bundle import (
    HEADER_SIZE,
    decode_bundle,
    encode_bundle,
    gains_at,
    load_mass_at,
    reference_at,
)
from drivers.protocol.spline import Spline
from groundstation.control.onboard import control_law
from groundstation.errors import ShapeError
from groundstation.geometry import wrap_angle
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.model.params import ActuatorLimits
from sim_bridge import onboard_core
from sim_bridge.firmware_config import FirmwareConfig
from sim_bridge.onboard_core import OK, OnboardCoreMissingError, crc32, status_name
from sim_bridge.onboard_tracking import BundleRefusedError, CoreBundle, CoreShift, CoreTracker

EPS32 = float(np.finfo(np.float32).eps)
ULPS = 8
"""Allowed error in float32 ulps of a channel's largest coefficient, or of a law's terms."""
MODEL = HookedQuadrotor()
LIMITS = ActuatorLimits()
FAST = settings(max_examples=60, deadline=None)
MANY = settings(max_examples=300, deadline=None)


def decode_status(data: bytes) -> int:
    """The core's hg_status for ``data``."""
    try:
        CoreBundle(data)
    except BundleRefusedError as error:
        return error.status
    return OK


def station_accepts(data: bytes) -> bool:
    try:
        decode_bundle(data)
    except ProtocolError:
        return False
    return True


@pytest.fixture(scope="module")
def planned() -> bytes:
    """A real plan's bundle (``plan_fixtures.planned_bundle_bytes``)."""
    return planned_bundle_bytes()


@pytest.fixture(scope="module", params=("planned", "mission", "simple"))
def blob(request, planned) -> bytes:
    """A real plan's bundle, the link tests' 17 s bundle and the small bundle of the format
    tests (linear reference, cubic gains)."""
    return {
        "planned": planned,
        "mission": mission_bundle_bytes(3),
        "simple": encode_bundle(simple_bundle()),
    }[request.param]


def edge_times(spline: Spline, rng: np.random.Generator) -> np.ndarray:
    """Plan times where the evaluation rule has edges, and random ones [s]."""
    lo, hi = spline.span
    times = [lo - 1.0, hi + 1.0, *rng.uniform(lo - 0.2, hi + 0.2, 300)]
    for s in range(spline.segments):
        times += [*spline.knots(s), *np.nextafter(spline.knots(s), -np.inf)]
        times += [*np.nextafter(spline.knots(s), np.inf)]
    return np.array(times)


def channel_tolerance(spline: Spline) -> np.ndarray:
    """ULPS float32 ulps of each channel's largest |coefficient|."""
    return ULPS * EPS32 * np.abs(spline.coefficients()).max(axis=1)


def check_evaluations_agree(data: bytes, seed: int = 0) -> float:
    """The core's ξ*, u*, K and m_L against the station's at edge and random times (a
    bundle that borrows its gains: none to evaluate before a switch); returns the worst error
    in ulps of the channel's largest coefficient."""
    bundle, core = decode_bundle(data), CoreBundle(data)
    rng = np.random.default_rng(seed)
    worst = 0.0
    assert core.borrows_gains is bundle.borrows_gains
    checks = [(bundle.reference, lambda t: np.concatenate(core.reference_at(t)))]
    if bundle.borrows_gains:
        assert core.gain_offset is None
        with pytest.raises(ProtocolError, match="borrows gains"):
            core.gains_at(0.0)
    else:
        assert core.gain_offset == 0.0
        checks.append((bundle.gains, lambda t: core.gains_at(t).ravel()))
    for spline, evaluate in checks:
        tolerance = channel_tolerance(spline)
        for t in edge_times(spline, rng):
            error = np.abs(evaluate(t) - spline.evaluate(t))
            assert np.all(error <= tolerance), (t, error.max(), tolerance[error.argmax()])
            worst = max(worst, float((error / np.maximum(tolerance / ULPS, 1e-300)).max()))
    for t in (0.0, bundle.switch_time, np.nextafter(bundle.switch_time, 0), bundle.duration):
        assert core.load_mass_at(t) == load_mass_at(bundle, t)
    return worst


def test_the_core_compiles_clean_with_the_strict_flags(tmp_path):
    assert COMPILER, "a C compiler is a requirement of the install"
    for source in CORE_SOURCES:
        subprocess.run(
            [COMPILER, *STRICT, "-O2", "-c", str(source), "-o", str(tmp_path / "core.o")],
            check=True,
            capture_output=True,
        )


def test_the_built_core_is_not_older_than_its_sources():
    """An editable install builds the core once: after editing firmware/src, reinstall."""
    library = onboard_core.library_path()
    if library is None or library.parent != ROOT / "sim_bridge":
        pytest.skip("the core is not built in this source tree")
    newest = max(p.stat().st_mtime for p in [*CORE_SOURCES, *CORE_SOURCES[0].parent.glob("*.h")])
    assert library.stat().st_mtime >= newest, "stale core: pip install -c constraints.txt -e ."


def test_a_missing_core_is_a_typed_error(monkeypatch):
    monkeypatch.setattr(onboard_core, "library_path", lambda: None)
    onboard_core.core.cache_clear()
    try:
        with pytest.raises(OnboardCoreMissingError, match="pip install"):
            onboard_core.core()
    finally:
        monkeypatch.undo()
        onboard_core.core.cache_clear()
    assert isinstance(OnboardCoreMissingError("x"), ImportError)


@FAST
@given(st.binary(max_size=300))
def test_crc32_is_zlibs(data):
    assert crc32(data) == zlib.crc32(data)


def test_status_names_fit_a_start_reply():
    names = [status_name(s) for s in range(25)]
    assert len(set(names)) == len(names) and all(len(n.encode()) <= 27 for n in names)
    assert status_name(99) == "unknown status"


def test_the_core_decodes_bundles_as_the_station_does(blob):
    bundle, core = decode_bundle(blob), CoreBundle(blob)
    assert len(core) == len(blob)
    for name in ("plan_id", "start_time", "duration", "switch_time", "carried_shift"):
        assert getattr(core, name) == getattr(bundle, name), name
    assert (core.load_mass_before, core.load_mass_after) == (
        bundle.load_mass_before,
        bundle.load_mass_after,
    )
    worst = check_evaluations_agree(blob)
    print(f"\n{len(blob)} B: worst evaluation error {worst:.2f} ulps of the largest coefficient")
    with pytest.raises(InputError):
        core.reference_at(float("nan"))
    with pytest.raises(InputError):
        core.gains_at(float("inf"))


def law_tolerance(u_ref, gain, xi, xi_ref) -> np.ndarray:
    """ULPS float32 ulps of the terms of u* − K (ξ − ξ*) (inputs rounded to float32)."""
    return ULPS * EPS32 * (np.abs(u_ref) + np.abs(gain) @ (np.abs(xi) + np.abs(xi_ref)))


def test_the_law_agrees_with_the_station_law(planned):
    """Estimates about the reference, near and far (saturating), yaw unwrapped by turns."""
    bundle = decode_bundle(planned)
    rng = np.random.default_rng(1)
    clamped = {"thrust_max": 0, "thrust_zero": 0, "torque": 0, "free": 0}
    for t in rng.uniform(-0.5, bundle.duration + 0.5, 600):
        xi_ref, u_ref = reference_at(bundle, t)
        gain = gains_at(bundle, t)
        xi = xi_ref + rng.normal(size=16) * rng.choice([1e-3, 1e-2, 0.1, 0.5, 2.0])
        xi[8] += 2 * np.pi * rng.integers(-3, 4)
        wanted = u_ref - gain @ np.r_[xi[:8] - xi_ref[:8], wrap_angle(xi[8] - xi_ref[8]),
                                      xi[9:] - xi_ref[9:]]  # fmt: skip
        tolerance = law_tolerance(u_ref, gain, xi, xi_ref)
        if abs(wanted[0]) < tolerance[0] or abs(wrap_angle(xi[8] - xi_ref[8])) > np.pi - 1e-3:
            continue  # the torques' switch at zero thrust, the wrap's at ±π
        expected = control_law(xi, xi_ref, u_ref, gain, LIMITS)
        got = onboard_core.control_law(xi, xi_ref, u_ref, gain, LIMITS)
        assert np.all(np.abs(got - expected) <= tolerance), (t, got, expected)
        key = (
            "thrust_max" if wanted[0] > LIMITS.thrust_max
            else "thrust_zero" if wanted[0] <= 0
            else "torque" if np.any(np.abs(wanted[1:]) > LIMITS.torque_max)
            else "free"
        )  # fmt: skip
        clamped[key] += 1
    print(f"\nlaw samples by saturation: {clamped}")
    assert min(clamped.values()) > 10


def test_the_law_refuses_what_the_station_law_refuses():
    xi, gain = np.zeros(16), np.zeros((4, 16))
    xi[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        onboard_core.control_law(xi, np.zeros(16), np.zeros(4), gain, LIMITS)
    with pytest.raises(ValueError, match="expected"):
        onboard_core.control_law(np.zeros(15), np.zeros(16), np.zeros(4), gain, LIMITS)
    xi[3], xi[8] = 0.0, np.pi - 0.01  # the yaw error across ±π is −0.02, as in the station
    gain[3, 8], ref = 0.5, np.zeros(16)
    ref[8] = -np.pi + 0.01
    u = onboard_core.control_law(xi, ref, np.array([6.0, 0, 0, 0]), gain, LIMITS)
    assert u[3] == pytest.approx(0.01, abs=1e-6)


def station_tick(bundle, t, xi, shift, rate, unloaded, lead):
    """The fake firmware's tick before the core: its flown reference, the station's law."""
    xi_ref, u_ref = reference_at(bundle, t)
    u_ref = reference_at(bundle, t + lead)[1].copy() if lead else u_ref.copy()
    xi_ref = xi_ref.copy()
    xi_ref[0:3] += shift
    xi_ref[3:6] += rate
    if unloaded:
        mass = load_mass_at(bundle, min(t + lead, bundle.duration))
        u_ref[0] -= (mass - MODEL.params.hook.hook_mass) * MODEL.params.gravity
    return (xi_ref, u_ref), control_law(xi, xi_ref, u_ref, gains_at(bundle, t), LIMITS)


@pytest.mark.parametrize("lead", [0.0, 0.03])
def test_the_tracking_tick_agrees_with_the_firmwares_python_law(planned, lead):
    """Shifted, unloaded or not, around the mass switch and the plan's end."""
    bundle = decode_bundle(planned)
    state = {"shift": np.zeros(3), "rate": np.zeros(3), "unloaded": False}
    tracker = CoreTracker(
        CoreBundle(planned), LIMITS, lead, MODEL.params.hook.hook_mass, MODEL.params.gravity,
        lambda: (state["shift"], state["rate"], state["unloaded"]),
    )  # fmt: skip
    rng = np.random.default_rng(2)
    switch, end = bundle.switch_time - lead, bundle.duration - lead
    edges = [switch, np.nextafter(switch, 0), np.nextafter(switch, np.inf), end, 0.0]
    evaluated = channel_tolerance(bundle.reference)  # the splines' own float32 error
    gain_error = channel_tolerance(bundle.gains).reshape(4, 16)
    weight = bundle.load_mass_after * MODEL.params.gravity
    for t in [*edges, *rng.uniform(-0.2, bundle.duration + 0.2, 400)]:
        state["shift"] = rng.uniform(-0.15, 0.15, 3)
        state["rate"] = rng.uniform(-0.6, 0.6, 3)
        state["unloaded"] = bool(rng.integers(2))
        xi = reference_at(bundle, t)[0] + rng.normal(size=16) * 0.02
        (xi_ref, u_ref), expected = station_tick(bundle, t, xi, *state.values(), lead)
        flown = np.concatenate(tracker.reference(t))
        tolerance = evaluated + ULPS * EPS32 * (np.abs(np.r_[xi_ref, u_ref]) + weight)
        assert np.all(np.abs(flown - np.r_[xi_ref, u_ref]) <= tolerance), t
        gain, error = gains_at(bundle, t), np.abs(xi - xi_ref)
        tolerance = (
            law_tolerance(u_ref, gain, xi, xi_ref) + tolerance[16:]
            + np.abs(gain) @ tolerance[:16] + gain_error @ error
        )  # fmt: skip
        assert np.all(np.abs(tracker.command(t, xi) - expected) <= tolerance), t
    np.testing.assert_array_equal(tracker.source.gains(1.0), CoreBundle(planned).gains_at(1.0))


def test_the_flown_load_mass_is_the_hooks_alone_while_unloaded(planned):
    bundle = decode_bundle(planned)
    state = {"unloaded": False}
    tracker = CoreTracker(
        CoreBundle(planned), LIMITS, 0.03, MODEL.params.hook.hook_mass, MODEL.params.gravity,
        lambda: (np.zeros(3), np.zeros(3), state["unloaded"]),
    )  # fmt: skip
    switch, end = bundle.switch_time, bundle.duration
    for t in (-0.1, 0.0, np.nextafter(switch, 0), switch, end, end + 1.0):
        assert tracker.load_mass(t) == load_mass_at(bundle, min(t, end))
    state["unloaded"] = True
    for t in (0.0, switch, end + 1.0):
        assert tracker.load_mass(t) == pytest.approx(MODEL.params.hook.hook_mass, rel=EPS32)
    with pytest.raises(InputError):
        tracker.load_mass(float("nan"))


# -- the shift filter -------------------------------------------------------------------------

CONFIG = FirmwareConfig()
FILTER = (CONFIG.shift_bandwidth, CONFIG.shift_speed_limit, CONFIG.shift_limit)
PERIOD = 1.0 / CONFIG.rate_hz


class PythonShift:
    """The fake firmware's shift before the core (sim_bridge/firmware.py), float64."""

    def __init__(self, bandwidth, speed_limit, limit, period):
        self.w, self.speed_limit, self.limit, self.dt = bandwidth, speed_limit, limit, period
        self.shift, self.rate, self.target, self.unloaded = (
            np.zeros(3),
            np.zeros(3),
            np.zeros(3),
            False,
        )

    def ask(self, shift, unloaded):
        self.target = np.clip(np.asarray(shift, dtype=float), -self.limit, self.limit)
        self.unloaded = bool(unloaded)

    def switch(self, carried):
        self.shift = self.shift - np.asarray(carried)
        self.target = np.zeros(3)
        self.unloaded = False

    def reset(self):
        self.shift, self.rate, self.target = (np.zeros(3) for _ in range(3))

    def step(self):
        w, dt = self.w, self.dt
        acceleration = w * w * (self.target - self.shift) - 2 * w * self.rate
        rate = self.rate + dt * acceleration
        speed = float(np.linalg.norm(rate))
        if speed > self.speed_limit:
            rate *= self.speed_limit / speed
        self.rate = rate
        self.shift = self.shift + dt * rate


@pytest.mark.parametrize("seed", range(4))
def test_the_shift_filter_agrees_with_the_firmwares_python_filter(seed):
    """Random asks (some beyond the limit, some steps fast enough to meet the speed limit),
    "no payload" flags, switches to other plans with a carried shift, and plan ends."""
    rng = np.random.default_rng(seed)
    core, python = CoreShift(*FILTER, PERIOD), PythonShift(*FILTER, PERIOD)
    limited = 0
    for _ in range(4000):
        event = rng.uniform()
        if event < 0.01:
            asked, unloaded = rng.uniform(-0.3, 0.3, 3), bool(rng.integers(2))
            core.ask(asked, unloaded)
            python.ask(np.float32(asked), unloaded)  # the radio carries float32
        elif event < 0.012:
            carried = rng.uniform(-0.15, 0.15, 3)
            core.switch(carried)
            python.switch(np.float32(carried))
        elif event < 0.013:
            core.reset()
            python.reset()
        core.step()
        python.step()
        limited += bool(np.linalg.norm(python.rate) >= CONFIG.shift_speed_limit * (1 - 1e-9))
        scale = np.abs(python.shift).max() + np.abs(python.target).max() + PERIOD
        np.testing.assert_allclose(core.shift, python.shift, rtol=0, atol=64 * EPS32 * scale)
        np.testing.assert_allclose(
            core.rate, python.rate, rtol=0, atol=64 * EPS32 * CONFIG.shift_speed_limit
        )
        np.testing.assert_array_equal(core.asked, np.float32(python.target))
        assert core.unloaded is python.unloaded
    assert limited > 0  # the speed limit was met


def test_the_shift_follows_a_step_critically_damped_under_the_speed_limit():
    filter = CoreShift(*FILTER, PERIOD)
    filter.ask([0.05, -1.0, 0.0], False)  # y clamped to the limit
    np.testing.assert_array_equal(filter.asked, np.float32([0.05, -CONFIG.shift_limit, 0.0]))
    shifts, speeds = [], []
    for _ in range(int(1.5 / PERIOD)):
        filter.step()
        shifts.append(filter.shift)
        speeds.append(np.linalg.norm(filter.rate))
    shifts = np.array(shifts)
    assert max(speeds) == pytest.approx(CONFIG.shift_speed_limit, rel=1e-6)  # capped
    assert np.all(np.diff(np.abs(shifts[:, 0:2]), axis=0) >= -1e-9)  # no overshoot
    np.testing.assert_allclose(shifts[-1], [0.05, -CONFIG.shift_limit, 0.0], atol=1e-4)


def test_a_switch_takes_off_the_carried_shift_and_a_plan_end_resets_it():
    filter = CoreShift(*FILTER, PERIOD)
    filter.ask([0.04, -0.02, 0.01], True)
    for _ in range(500):
        filter.step()
    before, rate = filter.shift, filter.rate
    filter.switch([0.03, -0.02, 0.01])
    np.testing.assert_allclose(filter.shift, before - [0.03, -0.02, 0.01], atol=EPS32)
    np.testing.assert_array_equal(filter.rate, rate)  # the reference velocity stays
    np.testing.assert_array_equal(filter.asked, np.zeros(3))
    assert not filter.unloaded  # the new plan's payload is on the hook
    filter.ask([0.1, 0.0, 0.0], True)
    filter.step()
    filter.reset()
    for value in (filter.shift, filter.rate, filter.asked):
        np.testing.assert_array_equal(value, np.zeros(3))
    assert filter.unloaded  # the hover after the plan keeps the word


def test_the_shift_filter_refuses_what_it_cannot_fly():
    filter = CoreShift(*FILTER, PERIOD)
    filter.ask([0.01, 0.0, 0.0], True)
    with pytest.raises(ShapeError, match="not finite"):
        filter.ask([np.nan, 0.0, 0.0], False)
    with pytest.raises(ShapeError, match=r"expected \(3,\)"):
        filter.ask([0.0, 0.0], False)
    np.testing.assert_array_equal(filter.asked, np.float32([0.01, 0.0, 0.0]))  # untouched
    assert filter.unloaded
    for bad in ((0.0, 0.6, 0.15, PERIOD), (12.0, np.inf, 0.15, PERIOD), (12.0, 0.6, -1, PERIOD)):
        with pytest.raises(InputError, match="shift filter"):
            CoreShift(*bad)


# -- hostile bytes ----------------------------------------------------------------------------


@FAST
@given(st.binary(max_size=400))
def test_random_bytes_are_refused(data):
    assert decode_status(data) != OK
    assert not station_accepts(data)


@MANY
@given(bundles(), st.data())
def test_mutations_are_judged_as_the_station_judges_them(bundle, data):
    """Flipped bits, truncations and extensions (refused by the CRC or the length), and
    bytes changed behind a fixed CRC (which reach the block parsers)."""
    encoded = bytearray(encode_bundle(bundle))
    kind = data.draw(st.sampled_from(("flip", "truncate", "extend", "behind_crc")))
    if kind == "flip":
        position = data.draw(st.integers(0, 8 * len(encoded) - 1))
        encoded[position // 8] ^= 1 << (position % 8)
    elif kind == "truncate":
        encoded = encoded[: data.draw(st.integers(0, len(encoded) - 1))]
    elif kind == "extend":
        encoded += data.draw(st.binary(min_size=1, max_size=16))
    else:
        for _ in range(data.draw(st.integers(1, 4))):
            encoded[data.draw(st.integers(8, len(encoded) - 5))] = data.draw(st.integers(0, 255))
        encoded = bytearray(recrc(bytes(encoded)))
    mutated = bytes(encoded)
    accepted = station_accepts(mutated)
    assert (decode_status(mutated) == OK) == accepted
    if accepted:
        check_evaluations_agree(mutated)


def block(degree: int, channels: int, breaks, pieces, channel_bytes: bytes = b"") -> bytes:
    """A spline block's bytes: head, breaks, pieces, then ``channel_bytes`` as given."""
    head = struct.pack("<BBH", degree, channels, len(pieces))
    return head + struct.pack(f"<{len(breaks)}d{len(pieces)}H", *breaks, *pieces) + channel_bytes


def constant(count: int, offset: float = 1.0, scale: float = 0.0) -> bytes:
    """``count`` constant channels (scale 0: no codes)."""
    return struct.pack("<ff", offset, scale) * count


def coded(offset: float, scale: float, width: int, codes: bytes) -> bytes:
    """One channel with codes: offset, scale, code width, the codes' bytes."""
    return struct.pack("<ffB", offset, scale, width) + codes


def with_blocks(reference: bytes, gains: bytes) -> bytes:
    """A 2 s bundle of the given blocks behind a valid header and CRC."""
    header = bytearray(encode_bundle(simple_bundle(2.0))[:HEADER_SIZE])
    total = HEADER_SIZE + len(reference) + len(gains) + 4
    struct.pack_into("<III", header, 8, total, len(reference), len(gains))
    return recrc(bytes(header) + reference + gains + b"\0\0\0\0")


def hostile_cases() -> list[tuple[str, bytes]]:
    """Absurd counts, lengths and values, each with the core's name of its fault."""
    reference = block(1, 20, (0.0, 2.0), (1,), constant(20))
    gains = block(3, 64, (0.0, 2.0), (1,), constant(64))
    one_gain = {  # the first gain channel coded so, the other 63 constant
        name: with_blocks(reference, block(1, 64, (0.0, 2.0), (1,), channel + constant(63)))
        for name, channel in (
            ("unknown code width", coded(0.0, 1.0, 3, b"\0" * 6)),
            ("bad offset or scale", coded(0.0, -1.0, 1, b"\0\0")),
            ("coefficient overflows f32", coded(3e38, 3e34, 2, b"\xff\x7f\0\0")),
            ("spline block truncated", coded(0.0, 1.0, 2, b"\0\0")),
        )
    }
    good = encode_bundle(simple_bundle())
    return [
        ("ok", with_blocks(reference, gains)),
        ("ok", with_blocks(reference, b"")),  # G = 0: the bundle borrows its gains
        ("spline block truncated", with_blocks(b"", gains)),  # R = 0: no reference
        ("spline block truncated", with_blocks(reference, b"\0")),
        ("ok", with_blocks(reference, block(3, 64, (0.0, 2.0), (1,), constant(64, 0.5, -0.0)))),
        *one_gain.items(),
        ("spline block truncated", with_blocks(struct.pack("<BBH", 1, 20, 65535), gains)),
        ("spline beyond size limits", with_blocks(block(1, 20, (0, 1, 2), (65535,) * 2), gains)),
        ("spline beyond size limits", with_blocks(block(3, 255, (0, 2), (60000,)), gains)),
        ("wrong channel count", with_blocks(gains, reference)),
        (
            "segment with zero pieces",
            with_blocks(block(1, 20, (0, 1, 2), (0, 1), constant(20)), gains),
        ),
        ("unknown spline degree", with_blocks(block(2, 20, (0.0, 2.0), (1,)), gains)),
        ("zero channels or segments", with_blocks(struct.pack("<BBH", 1, 20, 0), gains)),
        (
            "spline span is not [0, T]",
            with_blocks(block(1, 20, (0, 2.5), (1,), constant(20)), gains),
        ),
        ("spline block trailing bytes", with_blocks(reference + b"\0", gains)),
        ("block lengths do not fill", patch(good, 12, "<I", 2**32 - 1)),
        ("truncated", patch(good, 8, "<I", 2**32 - 1)),
        ("header value out of range", patch(good, 56, "<d", -1.0)),
        ("header value out of range", patch(good, 64, "<d", float("inf"))),
        ("wrong magic", recrc(b"HGMC" + good[4:])),
        ("unknown format version", patch(good, 4, "<H", 2)),
        ("unknown format version", patch(good, 4, "<H", 3)),  # format 3: gains always there
        ("unknown format version", patch(good, 4, "<H", 5)),
        ("wrong header length", patch(good, 6, "<H", 60)),
        ("trailing bytes", recrc(good[:-4] + b"\0" + good[-4:])),
        ("CRC mismatch", good[:-1] + bytes([good[-1] ^ 1])),
        ("breaks not increasing", patch(good, HEADER_SIZE + 4, "<dd", 0.0, 0.0)),
        ("shorter than 92 bytes", good[:91]),
    ]


def test_hostile_cases_get_their_status_and_the_stations_verdict():
    for name, data in hostile_cases():
        assert status_name(decode_status(data)) == name
        assert station_accepts(data) == (name == "ok"), name


CORE_NAMES = {
    "wrong magic": "wrong magic",
    "format version": "unknown format version",
    "header length": "wrong header length",
    "announces": "truncated",
    "trailing bytes after": "trailing bytes",
    "CRC mismatch": "CRC mismatch",
    "block lengths": "block lengths do not fill",
    "duration": "header value out of range",  # NaN
    "switch_time": "header value out of range",  # 99 s in a 2 s plan
    "load masses": "header value out of range",  # -0.1 kg
    "carried_shift": "header value out of range",  # 1.5 m
    "not strictly increasing": "breaks not increasing",
    "truncated": "truncated",
    "trailing": "trailing bytes",
    "not finite": "bad offset or scale",  # an infinite offset
}
"""The core's status name for each fault the station names (``named_faults``)."""


def test_the_faults_the_station_names_are_refused_by_the_core():
    """Each of ``test_protocol_bundle``'s named faults through the C decoder (a START's
    INVALID_BUNDLE with this reason): refused, with the status of that fault."""
    faults = named_faults()
    assert faults.keys() == CORE_NAMES.keys()
    for needle, mutated in faults.items():
        with pytest.raises(BundleRefusedError) as refused:
            CoreBundle(mutated)
        assert refused.value.name == CORE_NAMES[needle], needle
        assert refused.value.name == status_name(refused.value.status)
        assert not station_accepts(mutated)


def hostile_records(planned: bytes, count: int) -> list[bytes]:
    """The named hostile cases, and mutations of real bundles that reach the block parsers:
    bytes changed behind a fixed CRC, some with the blocks cut short and announced so."""
    rng = np.random.default_rng(4)
    records = [data for _, data in hostile_cases()]
    borrowing = encode_bundle(replace(simple_bundle(), gains=None))
    sources = [planned, mission_bundle_bytes(1), encode_bundle(simple_bundle()), borrowing]
    for index in range(count):
        data = bytearray(sources[index % len(sources)])
        if index % 4 == 0:
            body = data[HEADER_SIZE:-4]
            cut = int(rng.integers(0, len(body)))
            reference = min(struct.unpack_from("<I", data, 12)[0], cut)
            data = data[:HEADER_SIZE] + body[:cut] + data[-4:]
            struct.pack_into("<III", data, 8, len(data), reference, cut - reference)
        for _ in range(int(rng.integers(0 if index % 4 == 0 else 1, 5))):
            data[int(rng.integers(8, len(data) - 4))] = int(rng.integers(256))
        records.append(recrc(bytes(data)))
    return records


def test_the_core_survives_hostile_bytes_under_the_sanitizers(planned, tmp_path):
    harness = tmp_path / "decode_records"
    build = subprocess.run(
        [COMPILER, *STRICT, "-g", "-O1", "-fsanitize=address,undefined",
         "-fno-sanitize-recover=all", f"-I{CORE_SOURCES[0].parent}", *map(str, CORE_SOURCES),
         str(ROOT / "firmware" / "test" / "decode_records.c"), "-lm", "-o", str(harness)],
        capture_output=True, text=True,
    )  # fmt: skip
    if build.returncode != 0 and "sanitize" in build.stderr:
        pytest.skip(f"no sanitizer runtime: {build.stderr[-300:]}")
    assert build.returncode == 0, build.stderr
    records = hostile_records(planned, 1500)
    stream = b"".join(struct.pack("<I", len(r)) + r for r in records)
    result = subprocess.run([str(harness)], input=stream, capture_output=True, timeout=300)
    assert result.returncode == 0, result.stderr.decode()[-3000:]
    lines = result.stdout.decode().split("\n")[:-1]
    assert len(lines) == len(records)
    accepted = 0
    for data, line in zip(records, lines, strict=True):
        status, check = map(int, line.split())
        assert status == decode_status(data)
        assert (status == OK) == station_accepts(data)
        assert check == (0 if status == OK else 1)  # no failed evaluation / a refused view
        accepted += status == OK
    print(f"\n{len(records)} hostile records under ASan/UBSan: {accepted} accepted, all clean")
    assert 0 < accepted < len(records)
