/* Host stand-in for the FreeRTOS queue header (test build only): a statically allocated
 * queue of fixed-size items, copied in and out; a wait of 0 ticks never blocks. */
#ifndef HGSTUB_QUEUE_H
#define HGSTUB_QUEUE_H

#include <pthread.h>
#include <stddef.h>

#include "FreeRTOS.h"

typedef struct hgstub_queue {
    pthread_mutex_t guard;
    uint8_t *items;
    size_t item_size;
    UBaseType_t capacity;
    UBaseType_t first;
    UBaseType_t count;
} StaticQueue_t;
typedef StaticQueue_t *QueueHandle_t;

QueueHandle_t xQueueCreateStatic(UBaseType_t length, UBaseType_t item_size, uint8_t *storage,
                                 StaticQueue_t *queue);
BaseType_t xQueueSend(QueueHandle_t queue, const void *item, TickType_t wait);
BaseType_t xQueueReceive(QueueHandle_t queue, void *item, TickType_t wait);

#endif
