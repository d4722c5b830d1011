/*
 * The Crazyflie around hookgrasp_app.c on the host, for tests/test_firmware_crazyflie_app.py:
 * fake implementations of what the stand-in headers (stubs/) declare, and the hgtest_* calls
 * the test drives them with (through ctypes).
 *
 * - The app task: appMain runs in a thread of its own (hgtest_start_app), as on the drone;
 *   hgtest_app_packet hands it one app-channel packet and returns once the app has handled it
 *   and is waiting for the next one, with the reply it sent, if any. While the test ticks the
 *   controller the app task is always waiting, so a run is deterministic.
 * - CRTP: hgtest_crtp gives a packet to the callback the app registered for its port (the rod
 *   pose on port 1, the high-level commander's port 8), as the CRTP RX task does.
 * - The stabilizer: hgtest_run calls controllerOutOfTree once per 1 kHz step, the clock 1 ms
 *   further each time, with the estimate, gyro and commander set point the test set; the
 *   stock PID is a fake that keeps the set point it got. Options: a rod pose (hanging
 *   straight down) every n steps, and a perfect position loop (the estimate's position
 *   becomes the PID's set point after each step that flew it).
 * - The stock supervisor's answers (can fly, motors allowed) and hlCommander.groupmask are the
 *   test's; the log and param tables are found by group and name (hgtest_variable).
 *
 * Not thread-safe beyond that: one test thread calls the hgtest_* functions.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "app.h"
#include "app_channel.h"
#include "controller.h"
#include "controller_pid.h"
#include "crtp.h"
#include "debug.h"
#include "param.h"
#include "queue.h"
#include "semphr.h"
#include "supervisor.h"
#include "usec_time.h"

#define WAIT_SECONDS 10  /* longest wait for the app task before a call fails */
#define TABLES 32

/* What the last steps did (mirrored by the test). */
typedef struct hgtest_output {
    uint64_t time_us;      /* the clock of the last step */
    uint32_t step;         /* the stabilizer step of the last call */
    int32_t control_mode;  /* control_t after the last step */
    float thrust_si;
    float torque[3];
    float legacy_thrust;
    uint32_t pid_steps;    /* steps that went to the stock PID, in all */
    float pid_position[3]; /* the set point of the last PID step [m] */
    float pid_yaw;         /* [deg] */
    uint32_t replies;      /* app-channel packets the app sent, in all */
} hgtest_output;

static hgtest_output output;
static control_t control;
static setpoint_t commander;
static sensorData_t sensors;
static state_t state;
static uint64_t clock_us;
static stabilizerStep_t step = 1;
static unsigned rod_every;
static int follow;
static bool can_fly = true, motors_allowed = true;
static unsigned group_mask;
static char debug_line[160];

static CrtpCallback callbacks[CRTP_PORT_COUNT];

static struct {
    const char *table;
    const char *group;
    const hgstub_variable *variables;
} tables[TABLES];
static int table_count;

/* the app channel between the test thread and the app task */
static pthread_mutex_t channel = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t changed = PTHREAD_COND_INITIALIZER;
static uint8_t inbox[APPCHANNEL_MTU], outbox[APPCHANNEL_MTU];
static size_t inbox_length, outbox_length;
static int inbox_full, app_waiting;
static pthread_t app_thread;

/* ---- the stand-ins' functions ------------------------------------------------------------ */

uint64_t usecTimestamp(void)
{
    return __atomic_load_n(&clock_us, __ATOMIC_SEQ_CST);
}

void hgstub_debug_print(const char *format, ...)
{
    va_list arguments;
    va_start(arguments, format);
    vsnprintf(debug_line, sizeof debug_line, format, arguments);
    va_end(arguments);
}

void hgstub_register(const char *table, const char *group, const hgstub_variable *variables)
{
    if (table_count < TABLES) {
        tables[table_count].table = table;
        tables[table_count].group = group;
        tables[table_count].variables = variables;
        ++table_count;
    }
}

