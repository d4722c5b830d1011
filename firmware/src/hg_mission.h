/*
 * hookgrasp onboard mission app: the chunked upload's receiver, the two plan slots with their
 * START verdicts and atomic switch, the CRTP app channel's commands, and the flight
 * supervisor (modes, set points, failsafes), around the tracking core of hg_core.h. The same
 * rules hold: portable C99, no heap, no global state, the caller owns every structure.
 */
#ifndef HG_MISSION_H
#define HG_MISSION_H

#include "hg_core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ---- Bundle reception: the chunked upload (drivers/protocol/chunking.py, version 2) ------
 *
 * Packets of at most packet_size bytes (30 on the CRTP app channel, 128 in a MAVLink TUNNEL):
 * byte 0 = version << 4 | slot << 3 | kind, byte 1 the transfer's tag, bytes 2-3 a u16
 * (DATA's sequence number, ACK's next missing chunk), the body, then the CRC-16/CCITT-FALSE
 * of every byte before it. A BEGIN (length, CRC-32, chunk size = packet_size - 6) opens a
 * transfer in a slot; DATA carry chunk seq at byte seq * chunk size; a QUERY asks for an
 * ACK; the receiver's ACK says the slot's status, the first missing chunk and a bitmap of
 * the chunks after it. A packet whose CRC-16 fails is dropped as corrupted (and resent by the
 * sender); a resent chunk already held only re-acknowledges; the slot's bytes are verified
 * once every chunk is in and their CRC-32 is the one BEGIN announced. */

#define HG_UPLOAD_VERSION 2u
#define HG_SLOTS 2
#define HG_MAX_BUNDLE_SIZE 16384u  /* largest bundle a slot holds [bytes]; a 17 s plan is ~6 KB */
#define HG_MIN_PACKET 14u          /* smallest packet_size: a whole BEGIN */
#define HG_MAX_PACKET 128u         /* largest packet_size (MAVLink TUNNEL) */
#define HG_CHUNK_OVERHEAD 6u       /* header 4 + check 2 */
#define HG_MAX_CHUNKS \
    ((HG_MAX_BUNDLE_SIZE + HG_MIN_PACKET - HG_CHUNK_OVERHEAD - 1u) / \
     (HG_MIN_PACKET - HG_CHUNK_OVERHEAD))
#define HG_ACK_EVERY 8u            /* new chunks between two unprompted ACKs */

/* A slot's state as an ACK reports it (chunking.Status); HG_UPLOAD_NONE: never written. */
typedef enum hg_upload_status {
    HG_UPLOAD_RECEIVING = 0,
    HG_UPLOAD_VERIFIED = 1,
    HG_UPLOAD_CRC_MISMATCH = 2,
    HG_UPLOAD_UNKNOWN_TRANSFER = 3,
    HG_UPLOAD_REFUSED = 4,
    HG_UPLOAD_NONE = 255
} hg_upload_status;

/* What a fed packet was. */
typedef enum hg_packet {
    HG_PACKET_CORRUPTED = 0,  /* its CRC-16 did not match: dropped */
    HG_PACKET_MALFORMED,      /* not a valid sender packet, or DATA contradicting its transfer */
    HG_PACKET_BEGIN,
    HG_PACKET_DATA,
    HG_PACKET_QUERY
} hg_packet;

/* One slot: its transfer's announced fields, its bytes and which chunks arrived. */
typedef struct hg_transfer {
    uint8_t data[HG_MAX_BUNDLE_SIZE];
    uint8_t have[(HG_MAX_CHUNKS + 7u) / 8u];  /* bit seq (LSB first): chunk seq arrived */
    uint32_t length;                           /* [bytes] */
    uint32_t crc;                              /* announced CRC-32 */
    uint16_t chunk_size;
    uint16_t count;                            /* chunks */
    uint16_t received;
    uint16_t unacknowledged;                   /* new chunks since the last ACK */
    uint8_t tag;
    uint8_t status;                            /* hg_upload_status */
} hg_transfer;

