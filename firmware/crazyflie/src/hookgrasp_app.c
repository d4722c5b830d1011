/*
 * hookgrasp mission app for the Crazyflie 2.x: the glue between crazyflie-firmware and the
 * portable core (../core = firmware/src, API in hg_core.h and hg_mission.h).
 *
 * - app channel: every packet to hg_app_handle (chunked upload into two slots, TIME, START,
 *   SHIFT, VERSION), its reply sent back; a SHIFT of the flying plan goes to the shift filter
 *   (hg_shift_ask: the asked shift and the "no payload" flag);
 * - CRTP port 1, channel 1: the rod's mocap pose (7 floats: position, quaternion x y z w),
 *   turned into the hook angles alpha, beta and their rates; its arrival feeds the pose
 *   watchdog;
 * - CRTP port 8 (the high-level commander's): a copy of every packet, next to the commander's
 *   own queue; take-off, go-to, land and stop become the supervisor's (hg_supervisor_takeoff,
 *   _goto, _land, _stop), one call per packet, as sim_bridge/fake_crazyflie.py and
 *   sim_bridge/firmware.py (on_command) map them; the commander's set point is not flown;
 * - out-of-tree controller at 500 Hz: those commands, then the flight supervisor
 *   (hg_supervise: plan switch, failsafes, landing); in PLAN the tracking law (hg_track) as
 *   force and torques (with the plan's own gains, or those a replan's head borrowed at its
 *   switch: a borrowing plan with no plan flying at its start is dropped, the hover goes on),
 *   on the reference moved by the shift filter (stepped every tick, hg_shift_switch at a
 *   switch to another plan, hg_shift_reset at the plan's end) and without the payload's
 *   weight while the station says "no payload"; in HOVER and LAND the stock PID
 *   to the supervisor's set point; motors off in OFF and LANDED, and a stop when the stock
 *   supervisor no longer lets the motors run (emergency stop, tumble, lock);
 * - log groups mission (state, slot, plan_id) and hook (alpha, beta), as the station reads
 *   them, and shift (the applied shift, unloaded); param group hookgrasp (watchdog, landing
 *   and fence limits, the shift filter's settings).
 *
 * Everything the controller and the app task share is used under `lock` only; the sim's
 * DroneFirmware (sim_bridge/firmware.py) is the reference for what is called when.
 *
 * Not built for the drone in the hookgrasp repository (no crazyflie-firmware tree there):
 * see README.md; tests/test_firmware_crazyflie_app.py builds it on the host against the
 * stand-in headers of test/stubs.
 */
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "FreeRTOS.h"
#include "queue.h"
#include "semphr.h"
#include "task.h"

#include "app.h"
#include "app_channel.h"
#include "controller.h"
#include "controller_pid.h"
#include "crtp.h"
#include "log.h"
#include "param.h"
#include "supervisor.h"
#include "usec_time.h"

#define DEBUG_MODULE "HOOKGRASP"
#include "debug.h"

#include "../core/hg_mission.h"

#define ROD_PORT 1
#define ROD_CHANNEL 1
#define DEG (3.14159265f / 180.0f)

/* The high-level commander's packets (byte 0 the command, byte 1 the group mask, then the
 * command's little-endian fields: crazyflie-firmware's crtp_commander_high_level.c, the
 * station's drivers/crazyflie/app_link.py). */
#define HL_LAND_OLD 2        /* the deprecated land (cmd, group, height, duration) */
#define HL_STOP 3            /* cmd, group */
#define HL_GO_TO 4           /* cmd, group, relative, x, y, z, yaw, duration: 23 bytes */
#define HL_TAKEOFF_2 7       /* cmd, group, height, yaw, useCurrentYaw, duration: 15 bytes */
#define HL_LAND_2 8          /* the same layout as take-off 2 */
#define HL_LAND_VELOCITY 10  /* cmd, group, height, relative, yaw, useCurrentYaw, velocity */
#define HL_GO_TO_SIZE 23
#define HL_TAKEOFF_SIZE 15
#define HL_QUEUE_LENGTH 8    /* the station sends each command three times */

static hg_app app;                /* the two slots' and the borrowed gains' buffers: ~45 KB */
static hg_supervisor supervisor;
static hg_shift shift;            /* the station's shift as it is applied */
static SemaphoreHandle_t lock;    /* app task vs stabilizer task; NULL until appMain's setup */
static StaticSemaphore_t lockBuffer;

