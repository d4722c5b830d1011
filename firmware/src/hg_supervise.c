/*
 * The flight supervisor (hg_core.h): which mode the drone is in, where its set point is, and
 * the failsafes that override the station. The controller reads the result: in PLAN it
 * tracks the flying plan (hg_track), in HOVER and LAND it holds the set point with the
 * hover gains (in LAND without the hook's states, which touch the ground first).
 */
#include "hg_mission.h"

#include <math.h>
#include <string.h>

static int motors_on(int mode)
{
    return mode == HG_MODE_HOVER || mode == HG_MODE_PLAN || mode == HG_MODE_LAND;
}

static int finite3(const float p[3])
{
    return isfinite(p[0]) && isfinite(p[1]) && isfinite(p[2]);
}

static int outside(const hg_fence *f, const float p[3])
{
    double m = f->margin, x = (double)p[0], y = (double)p[1], z = (double)p[2];
    return x < f->min[0] - m || y < f->min[1] - m || x > f->max[0] + m || y > f->max[1] + m ||
           z > f->max[2] + m;
}

void hg_supervisor_init(hg_supervisor *s)
{
    if (s != NULL) {
        memset(s, 0, sizeof *s);
        s->out.mode = HG_MODE_OFF;
        s->hover_until = (double)INFINITY;
    }
}

/* The set point at `position`, `yaw` where they are finite; the set point kept where not
 * (a failsafe acting on an estimate gone bad still gets a set point that is a number). */
static void aim(hg_supervisor *s, const float position[3], float yaw)
{
    if (finite3(position)) {
        memcpy(s->out.position, position, sizeof s->out.position);
    }
    s->out.yaw = isfinite(yaw) ? yaw : s->out.yaw;
}

static void hold(hg_supervisor *s, const float position[3], float yaw, double until)
{
    aim(s, position, yaw);
    s->moving = 0;
    s->hover_until = until;
    s->out.mode = HG_MODE_HOVER;
}

int hg_supervisor_hold(hg_supervisor *s, const float position[3], float yaw, double until)
{
    if (s == NULL || position == NULL || !finite3(position) || !isfinite(yaw) || isnan(until)) {
        return 0;
    }
    hold(s, position, yaw, until);
    return 1;
}

static void land(hg_supervisor *s, hg_mission *m, const float position[3], float yaw)
{
    aim(s, position, yaw);
    s->moving = 0;
    s->bottom_count = s->bottom_next = 0;
    s->out.mode = HG_MODE_LAND;
    hg_mission_abandon(m);
}

static void motors_off(hg_supervisor *s, hg_mission *m, int mode)
{
    s->out.mode = mode;
    s->moving = 0;
    hg_mission_abandon(m);
}

int hg_supervisor_takeoff(hg_supervisor *s, double time, const float position[3], float yaw,
                          float height, double duration)
{
    int mode;
    if (s == NULL || position == NULL || !isfinite(time) || !finite3(position) ||
        !isfinite(yaw) || !isfinite(height) || !isfinite(duration)) {
        return 0;
    }
    mode = s->out.mode;
    if (mode != HG_MODE_OFF && mode != HG_MODE_LANDED && mode != HG_MODE_HOVER) {
        return 0;
    }
    s->out.failsafe = HG_FAILSAFE_NONE;
    memcpy(s->out.position, position, sizeof s->out.position);
    memcpy(s->move_from, position, sizeof s->move_from);
    memcpy(s->move_to, position, sizeof s->move_to);
    s->move_to[2] = height;
    s->out.yaw = yaw;
    s->move_start = time;
    s->move_duration = duration > 1e-3 ? duration : 1e-3;
    s->moving = 1;
    s->hover_until = (double)INFINITY;
    s->out.mode = HG_MODE_HOVER;
    return 1;
}

int hg_supervisor_goto(hg_supervisor *s, double time, const float target[3], float yaw,
                       double duration)
{
    if (s == NULL || target == NULL || !isfinite(time) || !finite3(target) ||
        isinf(yaw) || !isfinite(duration) || s->out.mode != HG_MODE_HOVER) {
        return 0;
    }
    memcpy(s->move_from, s->out.position, sizeof s->move_from);
    memcpy(s->move_to, target, sizeof s->move_to);
    s->out.yaw = isnan(yaw) ? s->out.yaw : yaw;
    s->move_start = time;
    s->move_duration = duration > 1e-3 ? duration : 1e-3;
    s->moving = 1;
    return 1;
}

int hg_supervisor_land(hg_supervisor *s, hg_mission *m, const float position[3], float yaw)
{
    if (s == NULL || position == NULL || !finite3(position) || !isfinite(yaw) ||
        (s->out.mode != HG_MODE_HOVER && s->out.mode != HG_MODE_PLAN)) {
        return 0;
    }
    land(s, m, position, yaw);
    return 1;
}

