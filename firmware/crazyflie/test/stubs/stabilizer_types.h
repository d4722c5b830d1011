/* Host stand-in for crazyflie-firmware's stabilizer types (test build only): the fields of the
 * estimate, the sensors, the set point and the control output that hookgrasp_app.c and its
 * fakes touch, and the loop-rate helpers (the stabilizer loop runs at 1 kHz). */
#ifndef HGSTUB_STABILIZER_TYPES_H
#define HGSTUB_STABILIZER_TYPES_H

#include <stdint.h>

typedef uint32_t stabilizerStep_t;

typedef struct hgstub_vector {
    uint32_t timestamp;
    float x, y, z;
} point_t, velocity_t, Axis3f;

typedef struct hgstub_attitude {
    uint32_t timestamp;
    float roll, pitch, yaw;  /* [deg] */
} attitude_t;

typedef struct hgstub_sensors {
    Axis3f acc;   /* [g] */
    Axis3f gyro;  /* [deg/s] */
} sensorData_t;

typedef struct hgstub_state {
    attitude_t attitude;  /* legacy convention: pitch inverted */
    point_t position;     /* [m] */
    velocity_t velocity;  /* [m/s] */
} state_t;

typedef enum hgstub_stab_mode { modeDisable = 0, modeAbs, modeVelocity } stab_mode_t;

typedef struct hgstub_setpoint_mode {
    stab_mode_t x, y, z, roll, pitch, yaw, quat;
} setpoint_mode_t;

typedef struct hgstub_setpoint {
    uint32_t timestamp;
    attitude_t attitude;      /* [deg] */
    attitude_t attitudeRate;  /* [deg/s] */
    float thrust;
    point_t position;         /* [m] */
    velocity_t velocity;      /* [m/s] */
    setpoint_mode_t mode;
} setpoint_t;

typedef enum hgstub_control_mode {
    controlModeLegacy = 0,
    controlModeForceTorque = 1,
    controlModeForce = 2
} control_mode_t;

typedef struct hgstub_control {
    int16_t roll, pitch, yaw;  /* legacy mode */
    float thrust;              /* legacy mode */
    float thrustSi;            /* force-torque mode [N] */
    float torqueX, torqueY, torqueZ;  /* [N m] */
    control_mode_t controlMode;
} control_t;

#define RATE_1000_HZ 1000
#define RATE_500_HZ 500
#define RATE_100_HZ 100
#define RATE_MAIN_LOOP RATE_1000_HZ
#define RATE_DO_EXECUTE(rate, step) (((step) % (RATE_MAIN_LOOP / (rate))) == 0)

#endif
