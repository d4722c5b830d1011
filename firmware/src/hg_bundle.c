/*
 * The mission bundle (format 4): decoding and evaluation of its splines at plan time; a
 * bundle without a gain block (G = 0) borrows its gains (hg_core.h, hg_mission_switch).
 *
 * Byte layout and rules: drivers/protocol/bundle.py (header, blocks, CRC) and
 * drivers/protocol/spline.py (spline blocks, evaluation rule). Everything little-endian.
 */
#include "hg_core.h"

#include <float.h>
#include <math.h>
#include <string.h>

/* The wire's floats are IEEE 754 binary32 and binary64, stored with the integers' byte order
 * (true of x86-64 and of Cortex-M). */
typedef char hg_float_is_binary32[(sizeof(float) == 4 && FLT_MANT_DIG == 24) ? 1 : -1];
typedef char hg_double_is_binary64[(sizeof(double) == 8 && DBL_MANT_DIG == 53) ? 1 : -1];

static uint16_t load_u16(const uint8_t *p)
{
    return (uint16_t)((unsigned)p[0] | ((unsigned)p[1] << 8));
}

static uint32_t load_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

static float load_f32(const uint8_t *p)
{
    uint32_t bits = load_u32(p);
    float value;
    memcpy(&value, &bits, sizeof value);
    return value;
}

static double load_f64(const uint8_t *p)
{
    uint64_t bits = (uint64_t)load_u32(p) | ((uint64_t)load_u32(p + 4) << 32);
    double value;
    memcpy(&value, &bits, sizeof value);
    return value;
}

/* A cursor over bytes that never moves past their end. */
typedef struct reader {
    const uint8_t *next;
    size_t left;
} reader;

/* The next `count` bytes, or NULL if fewer are left. */
static const uint8_t *take(reader *r, size_t count)
{
    const uint8_t *at = r->next;
    if (count > r->left) {
        return NULL;
    }
    r->next += count;
    r->left -= count;
    return at;
}

static double break_at(const hg_spline *s, unsigned index)
{
    return load_f64(s->breaks + 8u * index);
}

static unsigned pieces_at(const hg_spline *s, unsigned segment)
{
    return load_u16(s->pieces + 2u * segment);
}

/* Code k of channel c, sign-extended (without relying on the conversion of out-of-range
 * values to signed types, which C99 leaves to the implementation). */
static long code_at(const hg_spline *s, unsigned c, uint32_t k)
{
    long raw;
    if (s->code_width[c] == 1) {
        raw = s->codes[c][k];
        return raw >= 128 ? raw - 256 : raw;
    }
    raw = load_u16(s->codes[c] + 2u * k);
    return raw >= 32768 ? raw - 65536 : raw;
}

/* The checks of drivers.protocol.spline.Spline on a block already read. */
static hg_status check_spline(const hg_spline *s)
{
    unsigned i, c;
    uint32_t k;
    double previous = 0.0;
    for (i = 0; i <= s->segments; ++i) {
        double b = break_at(s, i);
        if (!isfinite(b) || (i > 0 && !(b > previous))) {
            return HG_ERR_BREAKS;
        }
        previous = b;
    }
    for (i = 0; i < s->segments; ++i) {
        if (pieces_at(s, i) == 0) {
            return HG_ERR_PIECES;
        }
    }
    for (c = 0; c < s->channels; ++c) {
        if (!isfinite(s->offset[c]) || !isfinite(s->scale[c]) || s->scale[c] < 0.0f) {
            return HG_ERR_CHANNEL_VALUE;
        }
    }
    for (c = 0; c < s->channels; ++c) {
        long low = 0, high = 0;
        double ends[2];
        if (s->codes[c] == NULL) {
            continue; /* the coefficient is the offset, a finite float32 */
        }
        for (k = 0; k < s->width; ++k) {
            long code = code_at(s, c, k);
            low = code < low ? code : low;
            high = code > high ? code : high;
        }
        /* in double, as the station computes coefficients; monotonic in the code */
        ends[0] = (double)s->offset[c] + (double)s->scale[c] * (double)low;
        ends[1] = (double)s->offset[c] + (double)s->scale[c] * (double)high;
        if (!(fabs(ends[0]) <= (double)FLT_MAX) || !(fabs(ends[1]) <= (double)FLT_MAX)) {
            return HG_ERR_OVERFLOW;
        }
    }
    return HG_OK;
}