typedef struct hg_receiver {
    hg_transfer slot[HG_SLOTS];
    uint32_t max_length;      /* largest BEGIN accepted [bytes], <= HG_MAX_BUNDLE_SIZE */
    uint32_t malformed;       /* packets dropped as malformed */
    uint32_t corrupted;       /* packets dropped for their CRC-16 */
    uint16_t packet_size;
    uint16_t ack_every;
    int8_t protected_slot;    /* the slot refusing BEGINs (the flying one), -1 none */
} hg_receiver;

/* CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF, no reflection): binascii.crc_hqx. */
uint16_t hg_crc16(const uint8_t *data, size_t length);

/* Empty both slots. HG_ERR_HEADER_VALUE if packet_size is not in [14, 128], max_length not in
 * [1, HG_MAX_BUNDLE_SIZE] or ack_every is 0. */
hg_status hg_receiver_init(hg_receiver *rx, unsigned packet_size, uint32_t max_length,
                           unsigned ack_every);

/* Take one packet of `length` bytes; writes the ACK to send back, if any, into reply
 * (room for packet_size bytes) and its length into *reply_length (0: none). Reads nothing
 * outside packet[0 .. length - 1]; any bytes give a verdict, never a fault. */
hg_packet hg_receiver_feed(hg_receiver *rx, const uint8_t *packet, size_t length,
                           uint8_t *reply, size_t *reply_length);

/* The slot's status (hg_upload_status). */
int hg_receiver_status(const hg_receiver *rx, int slot);

/* The slot's bytes and their length if verified, else NULL. */
const uint8_t *hg_receiver_verified(const hg_receiver *rx, int slot, uint32_t *length);

/* ---- Plan slots and START (drivers/protocol/start.py) -----------------------------------
 *
 * A START names a slot, the CRC-32 of its upload and the drone-clock time to fly it from.
 * It is refused unless the slot's upload is verified with that CRC and decodes; then unless
 * the plan ends after the drone's now and its reference, sampled every 50 ms or finer, is
 * finite and inside the geofence; then, for a bundle that borrows its gains (G = 0), unless
 * a plan flies now whose gains it can borrow. An accepted plan waits (pending) until its
 * start time, when hg_mission_switch makes it the flying one in one assignment; the flying
 * slot refuses uploads, and an upload that opens a new transfer in the pending slot cancels
 * its start.
 *
 * Borrowed gains (hg_core.h): at the switch to a borrowing plan, the plan flying until then
 * lends its gains, K(t) = K_prev(t + start - start_prev): its own gain block is copied into
 * borrowed_gains (its slot is free for the next upload, typically the new plan's tail, right
 * after the switch) and the new plan's gain view decoded from the copy; a plan that itself
 * flies on borrowed gains passes on its view of that buffer, the offsets adding up. With no
 * plan flying at the switch (it ended or was abandoned) the borrowing plan is dropped. */

/* START verdicts, the wire codes of drivers.protocol.start.StartStatus. */
typedef enum hg_start_status {
    HG_START_ACCEPTED = 0,
    HG_START_NOT_VERIFIED = 1,
    HG_START_CRC_DIFFERS = 2,
    HG_START_INVALID_BUNDLE = 3,
    HG_START_EXPIRED = 4,
    HG_START_GEOFENCE = 5,
    HG_START_UNFLYABLE = 6
} hg_start_status;

#define HG_REASON_SIZE 27u  /* most bytes of a START reply's reason */
#define HG_MAX_GAIN_BLOCK 8192u  /* largest gain block a plan lends [bytes]; 17 s: ~2 KB */
#define HG_PLAN_CHECK_STEP 0.05  /* longest step between the sampled reference points [s] */

/* The allowed drone positions [m, world]: x and y in [min - margin, max + margin], z at most
 * max + margin (no floor: the drone lands). */
typedef struct hg_fence {
    double min[3];
    double max[3];
    double margin;
} hg_fence;