paramVarId_t paramGetVarId(const char *group, const char *name)
{
    paramVarId_t var = {0xffffu};
    if (strcmp(group, "hlCommander") == 0 && strcmp(name, "groupmask") == 0) {
        var.id = 1;
    }
    return var;
}

unsigned int paramGetUint(paramVarId_t var)
{
    return var.id == 1 ? group_mask : 0u;
}

bool supervisorCanFly(void)
{
    return can_fly;
}

bool supervisorAreMotorsAllowedToRun(void)
{
    return motors_allowed;
}

void crtpRegisterPortCB(int port, CrtpCallback callback)
{
    if (port >= 0 && port < CRTP_PORT_COUNT) {
        callbacks[port] = callback;
    }
}

void controllerPidInit(void)
{
}

bool controllerPidTest(void)
{
    return true;
}

void controllerPid(control_t *out, const setpoint_t *setpoint, const sensorData_t *sensorData,
                   const state_t *estimate, const stabilizerStep_t tick)
{
    (void)sensorData;
    (void)estimate;
    (void)tick;
    output.pid_steps++;
    output.pid_position[0] = setpoint->position.x;
    output.pid_position[1] = setpoint->position.y;
    output.pid_position[2] = setpoint->position.z;
    output.pid_yaw = setpoint->attitude.yaw;
    out->controlMode = controlModeLegacy;
    out->thrust = 30000.0f; /* some thrust: the motors run */
    out->roll = out->pitch = out->yaw = 0;
}

SemaphoreHandle_t xSemaphoreCreateMutexStatic(StaticSemaphore_t *storage)
{
    pthread_mutex_init(&storage->mutex, NULL);
    return storage;
}

BaseType_t xSemaphoreTake(SemaphoreHandle_t semaphore, TickType_t wait)
{
    if (wait == 0) {
        return pthread_mutex_trylock(&semaphore->mutex) == 0 ? pdTRUE : pdFALSE;
    }
    return pthread_mutex_lock(&semaphore->mutex) == 0 ? pdTRUE : pdFALSE;
}

BaseType_t xSemaphoreGive(SemaphoreHandle_t semaphore)
{
    return pthread_mutex_unlock(&semaphore->mutex) == 0 ? pdTRUE : pdFALSE;
}

QueueHandle_t xQueueCreateStatic(UBaseType_t length, UBaseType_t item_size, uint8_t *storage,
                                 StaticQueue_t *queue)
{
    pthread_mutex_init(&queue->guard, NULL);
    queue->items = storage;
    queue->item_size = item_size;
    queue->capacity = length;
    queue->first = queue->count = 0;
    return queue;
}

BaseType_t xQueueSend(QueueHandle_t queue, const void *item, TickType_t wait)
{
    BaseType_t sent = errQUEUE_FULL;
    (void)wait; /* the app never waits on a full queue */
    pthread_mutex_lock(&queue->guard);
    if (queue->count < queue->capacity) {
        UBaseType_t at = (queue->first + queue->count) % queue->capacity;
        memcpy(queue->items + at * queue->item_size, item, queue->item_size);
        queue->count++;
        sent = pdPASS;
    }
    pthread_mutex_unlock(&queue->guard);
    return sent;
}

BaseType_t xQueueReceive(QueueHandle_t queue, void *item, TickType_t wait)
{
    BaseType_t got = pdFALSE;
    (void)wait; /* the app only polls */
    pthread_mutex_lock(&queue->guard);
    if (queue->count > 0) {
        memcpy(item, queue->items + queue->first * queue->item_size, queue->item_size);
        queue->first = (queue->first + 1) % queue->capacity;
        queue->count--;
        got = pdTRUE;
    }
    pthread_mutex_unlock(&queue->guard);
    return got;
}

/* Wait on `changed` until the deadline; 0 when it passed. Under `channel`. */
static int wait_changed(const struct timespec *deadline)
{
    return pthread_cond_timedwait(&changed, &channel, deadline) != ETIMEDOUT;
}

