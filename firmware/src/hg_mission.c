/*
 * The two plan slots: the START verdict, the pending and the flying plan, the switch at the
 * agreed time (the rules of drivers/protocol/start.py and sim_bridge's firmware, header
 * hg_mission.h). A slot's decoded hg_bundle points into the slot's bytes, which cannot change
 * while it flies: the receiver refuses uploads into the flying slot. A borrowing plan's gains
 * point into the mission's borrowed_gains, written only at a switch to a borrowing plan
 * from one with its own gains; then only the new plan keeps a view of it.
 */
#include "hg_mission.h"

#include <math.h>
#include <string.h>

/* Text into a reason buffer, cut at HG_REASON_SIZE bytes; returns the new end. */
static size_t append(char *reason, size_t at, const char *text)
{
    while (*text != '\0' && at < HG_REASON_SIZE) {
        reason[at++] = *text++;
    }
    reason[at] = '\0';
    return at;
}

/* value >= 0 with two decimals, written by hand (printf's %f is too big for the drone). */
static size_t append_fixed2(char *reason, size_t at, double value)
{
    char digits[24];
    size_t n = 0;
    double hundredths = floor(value * 100.0 + 0.5);
    if (!(hundredths >= 0.0) || hundredths > 1e17) {
        return append(reason, at, "?");
    }
    do {
        double tenth = floor(hundredths / 10.0);
        digits[n++] = (char)('0' + (int)(hundredths - 10.0 * tenth));
        hundredths = tenth;
        if (n == 2) {
            digits[n++] = '.';
        }
    } while (hundredths > 0.0 || n < 4);
    while (n > 0 && at < HG_REASON_SIZE) {
        reason[at++] = digits[--n];
    }
    reason[at] = '\0';
    return at;
}

static size_t append_hex32(char *reason, size_t at, uint32_t value)
{
    static const char hex[] = "0123456789abcdef";
    char text[9];
    int i;
    for (i = 0; i < 8; ++i) {
        text[i] = hex[(value >> (28 - 4 * i)) & 15u];
    }
    text[8] = '\0';
    return append(reason, at, text);
}

static int outside(const hg_fence *f, double x, double y, double z)
{
    double m = f->margin;
    return x < f->min[0] - m || y < f->min[1] - m || x > f->max[0] + m || y > f->max[1] + m ||
           z > f->max[2] + m;
}

hg_status hg_mission_init(hg_mission *m, const hg_fence *fence, unsigned packet_size,
                          uint32_t max_length)
{
    hg_status status;
    if (m == NULL || fence == NULL) {
        return HG_ERR_NULL;
    }
    memset(m, 0, sizeof *m);
    status = hg_receiver_init(&m->receiver, packet_size, max_length, HG_ACK_EVERY);
    if (status != HG_OK) {
        return status;
    }
    m->fence = *fence;
    m->now = (double)NAN;
    m->pending = m->flying = -1;
    return HG_OK;
}

/* Slots whose bytes are no longer the verified ones lose their decoded view and their
 * pending start. */
static void forget_changed_slots(hg_mission *m)
{
    int slot;
    for (slot = 0; slot < HG_SLOTS; ++slot) {
        if (slot != m->flying && hg_receiver_status(&m->receiver, slot) != HG_UPLOAD_VERIFIED) {
            m->decoded[slot] = 0;
            if (m->pending == slot) {
                m->pending = -1;
            }
        }
    }
}

hg_packet hg_mission_feed(hg_mission *m, const uint8_t *packet, size_t length, uint8_t *reply,
                          size_t *reply_length)
{
    hg_packet kind;
    if (m == NULL) {
        if (reply_length != NULL) {
            *reply_length = 0;
        }
        return HG_PACKET_MALFORMED;
    }
    m->receiver.protected_slot = m->flying;
    kind = hg_receiver_feed(&m->receiver, packet, length, reply, reply_length);
    forget_changed_slots(m);
    return kind;
}

int hg_mission_load(hg_mission *m, int slot, const uint8_t *data, size_t length)
{
    hg_transfer *t;
    uint32_t held;
    const uint8_t *bytes;
    if (m == NULL || data == NULL || slot < 0 || slot >= HG_SLOTS || length < 1u ||
        length > m->receiver.max_length) {
        return HG_UPLOAD_REFUSED;
    }
    bytes = hg_receiver_verified(&m->receiver, slot, &held);
    if (bytes != NULL && held == length && memcmp(bytes, data, length) == 0) {
        return HG_UPLOAD_VERIFIED;
    }
    if (slot == m->flying) {
        return HG_UPLOAD_REFUSED;
    }
    t = &m->receiver.slot[slot];
    memcpy(t->data, data, length);
    t->length = (uint32_t)length;
    t->crc = hg_crc32(data, length);
    t->chunk_size = (uint16_t)(m->receiver.packet_size - HG_CHUNK_OVERHEAD);
    t->count = (uint16_t)((length + t->chunk_size - 1u) / t->chunk_size);
    t->received = t->count;
    t->unacknowledged = 0;
    t->tag = (uint8_t)(t->tag + 1u); /* a sender's transfer in this slot is not this one */
    t->status = HG_UPLOAD_VERIFIED;
    memset(t->have, 0xFF, sizeof t->have);
    m->decoded[slot] = 0;
    if (m->pending == slot) {
        m->pending = -1;
    }
    return HG_UPLOAD_VERIFIED;
}

