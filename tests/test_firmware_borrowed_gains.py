"""Borrowed gains in the onboard core: a bundle without a gain block (format 4, G = 0).

Such a bundle decodes, but has no gains until the mission app switches it in after a plan
with gains; it then flies that plan's gains at the same instants of the drone clock,
K(t) = K_prev(t + s − s_prev) (s, s_prev the two plans' START times), from a copy of their
bytes the app keeps, so the lending plan's slot takes the next upload (the replan's tail)
right after the switch. Offsets add up along a chain of borrowing plans. With no plan flying
a borrowing plan is refused at its START, or dropped at its switch.
"""

import struct
import zlib
from dataclasses import replace

import numpy as np
import pytest
from link_fixtures import mission_bundle_bytes
from test_protocol_bundle import patch, simple_bundle

from drivers.errors import ProtocolError
from drivers.protocol.bundle import (
    GAIN_CHANNELS,
    HEADER_SIZE,
    Bundle,
    decode_bundle,
    encode_bundle,
    gains_at,
    reference_at,
)
from drivers.protocol.chunking import Status
from drivers.protocol.spline import Spline
from drivers.protocol.start import StartStatus, StartVerdict
from groundstation.model.params import ActuatorLimits
from sim_bridge.onboard_app import OnboardApp
from sim_bridge.onboard_core import status_name
from sim_bridge.onboard_tracking import BundleRefusedError, CoreBundle, CoreTracker

EPS32 = float(np.finfo(np.float32).eps)
HG_ERR_VERSION = 4
"""hg_status of a format version other than 4 (firmware/src/hg_core.h)."""
S_A, S_B, S_C = 10.0, 13.3, 14.05
"""START times of the plans A (own gains), B and C (borrowing) [s, drone clock]."""


@pytest.fixture(scope="module")
def lender() -> bytes:
    """Plan A: the 17 s mission bundle, gains of its own that change along the plan."""
    return mission_bundle_bytes(1)


def head(plan_id: int, duration: float = 2.0) -> bytes:
    """A replan's head: a short plan whose bundle borrows its gains."""
    return encode_bundle(replace(simple_bundle(duration), plan_id=plan_id, gains=None))


def tolerance(bundle: Bundle) -> np.ndarray:
    """8 float32 ulps of each gain channel's largest coefficient, (4, 16)."""
    return (8 * EPS32 * np.abs(bundle.gains.coefficients()).max(axis=1)).reshape(4, 16)


def times_off_breaks(bundle: Bundle, offset: float, span: float, rng) -> np.ndarray:
    """Plan times in [-0.2, span + 0.2] of a borrowing plan whose borrowed times t + offset
    stay clear of the lender's gain breaks (where a last-bit difference in t + offset would
    choose the other segment)."""
    breaks = np.asarray(bundle.gains.breaks)
    times = np.r_[0.0, span, rng.uniform(-0.2, span + 0.2, 300)]
    return times[np.abs((times + offset)[:, None] - breaks[None, :]).min(axis=1) > 1e-9]


def flying(app: OnboardApp, slot: int, blob: bytes, start: float) -> None:
    """``blob`` uploaded into ``slot``, STARTed at ``start`` and switched in then."""
    assert app.load(slot, blob) is Status.VERIFIED
    assert app.start(slot, zlib.crc32(blob), start) == StartVerdict(StartStatus.ACCEPTED)
    assert app.switch(start) and app.flying_slot == slot


def check_borrowed(plan: CoreBundle, lender: Bundle, offset: float, span: float, seed=0):
    """The plan's gains at t are the lender's (the station's evaluation) at t + offset."""
    rng = np.random.default_rng(seed)
    limit = tolerance(lender)
    for t in times_off_breaks(lender, offset, span, rng):
        expected = gains_at(lender, float(t) + offset)
        assert np.all(np.abs(plan.gains_at(t) - expected) <= limit), t


