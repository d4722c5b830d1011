"""The mission bundle's wire format: identity, rejection of malformed bytes, evaluation rule."""

import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.errors import DriverError, InputError, ProtocolError
from drivers.protocol.bundle import (
    FORMAT_VERSION,
    GAIN_CHANNELS,
    HEADER_SIZE,
    MAGIC,
    REFERENCE_CHANNELS,
    Bundle,
    decode_bundle,
    encode_bundle,
    gains_at,
    load_mass_at,
    reference_at,
)
from drivers.protocol.spline import (
    Spline,
    decode_spline,
    encode_spline,
    encoded_spline_size,
    segment_knots,
)

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def splines(draw, channels: int, duration: float) -> Spline:
    """Random valid splines over [0, duration]: 1–3 segments, some constant channels."""
    degree = draw(st.sampled_from((1, 3)))
    segments = draw(st.integers(1, 3))
    fractions = draw(
        st.lists(st.floats(0.05, 0.95), min_size=segments - 1, max_size=segments - 1, unique=True)
    )
    breaks = np.array([0.0, *sorted(f * duration for f in fractions), duration])
    if not np.all(np.diff(breaks) > 0):
        breaks = np.linspace(0.0, duration, segments + 1)
    pieces = draw(st.lists(st.integers(1, 6), min_size=segments, max_size=segments))
    width = sum(pieces) + degree * segments
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    offsets = rng.normal(scale=draw(st.sampled_from((1e-3, 1.0, 1e4))), size=channels)
    scales = np.abs(rng.normal(scale=1e-3, size=channels))
    scales[rng.random(channels) < draw(st.floats(0, 1))] = 0.0
    codes = rng.integers(-32768, 32768, size=(channels, width), dtype=np.int16)
    codes[scales == 0] = 0
    return Spline(degree, breaks, pieces, offsets.astype(np.float32), scales, codes)


@st.composite
def bundles(draw) -> Bundle:
    """Random valid bundles."""
    duration = draw(st.floats(0.1, 120.0))
    return Bundle(
        plan_id=draw(st.integers(0, 2**32 - 1)),
        start_time=draw(st.floats(-1e9, 1e9)),
        duration=duration,
        switch_time=draw(st.floats(0.0, 1.0)) * duration,
        load_mass_before=draw(st.floats(0.0, 1.0)),
        load_mass_after=draw(st.floats(0.0, 1.0)),
        reference=draw(splines(REFERENCE_CHANNELS, duration)),
        gains=draw(st.none() | splines(GAIN_CHANNELS, duration)),
        carried_shift=tuple(draw(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))),
    )


def simple_bundle(duration: float = 2.0) -> Bundle:
    """A small deterministic bundle: linear reference, cubic gains, a break at 1 s."""
    rng = np.random.default_rng(7)
    reference = Spline(
        1,
        [0.0, duration],
        [4],
        np.zeros(REFERENCE_CHANNELS, np.float32),
        np.full(REFERENCE_CHANNELS, 1e-3, np.float32),
        rng.integers(-1000, 1000, (REFERENCE_CHANNELS, 5)),
    )
    gains = Spline(
        3,
        [0.0, duration / 2, duration],
        [2, 3],
        np.ones(GAIN_CHANNELS, np.float32),
        np.full(GAIN_CHANNELS, 1e-4, np.float32),
        rng.integers(-1000, 1000, (GAIN_CHANNELS, 2 + 3 + 3 * 2)),
    )
    return Bundle(7, 100.0, duration, duration / 2, 0.02, 0.096, reference, gains)


def recrc(data: bytes) -> bytes:
    """Replace the trailing CRC so the mutation reaches the parser behind the CRC check."""
    body = data[:-4]
    return body + struct.pack("<I", zlib.crc32(body))


def patch(data: bytes, offset: int, layout: str, *values) -> bytes:
    """Overwrite a field and fix the CRC."""
    buffer = bytearray(data)
    struct.pack_into(layout, buffer, offset, *values)
    return recrc(bytes(buffer))


@FAST
@given(bundles())
def test_encode_decode_is_the_identity(bundle):
    data = encode_bundle(bundle)
    assert decode_bundle(data) == bundle
    assert encode_bundle(decode_bundle(data)) == data
    expected = HEADER_SIZE + 4 + encoded_spline_size(bundle.reference)
    expected += 0 if bundle.gains is None else encoded_spline_size(bundle.gains)
    assert len(data) == expected


def test_a_bundle_without_gains_borrows_them_and_has_none_to_evaluate():
    own = simple_bundle()
    borrowing = Bundle(
        own.plan_id, own.start_time, own.duration, own.switch_time, own.load_mass_before,
        own.load_mass_after, own.reference, None,
    )  # fmt: skip
    data = encode_bundle(borrowing)
    assert struct.unpack_from("<I", data, 16)[0] == 0  # no gain block
    assert len(data) == len(encode_bundle(own)) - encoded_spline_size(own.gains)
    decoded = decode_bundle(data)
    assert decoded.borrows_gains and not own.borrows_gains and decoded == borrowing
    assert np.array_equal(reference_at(decoded, 0.5)[0], reference_at(own, 0.5)[0])
    with pytest.raises(ProtocolError, match="borrows"):
        gains_at(decoded, 0.5)


