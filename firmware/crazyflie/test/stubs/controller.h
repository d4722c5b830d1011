/* Host stand-in for crazyflie-firmware's controller header (test build only): the out-of-tree
 * controller's three functions, which the app defines and the test calls. */
#ifndef HGSTUB_CONTROLLER_H
#define HGSTUB_CONTROLLER_H

#include <stdbool.h>

#include "stabilizer_types.h"

void controllerOutOfTreeInit(void);
bool controllerOutOfTreeTest(void);
void controllerOutOfTree(control_t *control, const setpoint_t *setpoint,
                         const sensorData_t *sensors, const state_t *state,
                         const stabilizerStep_t step);

#endif
