/* Host stand-in for the FreeRTOS semaphore header (test build only): a mutex in caller-owned
 * storage; a take with a wait of 0 ticks only tries, any other wait blocks until it gets it. */
#ifndef HGSTUB_SEMPHR_H
#define HGSTUB_SEMPHR_H

#include <pthread.h>

#include "FreeRTOS.h"

typedef struct hgstub_mutex {
    pthread_mutex_t mutex;
} StaticSemaphore_t;
typedef StaticSemaphore_t *SemaphoreHandle_t;

SemaphoreHandle_t xSemaphoreCreateMutexStatic(StaticSemaphore_t *storage);
BaseType_t xSemaphoreTake(SemaphoreHandle_t semaphore, TickType_t wait);
BaseType_t xSemaphoreGive(SemaphoreHandle_t semaphore);

#endif