typedef struct hg_mission {
    hg_receiver receiver;
    hg_bundle bundle[HG_SLOTS];  /* each a view into its slot's bytes, valid if decoded */
    uint8_t borrowed_gains[HG_MAX_GAIN_BLOCK];  /* the gain block lent to a borrowing plan */
    hg_fence fence;
    double now;                  /* drone clock of the last hg_supervise [s]; NaN: none */
    double pending_start;        /* [s, drone clock] */
    double flying_start;
    int8_t pending;              /* slot waiting for its start, -1 none */
    int8_t flying;               /* slot flying, -1 none */
    uint8_t decoded[HG_SLOTS];
} hg_mission;

/* Empty slots, nothing pending or flying, now unknown; the receiver as hg_receiver_init. */
hg_status hg_mission_init(hg_mission *m, const hg_fence *fence, unsigned packet_size,
                          uint32_t max_length);

/* One upload packet, under the slot rules above (hg_receiver_feed's reply). */
hg_packet hg_mission_feed(hg_mission *m, const uint8_t *packet, size_t length, uint8_t *reply,
                          size_t *reply_length);

/* Put `length` bytes into `slot` as a verified upload (for a carrier that reassembles the
 * bundle itself). HG_UPLOAD_REFUSED for the flying slot (unless it holds these very bytes)
 * or more than max_length bytes, else HG_UPLOAD_VERIFIED. */
int hg_mission_load(hg_mission *m, int slot, const uint8_t *data, size_t length);

/* The verdict on flying `slot` (CRC-32 `crc`) from `start_time` [s, drone clock]; the reason
 * (NUL-terminated, at most HG_REASON_SIZE bytes, empty when accepted) into `reason`. A
 * borrowing bundle is UNFLYABLE with "no plan to borrow gains" when no plan flies, or "gains
 * too large to borrow" when the flying plan's own gain block exceeds HG_MAX_GAIN_BLOCK. */
hg_start_status hg_mission_start(hg_mission *m, int slot, uint32_t crc, double start_time,
                                 char reason[HG_REASON_SIZE + 1]);

/* The pending plan becomes the flying one if its start time has come (1, else 0); a
 * borrowing one gets the flying plan's gains first, or is dropped (nothing pending, 0) when
 * no plan flies to lend them. */
int hg_mission_switch(hg_mission *m, double now);

/* The plan waiting in `slot` will not fly (its slot is being written by another carrier). */
void hg_mission_cancel(hg_mission *m, int slot);

/* Nothing flies or waits any more (a failsafe, a landing, motors off). */
void hg_mission_abandon(hg_mission *m);

/* The flying plan is over: nothing flies (a pending plan still waits). */
void hg_mission_finish(hg_mission *m);

/* The flying plan and its start time [s, drone clock], or NULL. */
const hg_bundle *hg_mission_flying(const hg_mission *m, double *start_time);

/* The pending plan and its start time, or NULL. */
const hg_bundle *hg_mission_pending(const hg_mission *m, double *start_time);

/* The flying slot, the pending one (-1: none). */
int hg_mission_flying_slot(const hg_mission *m);
int hg_mission_pending_slot(const hg_mission *m);

/* The decoded plan of `slot` (accepted by a START and unchanged since), or NULL. */
const hg_bundle *hg_mission_bundle(const hg_mission *m, int slot);

/* ---- The app channel (drivers/crazyflie/commands.py) ------------------------------------
 *
 * Packets whose byte 0 has the high nibble 2 go to the upload; 0xA_ are the commands: TIME
 * (answered with the drone clock), START (answered with the verdict and its reason; a
 * repeat of the last START gets the same answer without a second start), SHIFT (kept for the
 * firmware: newest wins, never answered) and VERSION. */

#define HG_COMMANDS_VERSION 1u

/* What hg_app_handle did with a packet. */
typedef enum hg_app_event {
    HG_APP_CORRUPTED = 0,   /* an upload packet with a bad CRC-16 */
    HG_APP_MALFORMED,       /* anything else not understood */
    HG_APP_UPLOAD,
    HG_APP_TIME,
    HG_APP_START,
    HG_APP_SHIFT,
    HG_APP_VERSION,
    HG_APP_START_AGAIN      /* a repeat of the last START, answered as before */
} hg_app_event;