void hg_supervisor_stop(hg_supervisor *s, hg_mission *m)
{
    if (s == NULL) {
        return;
    }
    motors_off(s, m, s->out.mode == HG_MODE_OFF ? HG_MODE_OFF : HG_MODE_LANDED);
}

/* The failsafes, checked once per tick while the motors run (latched). */
static void check_failsafes(hg_supervisor *s, const hg_supervisor_config *c, hg_mission *m,
                            const hg_flight_input *in)
{
    int reason = HG_FAILSAFE_NONE;
    if (s->out.failsafe != HG_FAILSAFE_NONE) {
        return;
    }
    if (in->pose_age > c->pose_timeout) {
        reason = HG_FAILSAFE_POSE;
    } else if (in->link_age > c->link_timeout) {
        reason = HG_FAILSAFE_LINK;
    } else if (outside(&c->fence, in->position)) {
        reason = HG_FAILSAFE_GEOFENCE;
    }
    if (reason == HG_FAILSAFE_NONE) {
        return;
    }
    s->out.failsafe = reason;
    s->out.events |= HG_EVENT_FAILSAFE;
    hg_mission_abandon(m);
    if (reason == HG_FAILSAFE_GEOFENCE) {
        land(s, m, in->position, in->yaw);
    } else if (s->out.mode != HG_MODE_LAND) {
        hold(s, in->position, in->yaw, in->time + c->failsafe_hover);
    }
}

/* The landing set point one tick further down; touchdown and stall at the bottom. */
static void descend(hg_supervisor *s, const hg_supervisor_config *c, hg_mission *m,
                    const hg_flight_input *in)
{
    float z = in->position[2];
    double lowered = (double)s->out.position[2] - c->landing_step;
    uint32_t window = c->stall_samples + 1u, i;
    float low, high;
    int stalled;
    s->out.position[2] = (float)(lowered > c->touchdown_floor ? lowered : c->touchdown_floor);
    if ((double)s->out.position[2] > c->touchdown_height) {
        return;
    }
    s->bottom[s->bottom_next] = z;
    s->bottom_next = (s->bottom_next + 1u) % window;
    s->bottom_count += s->bottom_count < window ? 1u : 0u;
    low = high = z;
    for (i = 0; i < s->bottom_count; ++i) {
        low = s->bottom[i] < low ? s->bottom[i] : low;
        high = s->bottom[i] > high ? s->bottom[i] : high;
    }
    stalled = s->bottom_count == window && (double)(high - low) < c->stall_motion;
    if (stalled && (double)z > c->touchdown_height + c->stall_hold_above) {
        /* never cut far above the ground: the hook rests on something high */
        hold(s, in->position, in->yaw, in->time + c->failsafe_hover);
        s->out.events |= HG_EVENT_STALL_HOLD;
        return;
    }
    if (stalled || (double)z <= c->touchdown_height + c->touchdown_tolerance) {
        motors_off(s, m, HG_MODE_LANDED);
        s->out.events |= HG_EVENT_TOUCHDOWN;
    }
}

int hg_supervise(hg_supervisor *s, const hg_supervisor_config *c, hg_mission *m,
                 const hg_flight_input *in)
{
    if (s == NULL || c == NULL || in == NULL) {
        return HG_MODE_OFF;
    }
    s->out.events = 0;
    if (m != NULL) {
        m->now = in->time;
    }
    if (c->stall_samples + 1u > HG_STALL_SAMPLES) {
        motors_off(s, m, s->out.mode == HG_MODE_OFF ? HG_MODE_OFF : HG_MODE_LANDED);
        return s->out.mode;
    }
    if (motors_on(s->out.mode)) {
        check_failsafes(s, c, m, in);
        if (s->out.mode == HG_MODE_HOVER && in->time >= s->hover_until) {
            land(s, m, in->position, in->yaw);
        }
    }
    if (s->out.mode == HG_MODE_HOVER || s->out.mode == HG_MODE_PLAN) {
        int waiting = hg_mission_pending_slot(m) >= 0;
        if (hg_mission_switch(m, in->time)) {
            s->out.mode = HG_MODE_PLAN;
            s->moving = 0;
            s->out.events |= HG_EVENT_SWITCHED;
        } else if (waiting && hg_mission_pending_slot(m) < 0) {
            s->out.events |= HG_EVENT_DROPPED; /* borrowed gains, no plan to lend them */
        }
    }
    if (s->out.mode == HG_MODE_LAND) {
        descend(s, c, m, in);
    } else if (s->out.mode == HG_MODE_HOVER && s->moving) {
        double progress = (in->time - s->move_start) / s->move_duration;
        float share;
        int k;
        progress = progress > 0.0 ? (progress < 1.0 ? progress : 1.0) : 0.0; /* NaN: 0 */
        share = (float)progress;
        for (k = 0; k < 3; ++k) {
            s->out.position[k] = s->move_from[k] + share * (s->move_to[k] - s->move_from[k]);
        }
    }
    return s->out.mode;
}
