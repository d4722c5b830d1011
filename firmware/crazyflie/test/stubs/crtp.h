/* Host stand-in for crazyflie-firmware's CRTP header (test build only): the packet with its
 * port, channel and up to 30 data bytes, and per-port callbacks the fakes call. */
#ifndef HGSTUB_CRTP_H
#define HGSTUB_CRTP_H

#include <stdint.h>

#define CRTP_MAX_DATA_SIZE 30

/* the ports the app or its tests name */
#define CRTP_PORT_LOCALIZATION 6
#define CRTP_PORT_SETPOINT_HL 8
#define CRTP_PORT_COUNT 16

typedef struct hgstub_crtp_packet {
    uint8_t size;     /* data bytes used */
    uint8_t channel;  /* 0 .. 3 */
    uint8_t port;     /* 0 .. 15 */
    uint8_t data[CRTP_MAX_DATA_SIZE];
} CRTPPacket;

typedef void (*CrtpCallback)(CRTPPacket *packet);

void crtpRegisterPortCB(int port, CrtpCallback callback);

#endif