# -- decoding ---------------------------------------------------------------------------------


def test_a_bundle_without_gains_decodes_and_has_none_before_a_switch():
    data = head(5)
    reference, gains = struct.unpack_from("<II", data, 12)
    assert gains == 0 and len(data) == HEADER_SIZE + reference + 4
    core, station = CoreBundle(data), decode_bundle(data)
    assert core.borrows_gains and core.gain_offset is None
    for t in (0.0, 0.7, station.duration):
        xi, u = core.reference_at(t)
        expected_xi, expected_u = reference_at(station, t)
        np.testing.assert_allclose(xi, expected_xi, rtol=0, atol=1e-6)
        np.testing.assert_allclose(u, expected_u, rtol=0, atol=1e-6)
    assert core.load_mass_at(station.duration) == station.load_mass_after
    with pytest.raises(ProtocolError, match="borrows gains"):
        core.gains_at(0.5)
    tracker = CoreTracker(core, ActuatorLimits(), 0.03, 0.01, 9.81,
                          lambda: (np.zeros(3), np.zeros(3), False))  # fmt: skip
    tracker.reference(0.5)  # the flown reference needs no gains …
    with pytest.raises(ProtocolError, match="zero channels or segments"):
        tracker.command(0.5, np.zeros(16))  # … the law does
    own = CoreBundle(encode_bundle(simple_bundle()))
    assert not own.borrows_gains and own.gain_offset == 0.0


@pytest.mark.parametrize("gains", ["own", "borrowed"])
def test_a_format_3_bundle_is_refused_with_the_version_status(gains):
    bundle = simple_bundle() if gains == "own" else replace(simple_bundle(), gains=None)
    old = patch(encode_bundle(bundle), 4, "<H", 3)
    with pytest.raises(BundleRefusedError) as refused:
        CoreBundle(old)
    assert refused.value.status == HG_ERR_VERSION
    assert refused.value.name == status_name(HG_ERR_VERSION) == "unknown format version"
    with pytest.raises(ProtocolError, match="unknown format version"):
        decode_bundle(old)  # the station's decoder says the same


# -- the switch ---------------------------------------------------------------------------------


def test_a_borrowing_plan_flies_the_gains_of_the_plan_it_took_over_from(lender):
    """B's K(t) is A's K(t + s_B − s_A), also once A's slot holds the next upload."""
    a, b = decode_bundle(lender), head(2)
    app = OnboardApp()
    flying(app, 0, lender, S_A)
    assert app.load(1, b) is Status.VERIFIED
    assert app.start(1, zlib.crc32(b), S_B).accepted
    with pytest.raises(ProtocolError, match="borrows gains"):
        app.plan(1).gains_at(0.0)  # pending: nothing attached yet
    assert not app.switch(S_B - 0.002) and app.flying_slot == 0
    assert app.switch(S_B) and app.flying_slot == 1
    plan, offset = app.plan(1), S_B - S_A
    assert plan.borrows_gains and plan.gain_offset == offset
    assert np.abs(gains_at(a, offset) - gains_at(a, 0.0)).max() > 0.01  # the offset shows
    check_borrowed(plan, a, offset, 2.0)
    own = CoreBundle(lender)  # the same float32 evaluation of the same bytes
    np.testing.assert_array_equal(plan.gains_at(0.4), own.gains_at(0.4 + offset))
    # past the lender's end its end values hold
    np.testing.assert_array_equal(plan.gains_at(a.duration), own.gains_at(a.duration))
    before = [plan.gains_at(t) for t in (0.0, 0.9, 2.0)]
    tail = encode_bundle(replace(a, plan_id=2, start_time=a.start_time + 1.0))
    assert app.load(0, tail) is Status.VERIFIED  # A's slot is free: the tail goes up
    assert app.verified(0) == tail
    for t, gain in zip((0.0, 0.9, 2.0), before, strict=True):
        np.testing.assert_array_equal(plan.gains_at(t), gain)  # the copy is B's own


