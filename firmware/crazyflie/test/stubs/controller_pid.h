/* Host stand-in for crazyflie-firmware's PID controller header (test build only); the fake
 * (../fakes.c) keeps the set point it was given. */
#ifndef HGSTUB_CONTROLLER_PID_H
#define HGSTUB_CONTROLLER_PID_H

#include <stdbool.h>

#include "stabilizer_types.h"

void controllerPidInit(void);
bool controllerPidTest(void);
void controllerPid(control_t *control, const setpoint_t *setpoint, const sensorData_t *sensors,
                   const state_t *state, const stabilizerStep_t step);

#endif