/* One high-level command as it came (decoded in the CRTP task, applied by the controller). */
typedef enum { HL_DO_TAKEOFF = 1, HL_DO_GOTO, HL_DO_LAND, HL_DO_STOP } hlKind;
typedef struct hlCommand {
    float target[3];     /* go-to [m, world] */
    float height;        /* take-off [m] */
    float yaw;           /* [rad] */
    float duration;      /* [s] */
    uint8_t kind;        /* hlKind */
    uint8_t currentYaw;  /* take-off: keep the estimate's yaw */
} hlCommand;
static QueueHandle_t hlQueue;     /* CRTP task -> stabilizer task */
static StaticQueue_t hlQueueBuffer;
static uint8_t hlQueueStorage[HL_QUEUE_LENGTH * sizeof(hlCommand)];
static paramVarId_t hlGroupMask;  /* the commander's hlCommander.groupmask */

/* parameters (param group hookgrasp) */
static float poseTimeout = 0.5f, linkTimeout = 0.5f, failsafeHover = 1.0f;
static float landingSpeed = 0.3f, rodLength = 0.4f, groundZ = 0.0f;
static float fenceHalfWidth = 2.5f, fenceTop = 2.6f, fenceMargin = 0.3f;
static float feedforwardLead = 0.03f, hookMass = 0.01f;
static float thrustMax = 8.0f, torqueMax = 0.3f;
/* the shift filter's (read-only: taken once, at boot), the simulation's FirmwareConfig
 * (sim_bridge/firmware_config.py: shift_bandwidth, shift_speed_limit, shift_limit) */
static float shiftBandwidth = 12.0f, shiftSpeedLimit = 0.6f, shiftLimit = 0.15f;

/* the rod pose (written by the CRTP task, read by the stabilizer: 32-bit words, atomic on
 * the Cortex-M4); its stamp is usecTimestamp's low 32 bits (ages taken modulo 2^32 us) */
static float hookAlpha, hookBeta, hookAlphaRate, hookBetaRate;
static uint32_t rodPoseUs;
static bool rodPoseSeen;

/* log group mission */
static uint8_t missionState, missionSlot, missionSlots = HG_SLOTS;
static uint32_t missionPlanId;

static void rodPose(CRTPPacket *packet)
{
    float f[7], down[3], alpha, beta, dt;
    uint32_t now = (uint32_t)usecTimestamp();
    if (packet->channel != ROD_CHANNEL || packet->size != sizeof f) {
        return;
    }
    memcpy(f, packet->data, sizeof f);
    /* down = -R e3 of the rod's attitude (quaternion x, y, z, w) */
    down[0] = -2.0f * (f[3] * f[5] + f[6] * f[4]);
    down[1] = -2.0f * (f[4] * f[5] - f[6] * f[3]);
    down[2] = -(1.0f - 2.0f * (f[3] * f[3] + f[4] * f[4]));
    alpha = asinf(fmaxf(-1.0f, fminf(1.0f, down[1])));
    beta = atan2f(-down[0], -down[2]);
    dt = (float)(uint32_t)(now - rodPoseUs) * 1e-6f;
    if (rodPoseSeen && dt > 0.0f && dt < 0.1f) {
        hookAlphaRate = 0.7f * hookAlphaRate + 0.3f * (alpha - hookAlpha) / dt;
        hookBetaRate = 0.7f * hookBetaRate + 0.3f * (beta - hookBeta) / dt;
    }
    hookAlpha = alpha;
    hookBeta = beta;
    rodPoseUs = now;
    rodPoseSeen = true;
}

static void configure(hg_supervisor_config *c)
{
    double touchdown = (double)(groundZ + rodLength) + 0.075;
    memset(c, 0, sizeof *c);
    c->fence.min[0] = c->fence.min[1] = -(double)fenceHalfWidth;
    c->fence.max[0] = c->fence.max[1] = (double)fenceHalfWidth;
    c->fence.max[2] = (double)fenceTop;
    c->fence.margin = (double)fenceMargin;
    c->pose_timeout = (double)poseTimeout;
    c->link_timeout = (double)linkTimeout;
    c->failsafe_hover = (double)failsafeHover;
    c->landing_step = (double)landingSpeed / 500.0;
    c->touchdown_height = touchdown;
    c->touchdown_floor = touchdown - 0.075;
    c->touchdown_tolerance = 0.02;
    c->stall_motion = 0.01;
    c->stall_hold_above = 0.15;
    c->stall_samples = 500;
}