@FAST
@given(splines(5, 3.0))
def test_spline_block_identity(spline):
    assert decode_spline(encode_spline(spline)) == spline


@FAST
@given(st.binary(max_size=400))
def test_random_bytes_raise_protocol_error(data):
    with pytest.raises(ProtocolError):
        decode_bundle(data)


@FAST
@given(st.binary(max_size=200))
def test_random_bytes_behind_a_valid_header_raise_protocol_error(tail):
    header = bytearray(encode_bundle(simple_bundle())[:HEADER_SIZE])
    total = HEADER_SIZE + len(tail) + 4
    struct.pack_into("<III", header, 8, total, len(tail) // 2, len(tail) - len(tail) // 2)
    with pytest.raises(ProtocolError):
        decode_bundle(recrc(bytes(header) + tail + b"\0\0\0\0"))


@FAST
@given(bundles(), st.data())
def test_mutated_encodings_raise_protocol_error(bundle, data):
    encoded = encode_bundle(bundle)
    kind = data.draw(st.sampled_from(("flip", "truncate", "extend")))
    if kind == "flip":
        position = data.draw(st.integers(0, 8 * len(encoded) - 1))
        mutated = bytearray(encoded)
        mutated[position // 8] ^= 1 << (position % 8)
    elif kind == "truncate":
        mutated = encoded[: data.draw(st.integers(0, len(encoded) - 1))]
    else:
        mutated = encoded + data.draw(st.binary(min_size=1, max_size=16))
    with pytest.raises(ProtocolError):
        decode_bundle(bytes(mutated))


@FAST
@given(bundles(), st.data())
def test_mutations_behind_a_fixed_crc_give_a_bundle_or_protocol_error(bundle, data):
    encoded = bytearray(encode_bundle(bundle))
    for _ in range(data.draw(st.integers(1, 4))):
        position = data.draw(st.integers(8, len(encoded) - 5))
        encoded[position] = data.draw(st.integers(0, 255))
    try:
        decoded = decode_bundle(recrc(bytes(encoded)))
    except ProtocolError:
        return
    assert isinstance(decoded, Bundle)


def named_faults() -> dict[str, bytes]:
    """``simple_bundle()``'s bytes with one fault each, under a word of the station's error."""
    data = encode_bundle(simple_bundle())
    return {
        "wrong magic": recrc(b"XXXX" + data[4:]),
        "format version": patch(data, 4, "<H", FORMAT_VERSION + 1),
        "header length": patch(data, 6, "<H", 60),
        "announces": patch(data, 8, "<I", len(data) + 1),
        "trailing bytes after": patch(data, 8, "<I", len(data) - 1),
        "CRC mismatch": data[:-1] + bytes([data[-1] ^ 0x01]),
        "block lengths": patch(data, 12, "<I", struct.unpack_from("<I", data, 12)[0] + 1),
        "duration": patch(data, 32, "<d", float("nan")),
        "switch_time": patch(data, 40, "<d", 99.0),
        "load masses": patch(data, 48, "<d", -0.1),
        "carried_shift": patch(data, 72, "<d", 1.5),
        "not strictly increasing": patch(data, HEADER_SIZE + 4, "<dd", 0.0, 0.0),
        "truncated": data[:-7],
        "trailing": recrc(data[:-4] + b"\0" + data[-4:]),
        # reference block: head 4, breaks 16, pieces 2, then channel 0: offset f32, scale f32
        "not finite": patch(data, HEADER_SIZE + 4 + 16 + 2, "<f", float("inf")),
    }


def test_specific_faults_are_named():
    for needle, mutated in named_faults().items():
        with pytest.raises(ProtocolError, match=needle):
            decode_bundle(mutated)


def test_protocol_error_is_a_driver_error_and_a_value_error():
    assert issubclass(ProtocolError, DriverError)
    assert issubclass(ProtocolError, ValueError)


def test_bundle_refuses_inconsistent_fields():
    good = simple_bundle()
    with pytest.raises(ProtocolError, match="span"):
        Bundle(1, 0.0, 3.0, 1.0, 0.0, 0.0, good.reference, good.gains)
    with pytest.raises(ProtocolError, match="channels"):
        Bundle(1, 0.0, 2.0, 1.0, 0.0, 0.0, good.gains, good.gains)
    with pytest.raises(ProtocolError, match="plan_id"):
        Bundle(2**32, 0.0, 2.0, 1.0, 0.0, 0.0, good.reference, good.gains)
    with pytest.raises(ProtocolError, match="carried_shift"):
        Bundle(1, 0.0, 2.0, 1.0, 0.0, 0.0, good.reference, good.gains, (0.0, float("nan"), 0.0))
    with pytest.raises(ProtocolError, match="carried_shift"):
        Bundle(1, 0.0, 2.0, 1.0, 0.0, 0.0, good.reference, good.gains, (0.0, 0.0))
    with pytest.raises(ProtocolError, match="scale 0"):
        Spline(1, [0.0, 1.0], [1], [0.0], [0.0], [[1, 0]])
    with pytest.raises(ProtocolError, match="codes"):
        Spline(1, [0.0, 1.0], [2], [0.0], [1.0], [[1, 0]])


def linear_spline(values_per_segment: list[list[float]], breaks: list[float]) -> Spline:
    """One channel, degree 1, the given knot values (exact in int16 with scale 1)."""
    codes = [int(v) for values in values_per_segment for v in values]
    pieces = [len(values) - 1 for values in values_per_segment]
    return Spline(1, breaks, pieces, [0.0], [1.0], [codes])


def test_linear_interpolation_weights_and_clamping():
    spline = linear_spline([[0, 10, 20, 40]], [0.0, 3.0])
    knots = segment_knots(0.0, 3.0, 3)
    np.testing.assert_allclose(spline.evaluate(knots)[:, 0], [0, 10, 20, 40])
    # halfway between samples is the mean, not the next sample (lab §10.5; lab §16 pitfall 1)
    np.testing.assert_allclose(spline.evaluate([0.5, 1.25, 2.5])[:, 0], [5, 12.5, 30])
    # clamped at both ends; t = duration reads the last sample, never past it (lab §16 pitfall 2)
    np.testing.assert_allclose(spline.evaluate([-1.0, 3.0, 1e9])[:, 0], [0, 40, 40])


def test_jump_at_a_break_is_right_continuous():
    spline = linear_spline([[0, 2], [100, 100, 100]], [0.0, 1.0, 3.0])
    assert spline.evaluate(1.0)[0] == 100
    assert spline.evaluate(1.0, segment=0)[0] == 2
    assert spline.evaluate(np.nextafter(1.0, 0.0))[0] == pytest.approx(2)


def test_cubic_partition_of_unity_and_linear_reproduction():
    constant = Spline(3, [0.0, 2.0], [4], [5.0], [0.0], [[0] * 7])
    np.testing.assert_allclose(constant.evaluate(np.linspace(-1, 3, 41))[:, 0], 5.0)
    ramp = Spline(3, [0.0, 4.0], [4], [0.0], [1.0], [list(range(7))])
    t = np.linspace(0.0, 4.0, 33)
    np.testing.assert_allclose(ramp.evaluate(t)[:, 0], t + 1.0, atol=1e-12)


def test_evaluation_helpers_on_a_decoded_bundle():
    bundle = decode_bundle(encode_bundle(simple_bundle()))
    xi, u = reference_at(bundle, 0.3)
    assert xi.shape == (16,)
    assert u.shape == (4,)
    np.testing.assert_array_equal(np.concatenate([xi, u]), bundle.reference.evaluate(0.3))
    k = gains_at(bundle, 1.7)
    assert k.shape == (4, 16)
    np.testing.assert_array_equal(k.ravel(), bundle.gains.evaluate(1.7))
    assert load_mass_at(bundle, 0.99) == 0.02
    assert load_mass_at(bundle, 1.0) == 0.096
    with pytest.raises(InputError):
        gains_at(bundle, float("nan"))
    with pytest.raises(InputError):
        bundle.reference.evaluate([0.0, float("inf")])


def test_magic_and_header_size():
    data = encode_bundle(simple_bundle())
    assert data[:4] == MAGIC
    assert struct.unpack_from("<I", data, 8)[0] == len(data)


def test_spline_blocks_claiming_huge_tables_are_refused_before_allocation():
    head = struct.pack("<BBH", 3, 1, 1) + struct.pack("<dd", 0.0, 1.0)
    with pytest.raises(ProtocolError, match="exceed"):
        decode_spline(head + struct.pack("<H", 65535) + struct.pack("<ff", 0.0, 0.0))
    head = struct.pack("<BBH", 1, 100, 1) + struct.pack("<dd", 0.0, 1.0)
    with pytest.raises(ProtocolError, match="exceed"):
        decode_spline(head + struct.pack("<H", 60000) + bytes(800))


def test_protocol_never_imports_groundstation():
    code = (
        "import sys, drivers.protocol.bundle, drivers.protocol.gains, drivers.protocol.chunking;"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'groundstation'))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "[]"


@FAST
@given(splines(3, 5.0), st.lists(st.floats(-1.0, 6.0), min_size=1, max_size=20))
def test_scalar_and_vector_evaluation_agree(spline, times):
    scale = max(float(np.abs(spline.coefficients()).max()), 1.0)
    vector = spline.evaluate(np.array(times))
    scalar = np.array([spline.evaluate(t) for t in times])
    np.testing.assert_allclose(scalar, vector, rtol=0, atol=1e-12 * scale)
    for segment in range(spline.segments):
        left = np.array([spline.evaluate(t, segment=segment) for t in times])
        np.testing.assert_allclose(
            left, spline.evaluate(times, segment=segment), atol=1e-12 * scale
        )