/* Why the decoded plan of `slot` cannot fly from start_time (a status, the reason written),
 * or HG_START_ACCEPTED. */
static hg_start_status check_plan(const hg_mission *m, const hg_bundle *plan, double start_time,
                                  char *reason)
{
    double duration = plan->header.duration;
    long samples, i;
    float xi[HG_STATES], u[HG_INPUTS];
    if (!isnan(m->now) && start_time + duration <= m->now) {
        append_fixed2(reason, append(reason, 0, "ends before now by "),
                      m->now - (start_time + duration));
        append(reason, strlen(reason), " s");
        return HG_START_EXPIRED;
    }
    samples = (long)(duration / HG_PLAN_CHECK_STEP) + 1;
    samples = samples < 2 ? 2 : samples;
    for (i = 0; i < samples; ++i) {
        /* numpy.linspace(0, T, samples): i * step, the last one T itself */
        double t = i == samples - 1 ? duration : (double)i * (duration / (double)(samples - 1));
        int k, finite = 1;
        hg_reference_at(plan, t, xi, u);
        for (k = 0; k < HG_STATES; ++k) {
            finite = finite && isfinite(xi[k]);
        }
        if (!finite) {
            append_fixed2(reason, append(reason, 0, "not finite at t="), t);
            append(reason, strlen(reason), " s");
            return HG_START_UNFLYABLE;
        }
        if (outside(&m->fence, (double)xi[0], (double)xi[1], (double)xi[2])) {
            append_fixed2(reason, append(reason, 0, "geofence at t="), t);
            append(reason, strlen(reason), " s");
            return HG_START_GEOFENCE;
        }
    }
    return HG_START_ACCEPTED;
}

/* The gains of a borrowing bundle are gone (to be attached again at its next switch). */
static void detach_gains(hg_bundle *bundle)
{
    memset(&bundle->gains, 0, sizeof bundle->gains);
    bundle->gain_offset = 0.0;
}

/* Why the flying plan cannot lend its gains to a borrowing plan (a reason), or NULL. */
static const char *cannot_lend(const hg_mission *m)
{
    const hg_bundle *flying = m->flying < 0 ? NULL : &m->bundle[m->flying];
    if (flying == NULL || flying->gains.segments == 0) {
        return "no plan to borrow gains"; /* (a flying plan has gains: its own or borrowed) */
    }
    if (!flying->borrows_gains && flying->gain_block_size > HG_MAX_GAIN_BLOCK) {
        return "gains too large to borrow";
    }
    return NULL;
}

/* The flying plan's gains attached to the borrowing plan of `slot`, which flies from
 * `start` [s, drone clock]: the flying plan's own gain block copied into borrowed_gains and
 * decoded there, offset start - flying_start; or the flying plan's borrowed view passed on,
 * its offset plus start - flying_start. Every other borrowing plan loses its gains (the
 * buffer is this plan's now). 0: nothing attached (no plan to lend them). */
static int borrow_gains(hg_mission *m, int slot, double start)
{
    hg_bundle *plan = &m->bundle[slot];
    const hg_bundle *flying;
    double offset;
    int other;
    if (cannot_lend(m) != NULL) {
        return 0;
    }
    flying = &m->bundle[m->flying];
    offset = start - m->flying_start + flying->gain_offset;
    if (!isfinite(offset)) {
        return 0; /* start times ~1e308 apart: not the drone clock's */
    }
    if (!flying->borrows_gains) {
        memcpy(m->borrowed_gains, flying->gain_block, flying->gain_block_size);
        if (hg_spline_decode(m->borrowed_gains, flying->gain_block_size, HG_GAIN_CHANNELS,
                             &plan->gains) != HG_OK) {
            return 0; /* not met: the same bytes decoded when the flying plan started */
        }
    } else if (flying != plan) {
        plan->gains = flying->gains;
    }
    plan->gain_offset = offset;
    for (other = 0; other < HG_SLOTS; ++other) {
        if (other != slot && m->bundle[other].borrows_gains) {
            detach_gains(&m->bundle[other]);
        }
    }
    return 1;
}