/* The station's SHIFT (sim_bridge/firmware.py on_shift): the flying plan's goes to the
 * filter, its "no payload" the latest word (a late grasp undoes it); one of another plan, or
 * outside PLAN, is dropped. Under the lock. */
static void shiftAsked(void)
{
    const hg_shift_command *command = hg_app_shift(&app);
    const hg_bundle *plan = hg_mission_flying(&app.mission, NULL);
    if (supervisor.out.mode == HG_MODE_PLAN && plan != NULL &&
        plan->header.plan_id == command->plan_id) {
        hg_shift_ask(&shift, command->shift, (int32_t)command->unloaded);
    }
}

static float packetFloat(const CRTPPacket *packet, int offset)
{
    float value;
    memcpy(&value, &packet->data[offset], sizeof value);
    return value;
}

/* A packet on the high-level commander's port, in the CRTP task.
 *
 * Why the packets and not the commander's set point: the commander plans from its own history
 * (a go-to while it flies starts from its last goal, planner.c plan_go_to), so after a plan
 * its set point is still the take-off's hover point, and a land or a stop only shows in it as
 * a descent to z = 0 and then the null set point. crtpCommanderHighLevelTellState does not
 * help: it seeds only a take-off, a land, a spiral, a trajectory or a go-to from a stopped or
 * disabled planner, and while the planner flies the commander overwrites it every 10 ms.
 * Disabling the planner (crtpCommanderHighLevelDisable) would starve the stock supervisor's
 * set-point watchdog (500 ms: level out; 2 s: motors stopped). So the commander runs on, its
 * set point only feeding that watchdog, and the app reads what it was told: the CRTP RX task
 * (crtp.c, crtpRxTask) gives every packet of a port to the port's task queue and then to the
 * port's callback if one is registered; the commander takes its packets from its queue and
 * registers no callback, so this one gets each command the commander gets, in order
 * (commands an onboard app gives through the commander's C functions are not seen).
 *
 * One supervisor call per packet, as sim_bridge/fake_crazyflie.py (_high_level) and
 * sim_bridge/firmware.py (on_command) make them: take-off 2 and the absolute go-to with finite
 * numbers (a relative go-to, the other take-offs and go-tos, a spiral or a trajectory are not
 * the sim's: the drone holds its set point), any land (also the deprecated one and the one
 * with a velocity: whatever asks to land, lands) and the stop. A packet for another group
 * (the commander's hlCommander.groupmask) is not this drone's. */
static void highLevelPacket(CRTPPacket *packet)
{
    hlCommand command;
    uint8_t group;
    unsigned mine;
    if (packet->size < 2) {
        return;
    }
    group = packet->data[1];
    mine = PARAM_VARID_IS_VALID(hlGroupMask) ? paramGetUint(hlGroupMask) : 0u;
    if (group != 0 && (group & mine) == 0) {
        return;
    }
    memset(&command, 0, sizeof command);
    switch (packet->data[0]) {
    case HL_STOP:
        command.kind = HL_DO_STOP;
        break;
    case HL_LAND_OLD:
    case HL_LAND_2:
    case HL_LAND_VELOCITY:
        command.kind = HL_DO_LAND; /* from where the drone is, at landingSpeed */
        break;
    case HL_TAKEOFF_2:
        if (packet->size != HL_TAKEOFF_SIZE) {
            return;
        }
        command.kind = HL_DO_TAKEOFF;
        command.height = packetFloat(packet, 2);
        command.yaw = packetFloat(packet, 6);
        command.currentYaw = packet->data[10] != 0;
        command.duration = packetFloat(packet, 11);
        if (!isfinite(command.height) || !isfinite(command.duration) ||
            (!command.currentYaw && !isfinite(command.yaw))) {
            return;
        }
        break;
    case HL_GO_TO:
        if (packet->size != HL_GO_TO_SIZE || packet->data[2] != 0) {
            return; /* relative go-tos are not the sim's */
        }
        command.kind = HL_DO_GOTO;
        command.target[0] = packetFloat(packet, 3);
        command.target[1] = packetFloat(packet, 7);
        command.target[2] = packetFloat(packet, 11);
        command.yaw = packetFloat(packet, 15);
        command.duration = packetFloat(packet, 19);
        if (!isfinite(command.target[0]) || !isfinite(command.target[1]) ||
            !isfinite(command.target[2]) || !isfinite(command.yaw) ||
            !isfinite(command.duration) || !(command.duration > 0.0f)) {
            return;
        }
        break;
    default:
        return;
    }
    (void)xQueueSend(hlQueue, &command, 0); /* full (a flood): dropped */
}

