/* Host stand-in for crazyflie-firmware's parameter macros and look-up (test build only): the
 * groups register as log.h's do (the test writes them by group and name); a look-up by name
 * knows only what the fakes model (hlCommander.groupmask). */
#ifndef HGSTUB_PARAM_H
#define HGSTUB_PARAM_H

#include <stdint.h>

#include "log.h"

#define PARAM_UINT8 0x08
#define PARAM_FLOAT 0x0e
#define PARAM_RONLY 0x40

typedef struct hgstub_param_id {
    uint16_t id;  /* 0xffff: no such parameter */
} paramVarId_t;

#define PARAM_VARID_IS_VALID(var) ((var).id != 0xffffu)

paramVarId_t paramGetVarId(const char *group, const char *name);
unsigned int paramGetUint(paramVarId_t var);

#define PARAM_GROUP_START(group) HGSTUB_GROUP_START(param, group)
#define PARAM_ADD(type, name, address) HGSTUB_ADD(type, name, address)
#define PARAM_GROUP_STOP(group) HGSTUB_GROUP_STOP(param, group)

#endif
