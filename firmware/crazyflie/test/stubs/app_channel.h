/* Host stand-in for crazyflie-firmware's app channel header (test build only): packets of at
 * most 30 bytes to and from the station; the fakes (../fakes.c) hand the app what the test
 * sends and keep what the app answers. */
#ifndef HGSTUB_APP_CHANNEL_H
#define HGSTUB_APP_CHANNEL_H

#include <stddef.h>

#include "crtp.h"

#define APPCHANNEL_MTU 30
#define APPCHANNEL_WAIT_FOREVER (-1)

size_t appchannelReceiveDataPacket(void *buffer, size_t max_length, int timeout_ms);
void appchannelSendDataPacketBlock(void *data, size_t length);

#endif
