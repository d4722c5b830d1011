/* Host stand-in for crazyflie-firmware's app layer header (test build only). */
#ifndef HGSTUB_APP_H
#define HGSTUB_APP_H

void appMain(void);

#endif
