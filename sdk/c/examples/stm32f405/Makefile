# STM32F405 firmware in C on the hilrig board SDK.
#
#   make            pd_board.elf: the PD controller on libhilrig.a (builds the library with cargo)
#   make hello      hello.elf: the platform layer alone (USART1 echo and time), no SDK
#   make run-hello  hello.elf under qemu-system-arm -M netduinoplus2 (quit: kill QEMU)
#
# HILRIG_QEMU=1 (default) builds for QEMU's netduinoplus2; HILRIG_QEMU=0 for a physical board
# (HSE 8 MHz -> 168 MHz, DWT cycle counter, TXE polling).

ROOT     := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../../../..)
HERE     := $(ROOT)/sdk/c/examples/stm32f405
HILRIG_QEMU ?= 1
# HILRIG_CYCLES_SDK=1: the reply's `cycles` carries the previous period's instructions inside SDK
# calls (poll, reply, tx_take, outputs) instead of the control step's: the SDK's cost per period
# under QEMU -icount (rig-server's trial_speed bench reads it).
HILRIG_CYCLES_SDK ?= 0
# The hardware build gets its own directory, so both images can sit side by side.
OUT      ?= $(ROOT)/target/sdk-c/stm32f405$(if $(filter 0,$(HILRIG_QEMU)),-hw)$(if $(filter 1,$(HILRIG_CYCLES_SDK)),-sdk-cycles)
RUST_TARGET := thumbv7em-none-eabihf
# cargo's own variable: where the library is built, if not under the repository's target/.
CARGO_TARGET_DIR ?= $(ROOT)/target
DEFAULT_SDK_LIB := $(CARGO_TARGET_DIR)/$(RUST_TARGET)/release/libhilrig.a
# Point SDK_LIB at a prebuilt library to skip the cargo build.
SDK_LIB  ?= $(DEFAULT_SDK_LIB)
SDK_INC  ?= $(ROOT)/sdk/c/include
COMMON   ?= $(ROOT)/sdk/c/examples/common
# Hello.build_hash: the first 32 bits of the git commit, 0 when unknown.
BUILD_HASH ?= $(or $(shell git -C $(ROOT) rev-parse --short=8 HEAD 2>/dev/null),0)

CROSS    ?= arm-none-eabi-
CC       := $(CROSS)gcc
SIZE     := $(CROSS)size
CARGO    ?= cargo
QEMU     ?= qemu-system-arm

# The SDK is built for thumbv7em-none-eabihf: Cortex-M4 with the single-precision FPU and the
# hard-float calling convention. Every C object must match.
CPU      := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
CFLAGS   ?= -O2 -g
CFLAGS   += $(CPU) -std=gnu11 -Wall -Wextra -ffunction-sections -fdata-sections \
            -fno-math-errno -DHILRIG_QEMU=$(HILRIG_QEMU) -DHILRIG_CYCLES_SDK=$(HILRIG_CYCLES_SDK) -DHILRIG_BUILD_HASH=0x$(BUILD_HASH)u -I$(HERE) -I$(SDK_INC) -I$(COMMON) \
            -MMD -MP
# No C library and no crt0: startup.c is the reset path. libhilrig.a carries Rust's
# compiler_builtins, which defines memcpy, memmove, memset, memcmp and the float functions pd.c
# calls (sqrtf, sinf, cosf, atan2f) as weak symbols; the SDK-free hello image links mem.c
# instead. libgcc for the compiler's helpers (64-bit division).
LDFLAGS  := $(CPU) -nostartfiles -nodefaultlibs -T$(HERE)/stm32f405.ld -Wl,--gc-sections \
            -Wl,--no-warn-rwx-segments -Wl,--no-warn-execstack
LDLIBS   := -lgcc

PLATFORM := startup.o platform.o
PD_OBJS  := $(addprefix $(OUT)/obj/,$(PLATFORM) main.o pd.o)
HELLO_OBJS := $(addprefix $(OUT)/obj/,$(PLATFORM) mem.o hello.o)

vpath %.c $(HERE) $(COMMON)

.PHONY: all hello run-hello sdk clean
all: $(OUT)/pd_board.elf
hello: $(OUT)/hello.elf

# Cargo decides whether the library is up to date; only for the default library path.
ifeq ($(SDK_LIB),$(DEFAULT_SDK_LIB))
$(SDK_LIB): sdk
sdk:
	cd $(ROOT) && $(CARGO) build -p hilrig-board-sdk --release --target $(RUST_TARGET)
endif

$(OUT)/pd_board.elf: $(PD_OBJS) $(SDK_LIB) $(HERE)/stm32f405.ld
	$(CC) $(LDFLAGS) -Wl,-Map=$(@:.elf=.map) -o $@ $(PD_OBJS) $(SDK_LIB) $(LDLIBS)
	@$(SIZE) $@ | awk 'NR==2 { printf "%s: flash %d B (text %d + data %d), RAM %d B (data %d + bss %d)\n", "$(@F)", $$1+$$2, $$1, $$2, $$2+$$3, $$2, $$3 }'

$(OUT)/hello.elf: $(HELLO_OBJS) $(HERE)/stm32f405.ld
	$(CC) $(LDFLAGS) -Wl,-Map=$(@:.elf=.map) -o $@ $(HELLO_OBJS) $(LDLIBS)
	@$(SIZE) $@ | awk 'NR==2 { printf "%s: flash %d B (text %d + data %d), RAM %d B (data %d + bss %d)\n", "$(@F)", $$1+$$2, $$1, $$2, $$2+$$3, $$2, $$3 }'

# GCC would otherwise recognise mem.c's loops as memcpy/memset and call them from themselves.
$(OUT)/obj/mem.o: CFLAGS += -fno-tree-loop-distribute-patterns

# Objects are rebuilt when the flags change (HILRIG_QEMU, BUILD_HASH, ...): cflags holds the
# last ones and is rewritten only when they differ.
$(shell mkdir -p $(OUT)/obj && echo '$(CFLAGS)' | cmp -s - $(OUT)/obj/cflags || echo '$(CFLAGS)' > $(OUT)/obj/cflags)

$(OUT)/obj/%.o: %.c $(MAKEFILE_LIST) $(OUT)/obj/cflags | $(OUT)/obj
	$(CC) $(CFLAGS) -c -o $@ $<

$(OUT)/obj:
	mkdir -p $@

run-hello: $(OUT)/hello.elf
	$(QEMU) -M netduinoplus2 -nographic -monitor none -kernel $< \
	    -chardev stdio,id=s0,signal=off -serial chardev:s0

clean:
	rm -rf $(OUT)

-include $(wildcard $(OUT)/obj/*.d)
