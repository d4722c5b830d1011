/*
 * hookgrasp onboard tracking core: the mission bundle's decoder, the evaluation of the
 * reference and gain splines at plan time, and the tracking law
 *
 *     u = sat(u*(t) - K(t) (xi_hat - xi*(t)))
 *
 * with the yaw error wrapped to (-pi, pi].
 *
 * Around them, the rest of the onboard mission app is declared in hg_mission.h: the chunked
 * upload of bundles into two slots and the START verdicts (drivers/protocol/chunking.py,
 * drivers/crazyflie/commands.py), the atomic switch between the slots at the agreed time,
 * and the flight supervisor (modes, set points, failsafes).
 *
 * Portable C99: no heap, no global state (the only static data are constant tables), every
 * function works on what its arguments point to. The caller owns every structure (on the
 * drone: one static hg_app and one hg_supervisor); the largest, hg_app, holds the two slots'
 * buffers of HG_MAX_BUNDLE_SIZE bytes each and the buffer of borrowed gains
 * (HG_MAX_GAIN_BLOCK bytes). The arithmetic of the evaluation and the
 * law is float32 (the Cortex-M4F FPU); plan time, the bundle's header and the spline breaks
 * stay double, as on the wire, so that segment choice and clamping at the ends are exactly
 * those of the station's Python (drivers/protocol/bundle.py, spline.py).
 *
 * States xi are the drone form of eq. (1) of the paper, in this order (SI units, world frame
 * for positions and velocities): x, y, z, vx, vy, vz, roll, pitch, yaw, body rates wx, wy,
 * wz, hook angles alpha, beta, their rates. Inputs u are total thrust [N] and body torques
 * tau_x, tau_y, tau_z [N m]. Gains K are 4 x 16, row-major [input unit / state unit].
 *
 * The bundle (format 4, layout in drivers/protocol/bundle.py): an 88-byte header, the
 * reference spline block (R bytes), the gain spline block (G bytes), the CRC-32. A bundle
 * with G = 0 borrows its gains: while it flies, the drone reads the gains of the plan that
 * was flying when it switched in, at the same instants of the drone clock,
 *
 *     K(t) = K_prev(t + gain_offset),  gain_offset = start - start_prev (+ the previous
 *                                      plan's own gain_offset if it borrowed too)
 *
 * with start, start_prev the two plans' start times on the drone clock; the borrowed spline
 * is evaluated by the usual rule, clamped to its own span [0, T_prev]. hg_mission_switch
 * attaches them (it copies the flying plan's gain block into hg_mission's borrowed_gains,
 * the flying slot being free for the next upload once the switch is done).
 */
#ifndef HG_CORE_H
#define HG_CORE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define HG_FORMAT_VERSION 4u
#define HG_HEADER_SIZE 88u
#define HG_CRC_SIZE 4u
#define HG_MIN_SIZE (HG_HEADER_SIZE + HG_CRC_SIZE)
#define HG_STATES 16
#define HG_INPUTS 4
#define HG_ROTORS 4
#define HG_YAW 8
#define HG_REFERENCE_CHANNELS (HG_STATES + HG_INPUTS)
#define HG_GAIN_CHANNELS (HG_INPUTS * HG_STATES)
#define HG_MAX_WIDTH 65535u          /* most coefficients per channel */
#define HG_MAX_CODES 4194304u        /* most coefficients over all channels of a block */
#define HG_CARRIED_SHIFT_LIMIT 1.0   /* largest carried shift per axis [m] */

/* Why a call failed. Decoding reports the first fault it meets; the names (at most 27
 * bytes, the START reply's reason) come from hg_status_name. */
