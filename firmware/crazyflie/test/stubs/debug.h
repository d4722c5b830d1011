/* Host stand-in for crazyflie-firmware's console print (test build only): the fakes keep the
 * last line. */
#ifndef HGSTUB_DEBUG_H
#define HGSTUB_DEBUG_H

void hgstub_debug_print(const char *format, ...) __attribute__((format(printf, 1, 2)));

#define DEBUG_PRINT(...) hgstub_debug_print(__VA_ARGS__)

#endif
