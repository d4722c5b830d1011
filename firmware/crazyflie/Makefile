# The hookgrasp mission app, built out of tree against crazyflie-firmware (its
# tools/make/oot.mk, as its examples/app_* do). CRAZYFLIE_BASE is the firmware checkout.
#   make CRAZYFLIE_BASE=/path/to/crazyflie-firmware          (then: make cload)
CRAZYFLIE_BASE ?= ../../../crazyflie-firmware
OOT_CONFIG := $(PWD)/app-config

# The portable core (../src) is compiled into the app through the core/ link.
$(shell test -e core || ln -s ../src core)

include $(CRAZYFLIE_BASE)/tools/make/oot.mk
