/*
 * The tracking law of groundstation/control/onboard.py and the reference the firmware flies
 * (sim_bridge/firmware.py): the station's shift and its filter, feed-forward lead and the
 * payload's weight when unloaded; and the mixer's saturation (hg_mix): the rotor thrusts
 * nearest the law's input that the rotors can produce, the yaw torque given up first, then
 * roll and pitch, the total thrust kept where the rotors can give it.
 */
#include "hg_core.h"

#include <math.h>

#define HG_PI 3.14159265358979323846f
#define HG_TWO_PI 6.28318530717958647692f

float hg_wrap_angle(float angle)
{
    /* the floored modulo of Python's float % (the divisor's sign) */
    float rest = fmodf(HG_PI - angle, HG_TWO_PI);
    if (rest < 0.0f) {
        rest += HG_TWO_PI;
    }
    return HG_PI - rest;
}

static int all_finite(const float *values, unsigned count)
{
    unsigned i;
    for (i = 0; i < count; ++i) {
        if (!isfinite(values[i])) {
            return 0;
        }
    }
    return 1;
}

/* Python's min(max(value, low), high): a NaN stays NaN. */
static float clamp(float value, float low, float high)
{
    value = low > value ? low : value;
    return high < value ? high : value;
}

hg_status hg_control_law(const float xi[HG_STATES], const float xi_ref[HG_STATES],
                         const float u_ref[HG_INPUTS], const float gain[HG_GAIN_CHANNELS],
                         const hg_limits *limits, float u[HG_INPUTS])
{
    float error[HG_STATES], wanted[HG_INPUTS], thrust;
    unsigned r, c;
    if (xi == NULL || xi_ref == NULL || u_ref == NULL || gain == NULL || limits == NULL ||
        u == NULL) {
        return HG_ERR_NULL;
    }
    if (!all_finite(xi, HG_STATES) || !all_finite(xi_ref, HG_STATES) ||
        !all_finite(u_ref, HG_INPUTS) || !all_finite(gain, HG_GAIN_CHANNELS)) {
        return HG_ERR_NOT_FINITE;
    }
    for (c = 0; c < HG_STATES; ++c) {
        error[c] = xi[c] - xi_ref[c];
    }
    error[HG_YAW] = hg_wrap_angle(error[HG_YAW]);
    for (r = 0; r < HG_INPUTS; ++r) {
        float feedback = 0.0f;
        for (c = 0; c < HG_STATES; ++c) {
            feedback += gain[HG_STATES * r + c] * error[c];
        }
        wanted[r] = u_ref[r] - feedback;
    }
    thrust = clamp(wanted[0], limits->thrust_min, limits->thrust_max);
    u[0] = thrust;
    for (r = 1; r < HG_INPUTS; ++r) {
        float most = limits->torque_max[r - 1];
        u[r] = thrust > 0.0f ? clamp(wanted[r], -most, most) : 0.0f;
    }
    return HG_OK;
}

hg_status hg_shift_init(hg_shift *filter, float bandwidth, float speed_limit, float limit,
                        float period)
{
    float numbers[4];
    hg_shift zero = {0};
    if (filter == NULL) {
        return HG_ERR_NULL;
    }
    numbers[0] = bandwidth;
    numbers[1] = speed_limit;
    numbers[2] = limit;
    numbers[3] = period;
    if (!all_finite(numbers, 4) || !(bandwidth > 0.0f) || !(speed_limit > 0.0f) ||
        !(limit >= 0.0f) || !(period > 0.0f)) {
        return HG_ERR_NOT_FINITE;
    }
    *filter = zero;
    filter->bandwidth = bandwidth;
    filter->speed_limit = speed_limit;
    filter->limit = limit;
    filter->period = period;
    return HG_OK;
}