/* A high-level command at the controller's tick (sim_bridge/firmware.py on_command): take-off
 * from the estimate (refused while the stock supervisor cannot fly, as the commander refuses
 * it), go-to in HOVER from the supervisor's set point (a plan's end point after a plan), land
 * from the estimate, stop. Refusals are the supervisor's (hg_supervisor_*). Under the lock. */
static void highLevelCommand(const hlCommand *command, double now, const float xi[HG_STATES])
{
    switch (command->kind) {
    case HL_DO_TAKEOFF:
        if (supervisorCanFly()) {
            hg_supervisor_takeoff(&supervisor, now, xi,
                                  command->currentYaw ? xi[HG_YAW] : command->yaw,
                                  command->height, (double)command->duration);
        }
        break;
    case HL_DO_GOTO:
        hg_supervisor_goto(&supervisor, now, command->target, command->yaw,
                           (double)command->duration);
        break;
    case HL_DO_LAND:
        hg_supervisor_land(&supervisor, &app.mission, xi, xi[HG_YAW]);
        break;
    case HL_DO_STOP:
        hg_supervisor_stop(&supervisor, &app.mission);
        break;
    default:
        break;
    }
}

void appMain(void)
{
    hg_fence fence;
    uint8_t packet[APPCHANNEL_MTU], reply[APPCHANNEL_MTU];
    size_t length, replyLength;
    hg_supervisor_config c;
    SemaphoreHandle_t mutex;
    configure(&c);
    fence = c.fence;
    mutex = xSemaphoreCreateMutexStatic(&lockBuffer);
    hlQueue = xQueueCreateStatic(HL_QUEUE_LENGTH, sizeof(hlCommand), hlQueueStorage,
                                 &hlQueueBuffer);
    hlGroupMask = paramGetVarId("hlCommander", "groupmask");
    hg_app_init(&app, &fence);
    hg_supervisor_init(&supervisor);
    if (hg_shift_init(&shift, shiftBandwidth, shiftSpeedLimit, shiftLimit,
                      1.0f / (float)RATE_500_HZ) != HG_OK) {
        DEBUG_PRINT("hookgrasp app: shift filter settings refused\n"); /* edited defaults */
    }
    portMEMORY_BARRIER(); /* the setup above is done before the controller sees the lock */
    lock = mutex;         /* (the controller may run first: motors off until then) */
    crtpRegisterPortCB(ROD_PORT, rodPose);
    crtpRegisterPortCB(CRTP_PORT_SETPOINT_HL, highLevelPacket);
    DEBUG_PRINT("hookgrasp app: %u-byte slots\n", (unsigned)HG_MAX_BUNDLE_SIZE);
    while (1) {
        length = appchannelReceiveDataPacket(packet, sizeof packet, APPCHANNEL_WAIT_FOREVER);
        if (length == 0) {
            continue;
        }
        xSemaphoreTake(lock, portMAX_DELAY);
        if (hg_app_handle(&app, packet, length, usecTimestamp(), reply, &replyLength) ==
            HG_APP_SHIFT) {
            shiftAsked();
        }
        xSemaphoreGive(lock);
        if (replyLength > 0) {
            appchannelSendDataPacketBlock(reply, replyLength);
        }
    }
}

void controllerOutOfTreeInit(void)
{
    controllerPidInit();
}

bool controllerOutOfTreeTest(void)
{
    return controllerPidTest();
}

/* The estimate xi of hg_core.h from the stock estimator and the rod pose. */
static void estimate(const state_t *state, const sensorData_t *sensors, float xi[HG_STATES])
{
    xi[0] = state->position.x;
    xi[1] = state->position.y;
    xi[2] = state->position.z;
    xi[3] = state->velocity.x;
    xi[4] = state->velocity.y;
    xi[5] = state->velocity.z;
    xi[6] = state->attitude.roll * DEG;
    xi[7] = -state->attitude.pitch * DEG; /* the legacy attitude's pitch is inverted */
    xi[8] = state->attitude.yaw * DEG;
    xi[9] = sensors->gyro.x * DEG;
    xi[10] = sensors->gyro.y * DEG;
    xi[11] = sensors->gyro.z * DEG;
    xi[12] = hookAlpha;
    xi[13] = hookBeta;
    xi[14] = hookAlphaRate;
    xi[15] = hookBetaRate;
}

/* A plan began to fly (sim_bridge/firmware.py _switch_plans): the new reference already
 * includes the shift it carries, the filter takes it off; a plan's tail (the same plan id as
 * the one flying until now) keeps what the station said of its head. */