typedef enum hg_status {
    HG_OK = 0,
    HG_ERR_NULL,            /* a null pointer argument */
    HG_ERR_SHORT,           /* fewer bytes than the smallest bundle (92) */
    HG_ERR_MAGIC,           /* not "HGMB" */
    HG_ERR_VERSION,         /* format version other than 4 */
    HG_ERR_HEADER_LENGTH,   /* header length other than 88 */
    HG_ERR_TRUNCATED,       /* the header announces more bytes than were given */
    HG_ERR_TRAILING,        /* ... or fewer */
    HG_ERR_CRC,             /* CRC-32 mismatch */
    HG_ERR_BLOCK_LENGTHS,   /* 88 + R + G + 4 is not the total length */
    HG_ERR_BLOCK_TRUNCATED, /* a spline block ends inside a field */
    HG_ERR_BLOCK_TRAILING,  /* a spline block has bytes after its last channel */
    HG_ERR_DEGREE,          /* spline degree other than 1 or 3 */
    HG_ERR_EMPTY,           /* zero channels or segments (or an undecoded bundle, or the
                               gains of a borrowing bundle with none attached) */
    HG_ERR_CHANNELS,        /* not 20 reference or 64 gain channels */
    HG_ERR_TOO_LARGE,       /* more than 65535 coefficients per channel or 2^22 in all */
    HG_ERR_BREAKS,          /* breaks not finite or not strictly increasing */
    HG_ERR_PIECES,          /* a segment with zero pieces */
    HG_ERR_CODE_WIDTH,      /* code width other than 1 or 2 bytes */
    HG_ERR_CHANNEL_VALUE,   /* offset or scale not finite, or a negative scale */
    HG_ERR_OVERFLOW,        /* offset + scale * code beyond float32 */
    HG_ERR_HEADER_VALUE,    /* a header number out of its range (see hg_bundle_decode) */
    HG_ERR_SPAN,            /* a spline that does not span exactly [0, duration] */
    HG_ERR_TIME,            /* plan time not finite */
    HG_ERR_NOT_FINITE,      /* an input of the law not finite */
    HG_STATUS_COUNT
} hg_status;

/* One decoded spline block: C channels of a piecewise uniform B-spline of plan time, a view
 * into the bundle's bytes (breaks, piece counts and codes stay little-endian on the wire). */
typedef struct hg_spline {
    const uint8_t *breaks;                   /* S + 1 f64 [s, plan time] */
    const uint8_t *pieces;                   /* S u16 */
    const uint8_t *codes[HG_GAIN_CHANNELS];  /* per channel: M codes, or NULL if constant */
    float offset[HG_GAIN_CHANNELS];          /* coefficient = offset + scale * code */
    float scale[HG_GAIN_CHANNELS];           /* 0 for a constant channel */
    uint8_t code_width[HG_GAIN_CHANNELS];    /* 1 (int8) or 2 (int16); 0 if constant */
    uint32_t width;                          /* M = sum over segments of (n_s + degree) */
    uint16_t segments;                       /* S */
    uint8_t degree;                          /* 1 or 3 */
    uint8_t channels;                        /* C */
} hg_spline;

/* The bundle header's fields. */
typedef struct hg_header {
    uint32_t plan_id;
    double start_time;        /* plan time 0 [s, station clock] */
    double duration;          /* T [s], > 0 */
    double switch_time;       /* load mass switch [s, plan time], in [0, T] */
    double load_mass_before;  /* lumped load mass m_L before the switch [kg] */
    double load_mass_after;   /* ... from the switch on [kg] */
    double carried_shift[3];  /* shift the reference already includes [m, world] */
} hg_header;

/* A decoded bundle. It points into the bytes it was decoded from, which must stay unchanged
 * while it is used (on the drone: the slot's buffer, which refuses uploads while it flies).
 * A bundle that borrows its gains (G = 0) has no gain view (channels 0: its gains are
 * refused with HG_ERR_EMPTY) until hg_mission_switch attaches borrowed ones: a view into
 * hg_mission's borrowed_gains, read at plan time t + gain_offset. */
typedef struct hg_bundle {
    hg_header header;
    hg_spline reference;         /* xi* (16) then u* (4) */
    hg_spline gains;             /* K, 64 channels, row-major 4 x 16: its own or borrowed */
    double gain_offset;          /* K is read at plan time t + gain_offset [s]; 0: own gains */
    const uint8_t *gain_block;   /* its own gain block (G bytes) in its bytes; NULL: borrows */
    uint32_t gain_block_size;    /* G [bytes] */
    uint8_t borrows_gains;       /* 1: G = 0, the gains are borrowed at the switch */
} hg_bundle;

/* Actuator bounds (ActuatorLimits of groundstation/model/params.py). */
typedef struct hg_limits {
    float thrust_min;     /* [N], >= 0 */
    float thrust_max;     /* [N] */
    float torque_max[3];  /* [N m], > 0 */
} hg_limits;

/* What the firmware adds to the bundle's reference while it flies it. */
typedef struct hg_tracking {
    double feedforward_lead;  /* u* is read this far ahead of t [s] (the rotors' lag) */
    float shift[3];           /* applied reference shift, added to xi* positions [m, world] */
    float shift_rate[3];      /* its rate, added to xi* velocities [m/s] */
    float hook_mass;          /* m_L of the hook alone [kg] */
    float gravity;            /* [m/s^2] */
    int32_t unloaded;         /* nonzero: no payload on the hook; u*'s thrust loses
                                 (m_L(t + lead) - hook_mass) * gravity */
} hg_tracking;