def test_a_chain_of_borrowing_plans_adds_the_offsets_and_a_new_lender_replaces_the_copy(lender):
    """A (own) → B → C (both borrowing): C's K(t) is A's K(t + s_C − s_A); then D (own
    gains) → E (borrowing): E's are D's, copied over A's in the app's buffer."""
    a = decode_bundle(lender)
    app = OnboardApp()
    flying(app, 0, lender, S_A)
    flying(app, 1, head(2), S_B)
    flying(app, 0, head(3, 1.5), S_C)  # into A's slot: the copy of A's gains stays
    c = app.plan(0)
    assert c.gain_offset == pytest.approx(S_C - S_A, abs=1e-12)
    check_borrowed(c, a, S_C - S_A, 1.5, seed=1)
    assert app.plan(1).gain_offset is None  # B no longer flies: its borrowed view is gone
    d_bundle = replace(a, plan_id=4, gains=replace(a.gains, offsets=a.gains.offsets + 0.5))
    s_d, s_e = 15.0, 17.25
    flying(app, 1, encode_bundle(d_bundle), s_d)
    flying(app, 0, head(5), s_e)
    e = app.plan(0)
    assert e.gain_offset == s_e - s_d
    check_borrowed(e, decode_bundle(encode_bundle(d_bundle)), s_e - s_d, 2.0, seed=2)
    assert np.abs(e.gains_at(0.3) - gains_at(a, 0.3 + s_e - S_A)).max() > 0.1  # not A's


# -- nothing to borrow ------------------------------------------------------------------------


def big_gains(duration: float, pieces: int) -> Spline:
    """64 int16-coded channels of ``pieces`` linear pieces: a large gain block."""
    rng = np.random.default_rng(3)
    return Spline(
        1,
        [0.0, duration],
        [pieces],
        np.zeros(GAIN_CHANNELS, np.float32),
        np.full(GAIN_CHANNELS, 1e-4, np.float32),
        rng.integers(-30000, 30000, (GAIN_CHANNELS, pieces + 1)),
    )


def test_a_borrowing_start_with_no_plan_to_lend_gains_is_unflyable():
    app = OnboardApp()
    b = head(2)
    assert app.load(1, b) is Status.VERIFIED
    verdict = app.start(1, zlib.crc32(b), S_B)
    assert verdict == StartVerdict(StartStatus.UNFLYABLE, "no plan to borrow gains")
    assert app.pending_slot is None and len(verdict.reason.encode()) <= 27
    # a flying plan whose gain block exceeds the app's buffer (HG_MAX_GAIN_BLOCK) lends none
    large = replace(simple_bundle(), gains=big_gains(2.0, 80))
    blob = encode_bundle(large)
    assert struct.unpack_from("<I", blob, 16)[0] > 8192 and len(blob) <= 16384
    flying(app, 0, blob, S_A)
    verdict = app.start(1, zlib.crc32(b), S_A + 0.5)
    assert verdict == StartVerdict(StartStatus.UNFLYABLE, "gains too large to borrow")
    assert app.pending_slot is None


def test_a_borrowing_plan_whose_lender_ended_before_its_start_is_dropped_at_the_switch(lender):
    app = OnboardApp()
    flying(app, 0, lender, S_A)
    b = head(2)
    assert app.load(1, b) is Status.VERIFIED
    assert app.start(1, zlib.crc32(b), S_B).accepted  # A flies at the START
    app.finish()  # A is over before B's start
    assert not app.switch(S_B)
    assert app.flying_slot is None and app.pending_slot is None  # dropped: nothing flies
    assert app.plan(1).gain_offset is None
    # the same plan STARTed again with a lender flying flies
    flying(app, 0, lender, S_B + 1.0)
    flying(app, 1, b, S_B + 2.0)
    assert app.plan(1).gain_offset == 1.0