hg_status hg_shift_ask(hg_shift *filter, const float asked[3], int32_t unloaded)
{
    unsigned i;
    if (filter == NULL || asked == NULL) {
        return HG_ERR_NULL;
    }
    if (!all_finite(asked, 3)) {
        return HG_ERR_NOT_FINITE;
    }
    for (i = 0; i < 3; ++i) {
        filter->asked[i] = clamp(asked[i], -filter->limit, filter->limit);
    }
    filter->unloaded = unloaded != 0;
    return HG_OK;
}

hg_status hg_shift_switch(hg_shift *filter, const double carried[3])
{
    unsigned i;
    if (filter == NULL || carried == NULL) {
        return HG_ERR_NULL;
    }
    for (i = 0; i < 3; ++i) {
        filter->shift[i] -= (float)carried[i];
        filter->asked[i] = 0.0f;
    }
    filter->unloaded = 0;
    return HG_OK;
}

hg_status hg_shift_reset(hg_shift *filter)
{
    unsigned i;
    if (filter == NULL) {
        return HG_ERR_NULL;
    }
    for (i = 0; i < 3; ++i) {
        filter->asked[i] = filter->shift[i] = filter->rate[i] = 0.0f;
    }
    return HG_OK;
}

hg_status hg_shift_step(hg_shift *filter)
{
    float w, dt, rate[3], speed;
    unsigned i;
    if (filter == NULL) {
        return HG_ERR_NULL;
    }
    w = filter->bandwidth;
    dt = filter->period;
    for (i = 0; i < 3; ++i) {
        float acceleration =
            w * w * (filter->asked[i] - filter->shift[i]) - 2.0f * w * filter->rate[i];
        rate[i] = filter->rate[i] + dt * acceleration;
    }
    speed = sqrtf(rate[0] * rate[0] + rate[1] * rate[1] + rate[2] * rate[2]);
    if (speed > filter->speed_limit) {
        float factor = filter->speed_limit / speed;
        for (i = 0; i < 3; ++i) {
            rate[i] *= factor;
        }
    }
    for (i = 0; i < 3; ++i) {
        filter->rate[i] = rate[i];
        filter->shift[i] += dt * rate[i];
    }
    return HG_OK;
}

hg_status hg_flown_load_mass(const hg_bundle *bundle, const hg_tracking *tracking, double t,
                             double *mass)
{
    hg_status status;
    if (bundle == NULL || tracking == NULL || mass == NULL) {
        return HG_ERR_NULL;
    }
    t = bundle->header.duration < t ? bundle->header.duration : t;
    status = hg_load_mass_at(bundle, t, mass);
    if (status == HG_OK && tracking->unloaded) {
        *mass = (double)tracking->hook_mass;
    }
    return status;
}

hg_status hg_flown_reference(const hg_bundle *bundle, const hg_tracking *tracking, double t,
                             float xi_ref[HG_STATES], float u_ref[HG_INPUTS])
{
    float ahead[HG_STATES];
    double lead, mass_time, mass = 0.0;
    hg_status status;
    unsigned i;
    if (tracking == NULL) {
        return HG_ERR_NULL;
    }
    status = hg_reference_at(bundle, t, xi_ref, u_ref);
    if (status != HG_OK) {
        return status;
    }
    lead = tracking->feedforward_lead;
    if (lead != 0.0) {
        status = hg_reference_at(bundle, t + lead, ahead, u_ref);
        if (status != HG_OK) {
            return status;
        }
    }
    for (i = 0; i < 3; ++i) {
        xi_ref[i] += tracking->shift[i];
        xi_ref[3 + i] += tracking->shift_rate[i];
    }
    if (tracking->unloaded) {
        mass_time = t + lead;
        mass_time = bundle->header.duration < mass_time ? bundle->header.duration : mass_time;
        status = hg_load_mass_at(bundle, mass_time, &mass);
        if (status != HG_OK) {
            return status;
        }
        u_ref[0] -= ((float)mass - tracking->hook_mass) * tracking->gravity;
    }
    return HG_OK;
}