/* The station's reference shift as the firmware applies it (ShiftCommand of
 * drivers/crazyflie/commands.py): the applied shift s follows the asked one a through the
 * critically damped filter  s'' = w^2 (a - s) - 2 w s'  of natural frequency w, one
 * semi-implicit Euler step per control period dt, the rate's norm capped at speed_limit:
 *
 *     r = s' + dt (w^2 (a - s) - 2 w s');  r *= speed_limit / |r| if |r| > speed_limit;
 *     s' = r;  s += dt r
 *
 * (float32). The caller copies shift, rate and unloaded into its hg_tracking every tick. */
typedef struct hg_shift {
    float bandwidth;    /* w [rad/s], > 0 */
    float speed_limit;  /* largest |s'| [m/s], > 0 */
    float limit;        /* largest |a| per axis [m], >= 0 */
    float period;       /* dt, the control period [s], > 0 */
    float asked[3];     /* a, clamped to +-limit [m, world] */
    float shift[3];     /* s [m, world] */
    float rate[3];      /* s' [m/s, world] */
    int32_t unloaded;   /* nonzero: the station said "no payload" for the flying plan */
} hg_shift;

/* CRC-32 of zlib (reflected, polynomial 0xEDB88320, initial and final xor 0xFFFFFFFF). */
uint32_t hg_crc32(const uint8_t *data, size_t length);

/* Decode exactly one bundle of `length` bytes into *out. Accepts exactly what
 * drivers.protocol.bundle.decode_bundle accepts: magic, version 4, header length 88, the
 * announced total length, the CRC-32, the block lengths; each spline block (degree 1 or 3,
 * 20 resp. 64 channels, finite strictly increasing breaks, pieces >= 1, code widths 1 or 2,
 * finite offsets and scales >= 0, coefficients within float32, the size limits, no byte
 * left over), the gain block possibly empty (G = 0: borrows_gains = 1, no gain view);
 * finite header numbers with duration > 0, switch time in [0, T], masses >= 0,
 * |carried shift| <= 1 m per axis, and the splines it has spanning [0, T]. Reads no byte
 * outside data[0 .. length - 1]. On failure *out is zeroed, and evaluating it returns
 * HG_ERR_EMPTY. */
hg_status hg_bundle_decode(const uint8_t *data, size_t length, hg_bundle *out);

/* Decode one spline block of exactly `size` bytes with `channels` channels (20 or 64; at
 * most HG_GAIN_CHANNELS) into *out, a view into block[0 .. size - 1], with the block checks
 * of hg_bundle_decode (not the span, which the bundle's duration decides). On failure *out
 * is zeroed (zero segments: evaluating a bundle holding it returns HG_ERR_EMPTY). */
hg_status hg_spline_decode(const uint8_t *block, size_t size, unsigned channels,
                           hg_spline *out);

/* The header of a decoded bundle. */
const hg_header *hg_bundle_header(const hg_bundle *bundle);

/* 1 if the bundle borrows its gains (G = 0), else 0 (also for NULL). */
int hg_bundle_borrows_gains(const hg_bundle *bundle);

/* The offset its gains are read at (K at plan time t + offset) [s] into *offset: 0 for its
 * own gains, the attached ones' for a borrowing bundle; HG_ERR_EMPTY if it has no gains
 * (a borrowing bundle with none attached, an undecoded bundle). */
hg_status hg_bundle_gain_offset(const hg_bundle *bundle, double *offset);

/* xi*(t) (16) and u*(t) (4) at plan time t [s], clamped to [0, T]: the evaluation rule of
 * drivers/protocol/spline.py (right-continuous at breaks, the piece index capped at the last
 * piece). HG_ERR_TIME for a non-finite t. */
hg_status hg_reference_at(const hg_bundle *bundle, double t, float xi[HG_STATES],
                          float u[HG_INPUTS]);

/* K(t), 64 values row-major (input row r, state column c at 16 r + c), same rule, at
 * t + gain_offset: for a borrowing bundle the borrowed spline K_prev at t + gain_offset,
 * clamped to that spline's own span [0, T_prev] (t is not clamped to [0, T] first);
 * HG_ERR_EMPTY for a borrowing bundle with no gains attached. */
hg_status hg_gains_at(const hg_bundle *bundle, double t, float gain[HG_GAIN_CHANNELS]);

/* Lumped load mass m_L [kg] at plan time t: the "after" mass from the switch time on. */
hg_status hg_load_mass_at(const hg_bundle *bundle, double t, double *mass);

