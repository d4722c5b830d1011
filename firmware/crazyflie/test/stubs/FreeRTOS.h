/* Host stand-in for the FreeRTOS kernel header, for the hookgrasp app's test build only
 * (firmware/crazyflie/test): just the types and constants hookgrasp_app.c uses. */
#ifndef HGSTUB_FREERTOS_H
#define HGSTUB_FREERTOS_H

#include <stdint.h>

typedef long BaseType_t;
typedef unsigned long UBaseType_t;
typedef uint32_t TickType_t;

#define pdFALSE ((BaseType_t)0)
#define pdTRUE ((BaseType_t)1)
#define pdPASS pdTRUE
#define errQUEUE_FULL ((BaseType_t)0)
#define portMAX_DELAY ((TickType_t)0xffffffffu)
#define portMEMORY_BARRIER() __sync_synchronize()

#endif