/* The newest SHIFT: move plan plan_id's reference by shift [m, world]; unloaded: no
 * payload on the hook. */
typedef struct hg_shift_command {
    float shift[3];
    uint32_t plan_id;
    uint32_t unloaded;
} hg_shift_command;

typedef struct hg_app {
    hg_mission mission;
    hg_shift_command shift;
    uint8_t last_start[15];     /* the last START request */
    uint8_t last_reply[30];     /* and its reply */
    uint8_t last_reply_length;  /* 0: no START yet */
} hg_app;

/* The CRTP app: 30-byte packets, max_length HG_MAX_BUNDLE_SIZE. */
hg_status hg_app_init(hg_app *app, const hg_fence *fence);

/* The newest SHIFT (all zero before the first). */
const hg_shift_command *hg_app_shift(const hg_app *app);

#define HG_APP_REPLY_SIZE 30u  /* largest reply on the app channel [bytes] */

/* One app-channel packet at drone clock `clock_us` [us since boot]; the reply (at most 30
 * bytes) into reply, its length into *reply_length (0: none). An upload packet is refused
 * as malformed when the mission was set up for packets longer than 30 bytes (a MAVLink
 * TUNNEL carrier feeds hg_mission_feed itself, with room for its packet size). */
hg_app_event hg_app_handle(hg_app *app, const uint8_t *packet, size_t length,
                           uint64_t clock_us, uint8_t reply[30], size_t *reply_length);

/* ---- The flight supervisor: modes, set points and failsafes -----------------------------
 *
 * Modes (the logged mission.state): OFF, motors off since boot; HOVER, hold or move to a
 * set point; PLAN, fly the flying slot's plan; LAND, the set point descends at
 * landing_speed to the rod end on the ground; LANDED, motors off after touchdown or a stop.
 * While the motors run: no drone pose for pose_timeout or no radio packet for link_timeout
 * → hover where the drone is for failsafe_hover, then land; the estimate outside the fence
 * → land; latched until the next take-off. Landing cuts the motors at touchdown height
 * (+ tolerance), or when the height moved less than stall_motion over stall_samples ticks
 * (the hook rests on higher ground); a stall more than stall_hold_above above touchdown
 * height (the hook on the payload) hovers for failsafe_hover and descends again. */

#define HG_STALL_SAMPLES 512u  /* most ticks the stall test looks back over, + 1 */

typedef enum hg_mode {
    HG_MODE_OFF = 0,
    HG_MODE_HOVER = 2,
    HG_MODE_PLAN = 3,
    HG_MODE_LAND = 4,
    HG_MODE_LANDED = 5
} hg_mode;

typedef enum hg_failsafe {
    HG_FAILSAFE_NONE = 0,
    HG_FAILSAFE_POSE,
    HG_FAILSAFE_LINK,
    HG_FAILSAFE_GEOFENCE
} hg_failsafe;

/* Events of the last hg_supervise, a bit mask. */
#define HG_EVENT_FAILSAFE 1u    /* a failsafe fired */
#define HG_EVENT_SWITCHED 2u    /* the pending plan began to fly */
#define HG_EVENT_TOUCHDOWN 4u   /* the motors were cut after a landing */
#define HG_EVENT_STALL_HOLD 8u  /* a stall high above the ground: hovering before going on */
#define HG_EVENT_DROPPED 16u    /* the pending plan borrowed gains and no plan flew: dropped */

typedef struct hg_supervisor_config {
    hg_fence fence;
    double pose_timeout;         /* [s] */
    double link_timeout;         /* [s] */
    double failsafe_hover;       /* [s] */
    double landing_step;         /* descent of the set point per tick [m] */
    double touchdown_height;     /* drone height with the hook end just above ground [m] */
    double touchdown_floor;      /* lowest landing set point: the rod end on the ground [m] */
    double touchdown_tolerance;  /* [m] */
    double stall_motion;         /* [m] */
    double stall_hold_above;     /* [m] */
    uint32_t stall_samples;      /* ticks of the stall test, < HG_STALL_SAMPLES */
} hg_supervisor_config;

