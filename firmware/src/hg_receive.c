/*
 * The receiving side of the chunked upload: packets in, ACKs out, two slots of reassembled
 * bytes. The rules are drivers/protocol/chunking.py's ChunkReceiver (layout in its module
 * docstring), written here by hand for a drone without heap: the slots' buffers are fixed
 * arrays of HG_MAX_BUNDLE_SIZE bytes inside the hg_receiver the caller owns.
 */
#include "hg_mission.h"

#include <string.h>

enum { KIND_BEGIN = 1, KIND_DATA = 2, KIND_QUERY = 3, KIND_ACK = 4 };
enum { HEADER = 4, CHECK = 2, BEGIN_FIELDS = 10, MAX_CHUNK_COUNT = 65535 };

uint16_t hg_crc16(const uint8_t *data, size_t length)
{
    unsigned crc = 0xFFFFu;
    size_t i;
    int bit;
    if (data == NULL) {
        return 0xFFFFu;
    }
    for (i = 0; i < length; ++i) {
        crc ^= (unsigned)data[i] << 8;
        for (bit = 0; bit < 8; ++bit) {
            crc = (crc & 0x8000u) ? ((crc << 1) ^ 0x1021u) : (crc << 1);
            crc &= 0xFFFFu;
        }
    }
    return (uint16_t)crc;
}

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)((unsigned)p[0] | ((unsigned)p[1] << 8));
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

static void put_u16(uint8_t *p, unsigned value)
{
    p[0] = (uint8_t)(value & 0xFFu);
    p[1] = (uint8_t)((value >> 8) & 0xFFu);
}

static int has_chunk(const hg_transfer *t, unsigned seq)
{
    return (t->have[seq >> 3] >> (seq & 7u)) & 1u;
}

static unsigned next_missing(const hg_transfer *t)
{
    unsigned seq;
    for (seq = 0; seq < t->count; ++seq) {
        if (!has_chunk(t, seq)) {
            return seq;
        }
    }
    return t->count;
}

static unsigned chunk_length(const hg_transfer *t, unsigned seq)
{
    uint32_t start = (uint32_t)seq * t->chunk_size;
    uint32_t left = t->length - start;
    return left < t->chunk_size ? (unsigned)left : t->chunk_size;
}

/* An ACK of (slot, tag) with `status`, next missing `next` and `bitmap_bits` bits of `t`'s
 * chunks after it (t NULL: no bitmap); returns its length. */
static size_t write_ack(const hg_receiver *rx, unsigned slot, unsigned tag, unsigned status,
                        const hg_transfer *t, uint8_t *reply)
{
    size_t size = HEADER + 1u;
    unsigned next = 0;
    reply[0] = (uint8_t)(HG_UPLOAD_VERSION << 4 | slot << 3 | KIND_ACK);
    reply[1] = (uint8_t)tag;
    reply[4] = (uint8_t)status;
    if (t != NULL) {
        unsigned bits = 8u * (rx->packet_size - HG_CHUNK_OVERHEAD - 1u);
        unsigned i;
        next = next_missing(t);
        for (i = 0; i < bits && next + 1u + i < t->count; ++i) {
            if (i % 8u == 0) {
                reply[size++] = 0;
            }
            if (has_chunk(t, next + 1u + i)) {
                reply[size - 1u] = (uint8_t)(reply[size - 1u] | (1u << (i % 8u)));
            }
        }
    }
    put_u16(reply + 2, next);
    put_u16(reply + size, hg_crc16(reply, size));
    return size + CHECK;
}

static size_t ack(hg_receiver *rx, unsigned slot, uint8_t *reply)
{
    hg_transfer *t = &rx->slot[slot];
    t->unacknowledged = 0;
    return write_ack(rx, slot, t->tag, t->status, t, reply);
}

hg_status hg_receiver_init(hg_receiver *rx, unsigned packet_size, uint32_t max_length,
                           unsigned ack_every)
{
    int slot;
    if (rx == NULL) {
        return HG_ERR_NULL;
    }
    if (packet_size < HG_MIN_PACKET || packet_size > HG_MAX_PACKET || max_length < 1u ||
        max_length > HG_MAX_BUNDLE_SIZE || ack_every < 1u || ack_every > 0xFFFFu) {
        return HG_ERR_HEADER_VALUE;
    }
    memset(rx, 0, sizeof *rx);
    for (slot = 0; slot < HG_SLOTS; ++slot) {
        rx->slot[slot].status = HG_UPLOAD_NONE;
    }
    rx->packet_size = (uint16_t)packet_size;
    rx->max_length = max_length;
    rx->ack_every = (uint16_t)ack_every;
    rx->protected_slot = -1;
    return HG_OK;
}

