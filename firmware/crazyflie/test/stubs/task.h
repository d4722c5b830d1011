/* Host stand-in for the FreeRTOS task header (test build only): nothing the app calls. */
#ifndef HGSTUB_TASK_H
#define HGSTUB_TASK_H

#include "FreeRTOS.h"

#endif
