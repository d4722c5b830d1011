/* Host stand-in for crazyflie-firmware's microsecond clock (test build only): the test sets
 * the time (../fakes.c). */
#ifndef HGSTUB_USEC_TIME_H
#define HGSTUB_USEC_TIME_H

#include <stdint.h>

uint64_t usecTimestamp(void);

#endif