static hg_packet begin(hg_receiver *rx, unsigned slot, unsigned tag, const uint8_t *body,
                       uint8_t *reply, size_t *reply_length)
{
    uint32_t length = get_u32(body), crc = get_u32(body + 4);
    unsigned chunk_size = get_u16(body + 8);
    hg_transfer *t = &rx->slot[slot];
    if ((int)slot == rx->protected_slot || length > rx->max_length ||
        chunk_size != rx->packet_size - HG_CHUNK_OVERHEAD) {
        *reply_length = write_ack(rx, slot, tag, HG_UPLOAD_REFUSED, NULL, reply);
        return HG_PACKET_BEGIN;
    }
    if (t->status == HG_UPLOAD_NONE || t->tag != tag || t->length != length || t->crc != crc ||
        t->chunk_size != chunk_size) {
        memset(t->have, 0, sizeof t->have);
        t->length = length;
        t->crc = crc;
        t->chunk_size = (uint16_t)chunk_size;
        t->count = (uint16_t)((length + chunk_size - 1u) / chunk_size);
        t->received = 0;
        t->unacknowledged = 0;
        t->tag = (uint8_t)tag;
        t->status = HG_UPLOAD_RECEIVING;
    }
    *reply_length = ack(rx, slot, reply);
    return HG_PACKET_BEGIN;
}

static hg_packet data(hg_receiver *rx, unsigned slot, unsigned seq, const uint8_t *chunk,
                      size_t size, uint8_t *reply, size_t *reply_length)
{
    hg_transfer *t = &rx->slot[slot];
    if (seq >= t->count || size != chunk_length(t, seq)) {
        ++rx->malformed;
        return HG_PACKET_MALFORMED;
    }
    if (has_chunk(t, seq)) {
        *reply_length = ack(rx, slot, reply);
        return HG_PACKET_DATA;
    }
    memcpy(t->data + (size_t)seq * t->chunk_size, chunk, size);
    t->have[seq >> 3] = (uint8_t)(t->have[seq >> 3] | (1u << (seq & 7u)));
    ++t->received;
    ++t->unacknowledged;
    if (t->received == t->count) {
        t->status = hg_crc32(t->data, t->length) == t->crc ? HG_UPLOAD_VERIFIED
                                                           : HG_UPLOAD_CRC_MISMATCH;
    }
    if (t->status != HG_UPLOAD_RECEIVING || t->unacknowledged >= rx->ack_every ||
        seq + 1u == t->count) {
        *reply_length = ack(rx, slot, reply);
    }
    return HG_PACKET_DATA;
}

hg_packet hg_receiver_feed(hg_receiver *rx, const uint8_t *packet, size_t length,
                           uint8_t *reply, size_t *reply_length)
{
    unsigned version, slot, kind, tag, word;
    const uint8_t *body;
    size_t body_size;
    if (reply_length != NULL) {
        *reply_length = 0;
    }
    if (rx == NULL || reply == NULL || reply_length == NULL) {
        return HG_PACKET_MALFORMED;
    }
    if (packet == NULL || length < HEADER + CHECK || length > rx->packet_size) {
        ++rx->malformed;
        return HG_PACKET_MALFORMED;
    }
    if (hg_crc16(packet, length - CHECK) != get_u16(packet + length - CHECK)) {
        ++rx->corrupted;
        return HG_PACKET_CORRUPTED;
    }
    version = packet[0] >> 4;
    slot = (packet[0] >> 3) & 1u;
    kind = packet[0] & 7u;
    tag = packet[1];
    word = get_u16(packet + 2);
    body = packet + HEADER;
    body_size = length - HEADER - CHECK;
    /* the checks of chunking.decode_packet, in its order; an ACK is the receiver's own */
    if (version != HG_UPLOAD_VERSION || (kind == KIND_DATA && body_size == 0) ||
        kind == KIND_ACK || (kind != KIND_DATA && word != 0) ||
        (kind == KIND_QUERY && body_size != 0) ||
        (kind == KIND_BEGIN && body_size != BEGIN_FIELDS) ||
        (kind != KIND_BEGIN && kind != KIND_DATA && kind != KIND_QUERY)) {
        ++rx->malformed;
        return HG_PACKET_MALFORMED;
    }
    if (kind == KIND_BEGIN) {
        uint32_t total = get_u32(body);
        unsigned chunk_size = get_u16(body + 8);
        if (total == 0 || chunk_size == 0 ||
            (total - 1u) / chunk_size + 1u > (uint32_t)MAX_CHUNK_COUNT) {
            ++rx->malformed;
            return HG_PACKET_MALFORMED;
        }
        return begin(rx, slot, tag, body, reply, reply_length);
    }
    if (rx->slot[slot].status == HG_UPLOAD_NONE || rx->slot[slot].tag != tag) {
        *reply_length = write_ack(rx, slot, tag, HG_UPLOAD_UNKNOWN_TRANSFER, NULL, reply);
        return kind == KIND_DATA ? HG_PACKET_DATA : HG_PACKET_QUERY;
    }
    if (kind == KIND_QUERY || rx->slot[slot].status != HG_UPLOAD_RECEIVING) {
        *reply_length = ack(rx, slot, reply);
        return kind == KIND_DATA ? HG_PACKET_DATA : HG_PACKET_QUERY;
    }
    return data(rx, slot, word, body, body_size, reply, reply_length);
}

int hg_receiver_status(const hg_receiver *rx, int slot)
{
    if (rx == NULL || slot < 0 || slot >= HG_SLOTS) {
        return HG_UPLOAD_NONE;
    }
    return rx->slot[slot].status;
}

const uint8_t *hg_receiver_verified(const hg_receiver *rx, int slot, uint32_t *length)
{
    if (hg_receiver_status(rx, slot) != HG_UPLOAD_VERIFIED) {
        return NULL;
    }
    if (length != NULL) {
        *length = rx->slot[slot].length;
    }
    return rx->slot[slot].data;
}