/* angle [rad] wrapped to (-pi, pi] as pi - ((pi - angle) mod 2 pi), float32. */
float hg_wrap_angle(float angle);

/* u = sat(u_ref - K (xi - xi_ref)), yaw error wrapped; thrust clamped to [thrust_min,
 * thrust_max], each torque to +-torque_max, torques 0 when the clamped thrust is <= 0.
 * HG_ERR_NOT_FINITE (u untouched) if any input is NaN or infinite. */
hg_status hg_control_law(const float xi[HG_STATES], const float xi_ref[HG_STATES],
                         const float u_ref[HG_INPUTS], const float gain[HG_GAIN_CHANNELS],
                         const hg_limits *limits, float u[HG_INPUTS]);

/* The rotor thrusts f [N] (mixer order) nearest u = [F, tau_x, tau_y, tau_z] that the rotors
 * can produce, each in [0, rotor_max], the yaw torque given up first, then roll and pitch
 * (a rotor clipped alone would change the total thrust: a small yaw torque asks for a large
 * differential thrust). inverse is A^-1, row-major 4 x 4 (rotor r, input c at 4 r + c), of
 * the allocation u = A f. With F clamped to [0, 4 rotor_max]: f = A^-1 u if every rotor is
 * in range; else f = f_F + s_t f_t + s_z f_z, f_F, f_t and f_z the rotor thrusts of F, of
 * (tau_x, tau_y) and of tau_z alone, s_t the largest scale in [0, 1] that keeps
 * f_F + s_t f_t in range, s_z the largest that then keeps f in range if s_t = 1 (else 0),
 * each rotor finally clamped to [0, rotor_max] (float32). HG_ERR_NOT_FINITE (f all 0) if u
 * or inverse is not finite or rotor_max is not a finite number > 0. */
hg_status hg_mix(const float u[HG_INPUTS], const float inverse[HG_ROTORS * HG_INPUTS],
                 float rotor_max, float thrust[HG_ROTORS]);

/* The reference the firmware flies at plan time t: xi*(t) moved by the shift and its rate,
 * u*(t + lead), less the payload's weight when unloaded. */
hg_status hg_flown_reference(const hg_bundle *bundle, const hg_tracking *tracking, double t,
                             float xi_ref[HG_STATES], float u_ref[HG_INPUTS]);

/* One control tick: hg_flown_reference, K(t) (hg_gains_at: own or borrowed gains),
 * hg_control_law on the estimate xi. */
hg_status hg_track(const hg_bundle *bundle, const hg_tracking *tracking,
                   const hg_limits *limits, double t, const float xi[HG_STATES],
                   float u[HG_INPUTS]);

/* *filter configured (w, speed limit, shift limit, period) and at rest: s, s', a zero,
 * loaded. HG_ERR_NOT_FINITE unless all are finite, w, speed limit and period > 0 and the
 * shift limit >= 0 (*filter untouched). */
hg_status hg_shift_init(hg_shift *filter, float bandwidth, float speed_limit, float limit,
                        float period);

/* The station asks for the shift `asked` [m, world] (each axis clamped to +-limit) of the
 * flying plan; unloaded: no payload on the hook (its latest word: a late grasp undoes it).
 * HG_ERR_NOT_FINITE (*filter untouched) if `asked` is not finite. */
hg_status hg_shift_ask(hg_shift *filter, const float asked[3], int32_t unloaded);

/* A switch to another plan, whose reference already includes carried [m, world]: s loses
 * it (the reference flown stays continuous), a returns to zero, the payload is on the hook
 * again; s' is kept. A plan's tail (the same plan id) is no switch: do not call this. */
hg_status hg_shift_switch(hg_shift *filter, const double carried[3]);

/* The plan has ended: s, s' and a back to zero (unloaded kept for the hover after it). */
hg_status hg_shift_reset(hg_shift *filter);

/* One control period of the filter (see hg_shift). */
hg_status hg_shift_step(hg_shift *filter);

/* The lumped load mass m_L [kg] the firmware flies with at plan time t: the bundle's
 * m_L(min(t, T)), or the hook's alone (tracking->hook_mass) when unloaded. */
hg_status hg_flown_load_mass(const hg_bundle *bundle, const hg_tracking *tracking, double t,
                             double *mass);

/* A short lower-case name of a status (at most 27 bytes), "unknown status" if none. */
const char *hg_status_name(int status);


#ifdef __cplusplus
}
#endif

#endif /* HG_CORE_H */