/* Read one spline block that must fill `size` bytes exactly (read_spline, decode_spline). */
static hg_status read_spline(const uint8_t *block, size_t size, unsigned expected_channels,
                             hg_spline *s)
{
    reader r;
    const uint8_t *at;
    uint64_t width = 0;
    unsigned i, c;
    r.next = block;
    r.left = size;
    at = take(&r, 4);
    if (at == NULL) {
        return HG_ERR_BLOCK_TRUNCATED;
    }
    s->degree = at[0];
    s->channels = at[1];
    s->segments = load_u16(at + 2);
    if (s->degree != 1 && s->degree != 3) {
        return HG_ERR_DEGREE;
    }
    if (s->channels == 0 || s->segments == 0) {
        return HG_ERR_EMPTY;
    }
    s->breaks = take(&r, 8u * ((size_t)s->segments + 1u));
    s->pieces = s->breaks == NULL ? NULL : take(&r, 2u * (size_t)s->segments);
    if (s->pieces == NULL) {
        return HG_ERR_BLOCK_TRUNCATED;
    }
    for (i = 0; i < s->segments; ++i) {
        width += pieces_at(s, i);
    }
    width += (uint64_t)s->degree * s->segments;
    if (width > HG_MAX_WIDTH || width * s->channels > HG_MAX_CODES) {
        return HG_ERR_TOO_LARGE;
    }
    s->width = (uint32_t)width;
    if (s->channels != expected_channels) {
        return HG_ERR_CHANNELS;
    }
    for (c = 0; c < s->channels; ++c) {
        float scale;
        at = take(&r, 8);
        if (at == NULL) {
            return HG_ERR_BLOCK_TRUNCATED;
        }
        s->offset[c] = load_f32(at) + 0.0f; /* -0 reads as +0, as in the station */
        scale = load_f32(at + 4);
        s->scale[c] = 0.0f;
        s->codes[c] = NULL;
        s->code_width[c] = 0;
        if (isnan(scale) || scale != 0.0f) {
            at = take(&r, 1);
            if (at == NULL) {
                return HG_ERR_BLOCK_TRUNCATED;
            }
            if (at[0] != 1 && at[0] != 2) {
                return HG_ERR_CODE_WIDTH;
            }
            s->code_width[c] = at[0];
            s->scale[c] = scale;
            s->codes[c] = take(&r, (size_t)at[0] * s->width);
            if (s->codes[c] == NULL) {
                return HG_ERR_BLOCK_TRUNCATED;
            }
        }
    }
    if (r.left != 0) {
        return HG_ERR_BLOCK_TRAILING;
    }
    return check_spline(s);
}

hg_status hg_spline_decode(const uint8_t *block, size_t size, unsigned channels,
                           hg_spline *out)
{
    hg_status status;
    if (out == NULL) {
        return HG_ERR_NULL;
    }
    memset(out, 0, sizeof *out);
    if (block == NULL) {
        return HG_ERR_NULL;
    }
    if (channels > HG_GAIN_CHANNELS) {
        return HG_ERR_CHANNELS;
    }
    status = read_spline(block, size, channels, out);
    if (status != HG_OK) {
        memset(out, 0, sizeof *out);
    }
    return status;
}

static int spans(const hg_spline *s, double duration)
{
    return break_at(s, 0) == 0.0 && break_at(s, s->segments) == duration;
}

/* The checks of drivers.protocol.bundle.Bundle on the header's numbers. */
static hg_status check_header(const hg_header *h)
{
    const double numbers[5] = {h->start_time, h->duration, h->switch_time,
                               h->load_mass_before, h->load_mass_after};
    unsigned i;
    for (i = 0; i < 5; ++i) {
        if (!isfinite(numbers[i])) {
            return HG_ERR_HEADER_VALUE;
        }
    }
    if (!(h->duration > 0.0)) {
        return HG_ERR_HEADER_VALUE;
    }
    for (i = 0; i < 3; ++i) {
        if (!isfinite(h->carried_shift[i]) ||
            fabs(h->carried_shift[i]) > HG_CARRIED_SHIFT_LIMIT) {
            return HG_ERR_HEADER_VALUE;
        }
    }
    if (!(h->switch_time >= 0.0 && h->switch_time <= h->duration)) {
        return HG_ERR_HEADER_VALUE;
    }
    if (h->load_mass_before < 0.0 || h->load_mass_after < 0.0) {
        return HG_ERR_HEADER_VALUE;
    }
    return HG_OK;
}

static void read_header(const uint8_t *data, hg_header *h)
{
    unsigned i;
    h->plan_id = load_u32(data + 20);
    h->start_time = load_f64(data + 24) + 0.0;
    h->duration = load_f64(data + 32) + 0.0;
    h->switch_time = load_f64(data + 40) + 0.0;
    h->load_mass_before = load_f64(data + 48) + 0.0;
    h->load_mass_after = load_f64(data + 56) + 0.0;
    for (i = 0; i < 3; ++i) {
        h->carried_shift[i] = load_f64(data + 64 + 8 * i) + 0.0;
    }
}

