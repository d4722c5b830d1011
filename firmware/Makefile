# The onboard core outside the Python package (which setup.py builds on its own).
#   make            build/libhgcore.so for this machine, with the strict warnings as errors
#   make cortex-m4  the objects for the STM32F405 (Cortex-M4F, single-precision FPU), with
#                   arm-none-eabi-gcc, and their sizes
#   make clean
CC ?= cc
CFLAGS ?= -O2
STRICT = -std=c99 -pedantic -Wall -Wextra -Werror
SOURCES = $(wildcard src/*.c)
ARM = arm-none-eabi-
ARM_FLAGS = -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -Wdouble-promotion

build/libhgcore.so: $(SOURCES) src/hg_core.h src/hg_mission.h
	mkdir -p build
	$(CC) $(STRICT) $(CFLAGS) -fPIC -shared -o $@ $(SOURCES) -lm

cortex-m4: $(SOURCES) src/hg_core.h src/hg_mission.h
	mkdir -p build/cortex-m4
	for source in $(SOURCES); do \
		$(ARM)gcc $(STRICT) $(ARM_FLAGS) -c $$source \
			-o build/cortex-m4/$$(basename $$source .c).o || exit 1; \
	done
	$(ARM)size build/cortex-m4/*.o

clean:
	rm -rf build

.PHONY: cortex-m4 clean