static struct timespec deadline_from_now(void)
{
    struct timespec deadline;
    clock_gettime(CLOCK_REALTIME, &deadline);
    deadline.tv_sec += WAIT_SECONDS;
    return deadline;
}

size_t appchannelReceiveDataPacket(void *buffer, size_t max_length, int timeout_ms)
{
    size_t length;
    (void)timeout_ms; /* the app waits forever */
    pthread_mutex_lock(&channel);
    app_waiting = 1; /* the packet before is done */
    pthread_cond_broadcast(&changed);
    while (!inbox_full) {
        pthread_cond_wait(&changed, &channel);
    }
    length = inbox_length < max_length ? inbox_length : max_length;
    memcpy(buffer, inbox, length);
    inbox_full = 0;
    app_waiting = 0;
    pthread_cond_broadcast(&changed);
    pthread_mutex_unlock(&channel);
    return length;
}

void appchannelSendDataPacketBlock(void *data, size_t length)
{
    pthread_mutex_lock(&channel);
    outbox_length = length < sizeof outbox ? length : sizeof outbox;
    memcpy(outbox, data, outbox_length);
    output.replies++;
    pthread_mutex_unlock(&channel);
}

/* ---- the test's calls ---------------------------------------------------------------------- */

/* The stabilizer's start: the out-of-tree controller is initialized before any app runs. */
void hgtest_init(void)
{
    controllerOutOfTreeInit();
}

static void *run_app(void *unused)
{
    (void)unused;
    appMain();
    return NULL;
}

/* Start the app task; 0 once it waits for its first packet, -1 if it does not in time. */
int hgtest_start_app(void)
{
    struct timespec deadline = deadline_from_now();
    int ready = 1;
    if (pthread_create(&app_thread, NULL, run_app, NULL) != 0) {
        return -1;
    }
    pthread_detach(app_thread);
    pthread_mutex_lock(&channel);
    while (!app_waiting && ready) {
        ready = wait_changed(&deadline);
    }
    pthread_mutex_unlock(&channel);
    return ready ? 0 : -1;
}

/* One app-channel packet to the app task; its reply (up to 30 bytes) into reply and its length
 * into *reply_length (0: none). 0 when handled, -1 if the app task did not take it in time. */
int hgtest_app_packet(const uint8_t *packet, size_t length, uint8_t *reply, size_t *reply_length)
{
    struct timespec deadline = deadline_from_now();
    uint32_t replies;
    int ready = 1;
    *reply_length = 0;
    if (length > sizeof inbox) {
        return -1;
    }
    pthread_mutex_lock(&channel);
    while (!app_waiting && ready) {
        ready = wait_changed(&deadline);
    }
    if (ready) {
        replies = output.replies;
        memcpy(inbox, packet, length);
        inbox_length = length;
        inbox_full = 1;
        pthread_cond_broadcast(&changed);
        while ((inbox_full || !app_waiting) && ready) {
            ready = wait_changed(&deadline);
        }
        if (ready && output.replies != replies) {
            memcpy(reply, outbox, outbox_length);
            *reply_length = outbox_length;
        }
    }
    pthread_mutex_unlock(&channel);
    return ready ? 0 : -1;
}

/* A CRTP packet to the callback of `port`, as the CRTP RX task gives it; 1 if one took it. */
int hgtest_crtp(int port, int crtp_channel, const uint8_t *data, size_t length)
{
    CRTPPacket packet;
    if (port < 0 || port >= CRTP_PORT_COUNT || callbacks[port] == NULL ||
        length > sizeof packet.data) {
        return 0;
    }
    memset(&packet, 0, sizeof packet);
    packet.port = (uint8_t)port;
    packet.channel = (uint8_t)crtp_channel;
    packet.size = (uint8_t)length;
    memcpy(packet.data, data, length);
    callbacks[port](&packet);
    return 1;
}