hg_status hg_track(const hg_bundle *bundle, const hg_tracking *tracking,
                   const hg_limits *limits, double t, const float xi[HG_STATES],
                   float u[HG_INPUTS])
{
    float xi_ref[HG_STATES], u_ref[HG_INPUTS], gain[HG_GAIN_CHANNELS];
    hg_status status = hg_flown_reference(bundle, tracking, t, xi_ref, u_ref);
    if (status == HG_OK) {
        status = hg_gains_at(bundle, t, gain);
    }
    if (status == HG_OK) {
        status = hg_control_law(xi, xi_ref, u_ref, gain, limits, u);
    }
    return status;
}

/* f = inverse * (the input's entries first .. last - 1, the others taken as 0). */
static void rotor_thrusts(const float inverse[HG_ROTORS * HG_INPUTS], const float u[HG_INPUTS],
                          unsigned first, unsigned last, float f[HG_ROTORS])
{
    unsigned r, c;
    for (r = 0; r < HG_ROTORS; ++r) {
        float sum = 0.0f;
        for (c = first; c < last; ++c) {
            sum += inverse[HG_INPUTS * r + c] * u[c];
        }
        f[r] = sum;
    }
}

/* Largest s in [0, 1] with 0 <= base + s direction <= high on every rotor (base inside). */
static float largest_scale(const float base[HG_ROTORS], const float direction[HG_ROTORS],
                           float high)
{
    float scale = 1.0f;
    unsigned r;
    for (r = 0; r < HG_ROTORS; ++r) {
        float f0 = base[r], d = direction[r], limit = scale;
        if (d > 0.0f && f0 + d > high) {
            limit = (high - f0) / d;
        } else if (d < 0.0f && f0 + d < 0.0f) {
            limit = -f0 / d;
        }
        scale = limit < scale ? limit : scale;
    }
    return scale > 0.0f ? scale : 0.0f;
}

hg_status hg_mix(const float u[HG_INPUTS], const float inverse[HG_ROTORS * HG_INPUTS],
                 float rotor_max, float thrust[HG_ROTORS])
{
    float v[HG_INPUTS], wanted[HG_ROTORS], base[HG_ROTORS], tilt[HG_ROTORS], yaw[HG_ROTORS];
    float tilt_scale, yaw_scale;
    unsigned r;
    int fits = 1;
    if (u == NULL || inverse == NULL || thrust == NULL) {
        return HG_ERR_NULL;
    }
    for (r = 0; r < HG_ROTORS; ++r) {
        thrust[r] = 0.0f;
    }
    if (!all_finite(u, HG_INPUTS) || !all_finite(inverse, HG_ROTORS * HG_INPUTS) ||
        !isfinite(rotor_max) || !(rotor_max > 0.0f)) {
        return HG_ERR_NOT_FINITE;
    }
    for (r = 0; r < HG_INPUTS; ++r) {
        v[r] = u[r];
    }
    v[0] = clamp(u[0], 0.0f, (float)HG_ROTORS * rotor_max);
    rotor_thrusts(inverse, v, 0, HG_INPUTS, wanted);
    for (r = 0; r < HG_ROTORS; ++r) {
        fits = fits && wanted[r] >= 0.0f && wanted[r] <= rotor_max;
    }
    if (fits) { /* reachable as it is (yaw may be what keeps a rotor above zero) */
        for (r = 0; r < HG_ROTORS; ++r) {
            thrust[r] = wanted[r];
        }
        return HG_OK;
    }
    rotor_thrusts(inverse, v, 0, 1, base);
    rotor_thrusts(inverse, v, 1, 3, tilt);
    rotor_thrusts(inverse, v, 3, 4, yaw);
    tilt_scale = largest_scale(base, tilt, rotor_max);
    for (r = 0; r < HG_ROTORS; ++r) {
        base[r] += tilt_scale * tilt[r];
    }
    yaw_scale = tilt_scale == 1.0f ? largest_scale(base, yaw, rotor_max) : 0.0f;
    for (r = 0; r < HG_ROTORS; ++r) {
        thrust[r] = clamp(base[r] + yaw_scale * yaw[r], 0.0f, rotor_max);
    }
    return HG_OK;
}
