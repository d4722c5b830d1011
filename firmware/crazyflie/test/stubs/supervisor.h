/* Host stand-in for crazyflie-firmware's supervisor header (test build only): the two answers
 * the app asks of the stock supervisor; the test sets them (../fakes.c). */
#ifndef HGSTUB_SUPERVISOR_H
#define HGSTUB_SUPERVISOR_H

#include <stdbool.h>

bool supervisorCanFly(void);
bool supervisorAreMotorsAllowedToRun(void);

#endif