/* What the supervisor reads every tick. */
typedef struct hg_flight_input {
    double time;        /* [s, drone clock] */
    double pose_age;    /* since the last drone pose [s] (infinite: none yet) */
    double link_age;    /* since the last radio packet [s] (0: no link watched) */
    float position[3];  /* estimate [m, world] */
    float yaw;          /* estimate [rad] */
} hg_flight_input;

/* What it decides: the mode and, in HOVER and LAND, the set point to fly to. */
typedef struct hg_setpoint {
    float position[3];  /* [m, world] */
    float yaw;          /* [rad] */
    int32_t mode;       /* hg_mode */
    int32_t failsafe;   /* hg_failsafe, latched */
    uint32_t events;    /* HG_EVENT_* of the last hg_supervise */
} hg_setpoint;

typedef struct hg_supervisor {
    hg_setpoint out;
    double move_start;      /* a straight move of the set point: start [s] */
    double move_duration;   /* [s], > 0 */
    double hover_until;     /* HOVER turns to LAND then [s] (infinite: never) */
    float move_from[3];
    float move_to[3];
    float bottom[HG_STALL_SAMPLES];  /* heights at the bottom of the descent, a ring */
    uint32_t bottom_count;
    uint32_t bottom_next;
    int32_t moving;
} hg_supervisor;

/* OFF, no failsafe. */
void hg_supervisor_init(hg_supervisor *s);

/* One tick: failsafes, the hover's end, the switch to a pending plan (in HOVER or PLAN),
 * the descent or the set point's move; the mission's now becomes in->time (its START
 * verdicts refuse plans that end before it). `m` may be NULL (no plans). Returns the mode. */
int hg_supervise(hg_supervisor *s, const hg_supervisor_config *c, hg_mission *m,
                 const hg_flight_input *in);

/* Take off from `position` to `height` [m] over `duration` [s] at `yaw` [rad]; refused (0)
 * unless OFF, LANDED or HOVER, or if a number is not finite. Clears the failsafe. */
int hg_supervisor_takeoff(hg_supervisor *s, double time, const float position[3], float yaw,
                          float height, double duration);

/* In HOVER only (else 0): move the set point to `target` over `duration` [s]; yaw NaN keeps
 * the set point's. Refused (0) if another number is not finite or yaw is infinite. */
int hg_supervisor_goto(hg_supervisor *s, double time, const float target[3], float yaw,
                       double duration);

/* In HOVER or PLAN only (else 0): land from where the drone is; refused (0) if a number is
 * not finite. */
int hg_supervisor_land(hg_supervisor *s, hg_mission *m, const float position[3], float yaw);

/* Motors off at once (LANDED, or OFF if never flown); nothing flies. */
void hg_supervisor_stop(hg_supervisor *s, hg_mission *m);

/* Hover at `position`, `yaw` until `until` [s] (infinite: until told), e.g. a plan's end;
 * refused (0, nothing changes) if position or yaw is not finite or until is NaN. */
int hg_supervisor_hold(hg_supervisor *s, const float position[3], float yaw, double until);


/* Structures whose size hg_sizeof reports (for bindings that mirror them). */
typedef enum hg_struct {
    HG_STRUCT_BUNDLE = 0,
    HG_STRUCT_HEADER,
    HG_STRUCT_LIMITS,
    HG_STRUCT_TRACKING,
    HG_STRUCT_RECEIVER,
    HG_STRUCT_MISSION,
    HG_STRUCT_APP,
    HG_STRUCT_FENCE,
    HG_STRUCT_SUPERVISOR,
    HG_STRUCT_SUPERVISOR_CONFIG,
    HG_STRUCT_FLIGHT_INPUT,
    HG_STRUCT_SETPOINT,
    HG_STRUCT_SHIFT
} hg_struct;

/* sizeof the structure `which`, 0 for an unknown one. */
size_t hg_sizeof(int which);

#ifdef __cplusplus
}
#endif

#endif /* HG_MISSION_H */