static hg_status decode(const uint8_t *data, size_t length, hg_bundle *out)
{
    uint32_t total, reference_size, gain_size;
    hg_status status;
    if (length < HG_MIN_SIZE) {
        return HG_ERR_SHORT;
    }
    if (memcmp(data, "HGMB", 4) != 0) {
        return HG_ERR_MAGIC;
    }
    if (load_u16(data + 4) != HG_FORMAT_VERSION) {
        return HG_ERR_VERSION;
    }
    if (load_u16(data + 6) != HG_HEADER_SIZE) {
        return HG_ERR_HEADER_LENGTH;
    }
    total = load_u32(data + 8);
    if (total > length) {
        return HG_ERR_TRUNCATED;
    }
    if (total < length) {
        return HG_ERR_TRAILING;
    }
    if (hg_crc32(data, length - HG_CRC_SIZE) != load_u32(data + length - HG_CRC_SIZE)) {
        return HG_ERR_CRC;
    }
    reference_size = load_u32(data + 12);
    gain_size = load_u32(data + 16);
    if ((uint64_t)HG_HEADER_SIZE + reference_size + gain_size + HG_CRC_SIZE != total) {
        return HG_ERR_BLOCK_LENGTHS;
    }
    status = read_spline(data + HG_HEADER_SIZE, reference_size, HG_REFERENCE_CHANNELS,
                         &out->reference);
    if (status != HG_OK) {
        return status;
    }
    if (gain_size == 0) {
        out->borrows_gains = 1; /* no gain view until a switch attaches borrowed gains */
    } else {
        out->gain_block = data + HG_HEADER_SIZE + reference_size;
        out->gain_block_size = gain_size;
        status = read_spline(out->gain_block, gain_size, HG_GAIN_CHANNELS, &out->gains);
        if (status != HG_OK) {
            return status;
        }
    }
    read_header(data, &out->header);
    status = check_header(&out->header);
    if (status != HG_OK) {
        return status;
    }
    if (!spans(&out->reference, out->header.duration) ||
        (!out->borrows_gains && !spans(&out->gains, out->header.duration))) {
        return HG_ERR_SPAN;
    }
    return HG_OK;
}

hg_status hg_bundle_decode(const uint8_t *data, size_t length, hg_bundle *out)
{
    hg_status status;
    if (out == NULL) {
        return HG_ERR_NULL;
    }
    memset(out, 0, sizeof *out);
    if (data == NULL) {
        return HG_ERR_NULL;
    }
    status = decode(data, length, out);
    if (status != HG_OK) {
        memset(out, 0, sizeof *out);
    }
    return status;
}

const hg_header *hg_bundle_header(const hg_bundle *bundle)
{
    return bundle == NULL ? NULL : &bundle->header;
}

int hg_bundle_borrows_gains(const hg_bundle *bundle)
{
    return bundle != NULL && bundle->borrows_gains;
}

hg_status hg_bundle_gain_offset(const hg_bundle *bundle, double *offset)
{
    if (bundle == NULL || offset == NULL) {
        return HG_ERR_NULL;
    }
    if (bundle->gains.segments == 0) {
        return HG_ERR_EMPTY;
    }
    *offset = bundle->gain_offset;
    return HG_OK;
}

/* Weights w_j(u) of the degree + 1 coefficients of one piece (spline.py, step 4). */
static void basis_weights(unsigned degree, float u, float w[4])
{
    const float sixth = 1.0f / 6.0f;
    float u2, u3, rest;
    if (degree == 1) {
        w[0] = 1.0f - u;
        w[1] = u;
        return;
    }
    u2 = u * u;
    u3 = u2 * u;
    rest = 1.0f - u;
    w[0] = rest * rest * rest * sixth;
    w[1] = (3.0f * u3 - 6.0f * u2 + 4.0f) * sixth;
    w[2] = (-3.0f * u3 + 3.0f * u2 + 3.0f * u + 1.0f) * sixth;
    w[3] = u3 * sixth;
}

/* The channels of `s` at plan time t (finite) by the evaluation rule of spline.py:
 * t clamped to [b_0, b_S]; the segment of the last break <= t, capped at S - 1;
 * x = (t - b_s) / (b_{s+1} - b_s) n_s, piece min(floor x, n_s - 1), u = x - piece.
 * Segment choice, x and the piece are double (as the station's); weights and sums float. */
