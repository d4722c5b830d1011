/*
 * Sanitizer harness of tests/test_firmware_reception.py: feeds app-channel packets from
 * stdin to one hg_app, as the drone's app channel would.
 *
 * A record is a u32 little-endian length and that many bytes, each copied into a heap block
 * of exactly its length, so that AddressSanitizer reports any read past it. For each record
 * one line goes to stdout: the hg_app_event, then the reply in hex ("-" for none).
 */
#include "hg_mission.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static hg_app app; /* 46 KB: static, as on the drone */

int main(void)
{
    const hg_fence fence = {{-2.5, -2.5, 0.0}, {2.5, 2.5, 2.6}, 0.3};
    unsigned char size[4];
    if (hg_app_init(&app, &fence) != HG_OK) {
        return 2;
    }
    while (fread(size, 1, 4, stdin) == 4) {
        size_t length = (size_t)size[0] | ((size_t)size[1] << 8) | ((size_t)size[2] << 16) |
                        ((size_t)size[3] << 24);
        uint8_t *packet = malloc(length ? length : 1u);
        uint8_t reply[30];
        size_t reply_length, i;
        hg_app_event event;
        if (packet == NULL || fread(packet, 1, length, stdin) != length) {
            free(packet);
            return 3;
        }
        event = hg_app_handle(&app, length ? packet : NULL, length, 1000u, reply, &reply_length);
        printf("%d ", (int)event);
        if (reply_length == 0) {
            printf("-");
        }
        for (i = 0; i < reply_length; ++i) {
            printf("%02x", reply[i]);
        }
        printf("\n");
        free(packet);
    }
    return 0;
}