hg_start_status hg_mission_start(hg_mission *m, int slot, uint32_t crc, double start_time,
                                 char reason[HG_REASON_SIZE + 1])
{
    uint32_t length;
    const uint8_t *bytes;
    hg_start_status verdict;
    reason[0] = '\0';
    if (m == NULL || slot < 0 || slot >= HG_SLOTS || !isfinite(start_time)) {
        append(reason, 0, "bad start request");
        return HG_START_UNFLYABLE;
    }
    bytes = hg_receiver_verified(&m->receiver, slot, &length);
    if (bytes == NULL) {
        append(reason, 0, "upload not verified");
        return HG_START_NOT_VERIFIED;
    }
    if (m->receiver.slot[slot].crc != crc) {
        append_hex32(reason, append(reason, 0, "slot holds crc "), m->receiver.slot[slot].crc);
        return HG_START_CRC_DIFFERS;
    }
    if (!m->decoded[slot]) { /* the flying slot's bytes are decoded and cannot change */
        hg_status status = hg_bundle_decode(bytes, length, &m->bundle[slot]);
        if (status != HG_OK) {
            append(reason, 0, hg_status_name(status));
            return HG_START_INVALID_BUNDLE;
        }
        m->decoded[slot] = 1;
    }
    verdict = check_plan(m, &m->bundle[slot], start_time, reason);
    if (verdict != HG_START_ACCEPTED) {
        return verdict;
    }
    if (m->bundle[slot].borrows_gains) {
        const char *why = cannot_lend(m);
        if (why != NULL) {
            append(reason, 0, why);
            return HG_START_UNFLYABLE;
        }
        if (slot != m->flying) { /* gains of an earlier flight, not those it will fly */
            detach_gains(&m->bundle[slot]);
        }
    }
    m->pending_start = start_time;
    m->pending = (int8_t)slot;
    return HG_START_ACCEPTED;
}

int hg_mission_switch(hg_mission *m, double now)
{
    if (m == NULL || m->pending < 0 || !(now >= m->pending_start)) {
        return 0;
    }
    if (m->bundle[m->pending].borrows_gains &&
        !borrow_gains(m, m->pending, m->pending_start)) {
        m->pending = -1; /* no plan flies to lend it gains: it cannot fly */
        return 0;
    }
    m->flying_start = m->pending_start;
    m->flying = m->pending;
    m->pending = -1;
    return 1;
}

void hg_mission_cancel(hg_mission *m, int slot)
{
    if (m != NULL && m->pending >= 0 && m->pending == slot) {
        m->pending = -1;
    }
}

void hg_mission_abandon(hg_mission *m)
{
    if (m != NULL) {
        m->pending = m->flying = -1;
    }
}

void hg_mission_finish(hg_mission *m)
{
    if (m != NULL) {
        m->flying = -1;
    }
}

const hg_bundle *hg_mission_flying(const hg_mission *m, double *start_time)
{
    if (m == NULL || m->flying < 0) {
        return NULL;
    }
    if (start_time != NULL) {
        *start_time = m->flying_start;
    }
    return &m->bundle[m->flying];
}

const hg_bundle *hg_mission_pending(const hg_mission *m, double *start_time)
{
    if (m == NULL || m->pending < 0) {
        return NULL;
    }
    if (start_time != NULL) {
        *start_time = m->pending_start;
    }
    return &m->bundle[m->pending];
}

int hg_mission_flying_slot(const hg_mission *m)
{
    return m == NULL ? -1 : m->flying;
}

int hg_mission_pending_slot(const hg_mission *m)
{
    return m == NULL ? -1 : m->pending;
}

const hg_bundle *hg_mission_bundle(const hg_mission *m, int slot)
{
    if (m == NULL || slot < 0 || slot >= HG_SLOTS || !m->decoded[slot]) {
        return NULL;
    }
    return &m->bundle[slot];
}

size_t hg_sizeof(int which)
{
    switch (which) {
    case HG_STRUCT_BUNDLE:
        return sizeof(hg_bundle);
    case HG_STRUCT_HEADER:
        return sizeof(hg_header);
    case HG_STRUCT_LIMITS:
        return sizeof(hg_limits);
    case HG_STRUCT_TRACKING:
        return sizeof(hg_tracking);
    case HG_STRUCT_RECEIVER:
        return sizeof(hg_receiver);
    case HG_STRUCT_MISSION:
        return sizeof(hg_mission);
    case HG_STRUCT_APP:
        return sizeof(hg_app);
    case HG_STRUCT_FENCE:
        return sizeof(hg_fence);
    case HG_STRUCT_SUPERVISOR:
        return sizeof(hg_supervisor);
    case HG_STRUCT_SUPERVISOR_CONFIG:
        return sizeof(hg_supervisor_config);
    case HG_STRUCT_FLIGHT_INPUT:
        return sizeof(hg_flight_input);
    case HG_STRUCT_SETPOINT:
        return sizeof(hg_setpoint);
    case HG_STRUCT_SHIFT:
        return sizeof(hg_shift);
    default:
        return 0;
    }
}
