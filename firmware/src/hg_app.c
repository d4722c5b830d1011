/*
 * The CRTP app channel of the mission app: the chunked upload and the commands of
 * drivers/crazyflie/commands.py (layouts in its module docstring), parsed by hand from the
 * little-endian bytes as drivers/crazyflie/commands.py's decode_command does.
 */
#include "hg_mission.h"

#include <math.h>
#include <string.h>

enum {
    APP_PACKET = 30,
    CHUNKING_NIBBLE = HG_UPLOAD_VERSION,
    COMMAND_NIBBLE = 0xA,
    TIME = 0xA1,
    START = 0xA2,
    SHIFT = 0xA3,
    VERSION = 0xA4,
    START_SIZE = 15,
    SHIFT_SIZE = 19
};

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

static uint64_t get_u64(const uint8_t *p)
{
    return (uint64_t)get_u32(p) | ((uint64_t)get_u32(p + 4) << 32);
}

static float get_f32(const uint8_t *p)
{
    uint32_t bits = get_u32(p);
    float value;
    memcpy(&value, &bits, sizeof value);
    return value;
}

hg_status hg_app_init(hg_app *app, const hg_fence *fence)
{
    hg_status status;
    if (app == NULL) {
        return HG_ERR_NULL;
    }
    memset(app, 0, sizeof *app);
    status = hg_mission_init(&app->mission, fence, APP_PACKET, HG_MAX_BUNDLE_SIZE);
    return status;
}

const hg_shift_command *hg_app_shift(const hg_app *app)
{
    return app == NULL ? NULL : &app->shift;
}

/* START: slot (u8), CRC-32 (u32), start time (u64 us); the reply: START, seq, status,
 * reason. A repeat of the last request gets the last reply. */
static size_t start(hg_app *app, const uint8_t *packet, uint8_t *reply)
{
    char reason[HG_REASON_SIZE + 1];
    size_t size;
    hg_start_status verdict;
    if (app->last_reply_length > 0 && memcmp(app->last_start, packet, START_SIZE) == 0) {
        memcpy(reply, app->last_reply, app->last_reply_length);
        return app->last_reply_length;
    }
    verdict = hg_mission_start(&app->mission, packet[2], get_u32(packet + 3),
                               (double)get_u64(packet + 7) * 1e-6, reason);
    reply[0] = START;
    reply[1] = packet[1];
    reply[2] = (uint8_t)verdict;
    size = strlen(reason);
    memcpy(reply + 3, reason, size);
    size += 3;
    memcpy(app->last_start, packet, START_SIZE);
    memcpy(app->last_reply, reply, size);
    app->last_reply_length = (uint8_t)size;
    return size;
}

hg_app_event hg_app_handle(hg_app *app, const uint8_t *packet, size_t length,
                           uint64_t clock_us, uint8_t reply[30], size_t *reply_length)
{
    unsigned kind;
    int i;
    if (reply_length != NULL) {
        *reply_length = 0;
    }
    if (app == NULL || reply == NULL || reply_length == NULL || packet == NULL || length == 0) {
        return HG_APP_MALFORMED;
    }
    if (packet[0] >> 4 != COMMAND_NIBBLE) {
        if (app->mission.receiver.packet_size > HG_APP_REPLY_SIZE) {
            return HG_APP_MALFORMED; /* its ACKs would not fit the app channel's reply */
        }
        switch (hg_mission_feed(&app->mission, packet, length, reply, reply_length)) {
        case HG_PACKET_CORRUPTED:
            return HG_APP_CORRUPTED;
        case HG_PACKET_MALFORMED:
            return HG_APP_MALFORMED;
        default:
            return HG_APP_UPLOAD;
        }
    }
    kind = packet[0];
    if ((kind == TIME || kind == VERSION) && length == 2) {
        reply[0] = (uint8_t)kind;
        reply[1] = packet[1];
        if (kind == VERSION) {
            reply[2] = HG_COMMANDS_VERSION;
            reply[3] = HG_UPLOAD_VERSION;
            reply[4] = HG_FORMAT_VERSION;
            reply[5] = HG_SLOTS;
            *reply_length = 6;
            return HG_APP_VERSION;
        }
        for (i = 0; i < 8; ++i) {
            reply[2 + i] = (uint8_t)((clock_us >> (8 * i)) & 0xFFu);
        }
        *reply_length = 10;
        return HG_APP_TIME;
    }
    if (kind == START && length == START_SIZE && packet[2] < HG_SLOTS) {
        int again = app->last_reply_length > 0 && memcmp(app->last_start, packet, START_SIZE) == 0;
        *reply_length = start(app, packet, reply);
        return again ? HG_APP_START_AGAIN : HG_APP_START;
    }
    if (kind == SHIFT && length == SHIFT_SIZE && packet[18] <= 1) {
        float shift[3];
        for (i = 0; i < 3; ++i) {
            shift[i] = get_f32(packet + 6 + 4 * i);
            if (!isfinite(shift[i])) {
                return HG_APP_MALFORMED;
            }
        }
        memcpy(app->shift.shift, shift, sizeof shift);
        app->shift.plan_id = get_u32(packet + 2);
        app->shift.unloaded = packet[18];
        return HG_APP_SHIFT;
    }
    return HG_APP_MALFORMED;
}