static void evaluate(const hg_spline *s, double t, float *out)
{
    unsigned low = 0, high = (unsigned)s->segments + 1u, segment, n, r, j, c;
    double lower, upper, x, whole, local;
    uint32_t first = 0;
    long piece;
    float w[4];
    lower = break_at(s, 0);
    upper = break_at(s, s->segments);
    t = lower > t ? lower : t;
    t = upper < t ? upper : t;
    while (low < high) { /* bisect right: the first break > t */
        unsigned middle = low + (high - low) / 2u;
        if (t < break_at(s, middle)) {
            high = middle;
        } else {
            low = middle + 1u;
        }
    }
    segment = low == 0 ? 0u : low - 1u;
    segment = segment > s->segments - 1u ? s->segments - 1u : segment;
    lower = break_at(s, segment);
    upper = break_at(s, segment + 1u);
    n = pieces_at(s, segment);
    local = lower > t ? lower : t;
    local = upper < local ? upper : local;
    x = (local - lower) / (upper - lower) * (double)n;
    whole = floor(x);
    piece = whole < 0.0 ? 0 : (whole > (double)(n - 1u) ? (long)(n - 1u) : (long)whole);
    local = x - (double)piece;
    local = local < 0.0 ? 0.0 : (local > 1.0 ? 1.0 : local);
    basis_weights(s->degree, (float)local, w);
    for (r = 0; r < segment; ++r) {
        first += pieces_at(s, r) + s->degree;
    }
    first += (uint32_t)piece;
    for (c = 0; c < s->channels; ++c) {
        float value = 0.0f;
        if (s->codes[c] == NULL) {
            out[c] = s->offset[c];
            continue;
        }
        for (j = 0; j <= s->degree; ++j) {
            float code = (float)code_at(s, c, first + j);
            value += w[j] * (s->offset[c] + s->scale[c] * code);
        }
        out[c] = value;
    }
}

/* Whether the bundle can be evaluated at t: decoded (its reference is there), and with
 * gains (its own or attached borrowed ones) if `gains` is nonzero. */
static hg_status ready(const hg_bundle *bundle, double t, int gains)
{
    if (bundle == NULL) {
        return HG_ERR_NULL;
    }
    if (bundle->reference.segments == 0 || (gains && bundle->gains.segments == 0)) {
        return HG_ERR_EMPTY;
    }
    return isfinite(t) ? HG_OK : HG_ERR_TIME;
}

hg_status hg_reference_at(const hg_bundle *bundle, double t, float xi[HG_STATES],
                          float u[HG_INPUTS])
{
    float values[HG_REFERENCE_CHANNELS];
    hg_status status = ready(bundle, t, 0);
    if (status == HG_OK && (xi == NULL || u == NULL)) {
        status = HG_ERR_NULL;
    }
    if (status != HG_OK) {
        return status;
    }
    evaluate(&bundle->reference, t, values);
    memcpy(xi, values, sizeof(float) * HG_STATES);
    memcpy(u, values + HG_STATES, sizeof(float) * HG_INPUTS);
    return HG_OK;
}

hg_status hg_gains_at(const hg_bundle *bundle, double t, float gain[HG_GAIN_CHANNELS])
{
    hg_status status = ready(bundle, t, 1);
    if (status == HG_OK && gain == NULL) {
        status = HG_ERR_NULL;
    }
    if (status == HG_OK && isnan(t + bundle->gain_offset)) {
        status = HG_ERR_TIME; /* an offset that is not a number (beyond +-inf it clamps) */
    }
    if (status == HG_OK) {
        evaluate(&bundle->gains, t + bundle->gain_offset, gain);
    }
    return status;
}

hg_status hg_load_mass_at(const hg_bundle *bundle, double t, double *mass)
{
    hg_status status = ready(bundle, t, 0);
    if (status == HG_OK && mass == NULL) {
        status = HG_ERR_NULL;
    }
    if (status == HG_OK) {
        const hg_header *h = &bundle->header;
        *mass = t >= h->switch_time ? h->load_mass_after : h->load_mass_before;
    }
    return status;
}

const char *hg_status_name(int status)
{
    static const char *const names[HG_STATUS_COUNT] = {
        "ok",
        "null pointer",
        "shorter than 92 bytes",
        "wrong magic",
        "unknown format version",
        "wrong header length",
        "truncated",
        "trailing bytes",
        "CRC mismatch",
        "block lengths do not fill",
        "spline block truncated",
        "spline block trailing bytes",
        "unknown spline degree",
        "zero channels or segments",
        "wrong channel count",
        "spline beyond size limits",
        "breaks not increasing",
        "segment with zero pieces",
        "unknown code width",
        "bad offset or scale",
        "coefficient overflows f32",
        "header value out of range",
        "spline span is not [0, T]",
        "plan time not finite",
        "input not finite",
    };
    if (status < 0 || status >= HG_STATUS_COUNT) {
        return "unknown status";
    }
    return names[status];
}