static void plan_switched(int wasFlying, uint32_t wasPlanId)
{
    const hg_bundle *plan = hg_mission_flying(&app.mission, NULL);
    if (plan != NULL && !(wasFlying && plan->header.plan_id == wasPlanId)) {
        hg_shift_switch(&shift, plan->header.carried_shift);
    }
}

/* PLAN (sim_bridge/firmware.py _fly_plan): the shift filter's step, then one hg_track of the
 * flying plan with the applied shift and "no payload", or the hover at its end (moved by the
 * shift) once it is over. */
static void fly_plan(control_t *control, double now, const float xi[HG_STATES])
{
    const hg_limits limits = {0.0f, thrustMax, {torqueMax, torqueMax, torqueMax}};
    hg_tracking tracking = {(double)feedforwardLead, {0}, {0}, hookMass, 9.81f, 0};
    double start;
    const hg_bundle *plan = hg_mission_flying(&app.mission, &start);
    float u[HG_INPUTS], end[HG_STATES], uEnd[HG_INPUTS];
    int i;
    if (plan == NULL) {
        return;
    }
    missionPlanId = plan->header.plan_id;
    hg_shift_step(&shift);
    if (now - start >= plan->header.duration) {
        if (hg_reference_at(plan, plan->header.duration, end, uEnd) == HG_OK) {
            for (i = 0; i < 3; ++i) {
                end[i] += shift.shift[i];
            }
            hg_mission_finish(&app.mission);
            hg_shift_reset(&shift);
            hg_supervisor_hold(&supervisor, end, end[HG_YAW], (double)INFINITY);
        }
        return;
    }
    memcpy(tracking.shift, shift.shift, sizeof tracking.shift);
    memcpy(tracking.shift_rate, shift.rate, sizeof tracking.shift_rate);
    tracking.unloaded = shift.unloaded;
    if (hg_track(plan, &tracking, &limits, now - start, xi, u) != HG_OK) {
        /* the law refused the estimate or the plan: land from here; with an estimate that
         * is not finite there is no "here" to land from, and the motors stop */
        if (!hg_supervisor_land(&supervisor, &app.mission, xi, xi[HG_YAW])) {
            hg_supervisor_stop(&supervisor, &app.mission);
        }
        return;
    }
    control->controlMode = controlModeForceTorque;
    control->thrustSi = u[0];
    control->torqueX = u[1];
    control->torqueY = u[2];
    control->torqueZ = u[3];
}

void controllerOutOfTree(control_t *control, const setpoint_t *setpoint,
                         const sensorData_t *sensors, const state_t *state,
                         const stabilizerStep_t tick)
{
    static hg_supervisor_config c;
    static setpoint_t hover;
    hg_flight_input in;
    hlCommand command;
    float xi[HG_STATES];
    int mode = supervisor.out.mode;
    SemaphoreHandle_t mutex = lock;
    (void)setpoint; /* the high-level commander's: its commands are read (highLevelPacket) */
    if (mutex == NULL) {
        mode = HG_MODE_OFF; /* appMain has not set up the app yet: motors off */
    } else if (RATE_DO_EXECUTE(RATE_500_HZ, tick) && xSemaphoreTake(mutex, 0) == pdTRUE) {
        /* the plan flown until now (sim_bridge/firmware.py: _flying), for plan_switched */
        const hg_bundle *flown = mode == HG_MODE_PLAN ? hg_mission_flying(&app.mission, NULL)
                                                      : NULL;
        uint32_t flownPlanId = flown != NULL ? flown->header.plan_id : 0u;
        configure(&c);
        estimate(state, sensors, xi);
        in.time = (double)usecTimestamp() * 1e-6;
        in.pose_age = rodPoseSeen ? (double)(uint32_t)((uint32_t)usecTimestamp() - rodPoseUs) * 1e-6
                                  : (double)INFINITY;
        in.link_age = 0.0; /* no radio watchdog of its own: the rod pose comes by radio */
        memcpy(in.position, xi, sizeof in.position);
        in.yaw = xi[HG_YAW];
        /* the station's take-offs, go-tos, landings and stops since the last tick, in order
         * (sim_bridge/firmware.py: on_command between two ticks) */
        while (xQueueReceive(hlQueue, &command, 0) == pdTRUE) {
            highLevelCommand(&command, in.time, xi);
        }
        /* the stock supervisor stopped the motors (emergency stop, tumble, set-point watchdog,
         * lock): so does this one, as the sim's emergency stop (never to fly on by itself) */
        if ((supervisor.out.mode == HG_MODE_HOVER || supervisor.out.mode == HG_MODE_PLAN ||
             supervisor.out.mode == HG_MODE_LAND) &&
            !supervisorAreMotorsAllowedToRun()) {
            hg_supervisor_stop(&supervisor, &app.mission);
        }
        mode = hg_supervise(&supervisor, &c, &app.mission, &in);
        if (supervisor.out.events & HG_EVENT_SWITCHED) {
            plan_switched(flown != NULL, flownPlanId);
        }
        if (mode == HG_MODE_PLAN) {
            fly_plan(control, in.time, xi);
            mode = supervisor.out.mode;
        }
        missionState = (uint8_t)mode;
        missionSlot = (uint8_t)(app.mission.flying >= 0 ? app.mission.flying : 0);
        xSemaphoreGive(mutex);
    }
    if (mode == HG_MODE_HOVER || mode == HG_MODE_LAND) {
        memset(&hover, 0, sizeof hover);
        hover.mode.x = hover.mode.y = hover.mode.z = modeAbs;
        hover.mode.yaw = modeAbs;
        hover.position.x = supervisor.out.position[0];
        hover.position.y = supervisor.out.position[1];
        hover.position.z = supervisor.out.position[2];
        hover.attitude.yaw = supervisor.out.yaw / DEG;
        controllerPid(control, &hover, sensors, state, tick);
    } else if (mode != HG_MODE_PLAN) {
        control->controlMode = controlModeForceTorque;
        control->thrustSi = 0.0f;
        control->torqueX = control->torqueY = control->torqueZ = 0.0f;
    }
}