void hgtest_set_time_us(uint64_t time_us)
{
    __atomic_store_n(&clock_us, time_us, __ATOMIC_SEQ_CST);
}

/* The estimate (attitude as the legacy estimate: degrees, pitch inverted) and the gyro. */
void hgtest_set_state(const float position[3], const float velocity[3],
                      const float attitude_deg[3], const float gyro_deg[3])
{
    state.position.x = position[0];
    state.position.y = position[1];
    state.position.z = position[2];
    state.velocity.x = velocity[0];
    state.velocity.y = velocity[1];
    state.velocity.z = velocity[2];
    state.attitude.roll = attitude_deg[0];
    state.attitude.pitch = attitude_deg[1];
    state.attitude.yaw = attitude_deg[2];
    sensors.gyro.x = gyro_deg[0];
    sensors.gyro.y = gyro_deg[1];
    sensors.gyro.z = gyro_deg[2];
}

/* The high-level commander's set point the controller is given (absolute: a hover point). */
void hgtest_set_commander(const float position[3], float yaw_deg, int absolute)
{
    memset(&commander, 0, sizeof commander);
    commander.position.x = position[0];
    commander.position.y = position[1];
    commander.position.z = position[2];
    commander.attitude.yaw = yaw_deg;
    if (absolute) {
        commander.mode.x = commander.mode.y = commander.mode.z = modeAbs;
        commander.mode.yaw = modeAbs;
    }
}

void hgtest_set_stock_supervisor(int fly, int motors)
{
    can_fly = fly != 0;
    motors_allowed = motors != 0;
}

void hgtest_set_group_mask(unsigned mask)
{
    group_mask = mask;
}

/* A rod pose (hanging straight down) every `steps` steps, 0: none. */
void hgtest_rod_every(unsigned steps)
{
    rod_every = steps;
}

/* Nonzero: after each step that went to the PID, the estimate is at its set point. */
void hgtest_follow(int on)
{
    follow = on;
}

static void rod_pose(void)
{
    float pose[7] = {state.position.x, state.position.y, state.position.z - 0.2f,
                     0.0f, 0.0f, 0.0f, 1.0f};
    hgtest_crtp(1, 1, (const uint8_t *)pose, sizeof pose);
}

/* `steps` stabilizer steps (1 kHz): the clock 1 ms on, the rod pose, the controller. */
const hgtest_output *hgtest_run(unsigned steps)
{
    unsigned i;
    for (i = 0; i < steps; ++i) {
        uint32_t pid = output.pid_steps;
        hgtest_set_time_us(usecTimestamp() + 1000u);
        if (rod_every != 0 && step % rod_every == 0) {
            rod_pose();
        }
        controllerOutOfTree(&control, &commander, &sensors, &state, step);
        output.step = step++;
        if (follow && output.pid_steps != pid) {
            state.position.x = output.pid_position[0];
            state.position.y = output.pid_position[1];
            state.position.z = output.pid_position[2];
        }
    }
    output.time_us = usecTimestamp();
    output.control_mode = (int32_t)control.controlMode;
    output.thrust_si = control.thrustSi;
    output.torque[0] = control.torqueX;
    output.torque[1] = control.torqueY;
    output.torque[2] = control.torqueZ;
    output.legacy_thrust = control.thrust;
    return &output;
}

/* The address of log or param variable group.name ("log" or "param"), its type into *type;
 * NULL if there is none. */
void *hgtest_variable(const char *table, const char *group, const char *name, int *type)
{
    int t;
    const hgstub_variable *v;
    for (t = 0; t < table_count; ++t) {
        if (strcmp(tables[t].table, table) != 0 || strcmp(tables[t].group, group) != 0) {
            continue;
        }
        for (v = tables[t].variables; v->name != NULL; ++v) {
            if (strcmp(v->name, name) == 0) {
                *type = v->type;
                return v->address;
            }
        }
    }
    return NULL;
}

const char *hgtest_debug_line(void)
{
    return debug_line;
}
