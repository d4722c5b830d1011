/* Host stand-in for crazyflie-firmware's log table macros (test build only): each group becomes
 * a table of (name, type, address) that registers itself with the fakes at load time, so the
 * test reads the variables by group and name as the station would. */
#ifndef HGSTUB_LOG_H
#define HGSTUB_LOG_H

#include <stddef.h>

#define LOG_UINT8 1
#define LOG_UINT32 3
#define LOG_INT32 6
#define LOG_FLOAT 7

typedef struct hgstub_variable {
    const char *name;
    int type;
    void *address;
} hgstub_variable;

void hgstub_register(const char *table, const char *group, const hgstub_variable *variables);

#define HGSTUB_GROUP_START(table, group) static const hgstub_variable hgstub_##table##_##group[] = {
#define HGSTUB_ADD(type, name, address) {#name, (type), (void *)(address)},
#define HGSTUB_GROUP_STOP(table, group)                                              \
    {NULL, 0, NULL}};                                                                \
    static void hgstub_##table##_##group##_register(void) __attribute__((constructor)); \
    static void hgstub_##table##_##group##_register(void)                            \
    {                                                                                \
        hgstub_register(#table, #group, hgstub_##table##_##group);                   \
    }

#define LOG_GROUP_START(group) HGSTUB_GROUP_START(log, group)
#define LOG_ADD(type, name, address) HGSTUB_ADD(type, name, address)
#define LOG_GROUP_STOP(group) HGSTUB_GROUP_STOP(log, group)

#endif