LOG_GROUP_START(mission)
LOG_ADD(LOG_UINT8, state, &missionState)
LOG_ADD(LOG_UINT8, slot, &missionSlot)
LOG_ADD(LOG_UINT32, plan_id, &missionPlanId)
LOG_GROUP_STOP(mission)

LOG_GROUP_START(hook)
LOG_ADD(LOG_FLOAT, alpha, &hookAlpha)
LOG_ADD(LOG_FLOAT, beta, &hookBeta)
LOG_GROUP_STOP(hook)

/* the applied shift s [m, world] and "no payload" (32-bit words, read by the log task) */
LOG_GROUP_START(shift)
LOG_ADD(LOG_FLOAT, x, &shift.shift[0])
LOG_ADD(LOG_FLOAT, y, &shift.shift[1])
LOG_ADD(LOG_FLOAT, z, &shift.shift[2])
LOG_ADD(LOG_INT32, unloaded, &shift.unloaded)
LOG_GROUP_STOP(shift)

PARAM_GROUP_START(mission)
PARAM_ADD(PARAM_UINT8 | PARAM_RONLY, slots, &missionSlots)
PARAM_GROUP_STOP(mission)

PARAM_GROUP_START(hookgrasp)
PARAM_ADD(PARAM_FLOAT, poseTimeout, &poseTimeout)
PARAM_ADD(PARAM_FLOAT, linkTimeout, &linkTimeout)
PARAM_ADD(PARAM_FLOAT, failsafeHover, &failsafeHover)
PARAM_ADD(PARAM_FLOAT, landingSpeed, &landingSpeed)
PARAM_ADD(PARAM_FLOAT, rodLength, &rodLength)
PARAM_ADD(PARAM_FLOAT, groundZ, &groundZ)
PARAM_ADD(PARAM_FLOAT, fenceHalfWidth, &fenceHalfWidth)
PARAM_ADD(PARAM_FLOAT, fenceTop, &fenceTop)
PARAM_ADD(PARAM_FLOAT, fenceMargin, &fenceMargin)
PARAM_ADD(PARAM_FLOAT, ffLead, &feedforwardLead)
PARAM_ADD(PARAM_FLOAT, hookMass, &hookMass)
PARAM_ADD(PARAM_FLOAT, thrustMax, &thrustMax)
PARAM_ADD(PARAM_FLOAT, torqueMax, &torqueMax)
PARAM_ADD(PARAM_FLOAT | PARAM_RONLY, shiftBandwidth, &shiftBandwidth)
PARAM_ADD(PARAM_FLOAT | PARAM_RONLY, shiftSpeedMax, &shiftSpeedLimit)
PARAM_ADD(PARAM_FLOAT | PARAM_RONLY, shiftLimit, &shiftLimit)
PARAM_GROUP_STOP(hookgrasp)
