# tm3rt build.  `make` builds everything into build/; `make test` runs every test and
# ends with "N passed, N failed"; `make bench` runs the benchmarks.
# Sanitizers: make SANITIZE=address,undefined   Compiler: make CC=clang
CC ?= cc
BUILD ?= build
SANITIZE ?=
OPT ?= -O2
CFLAGS_BASE = -std=c11 -D_GNU_SOURCE -Wall -Wextra -Werror -g $(OPT) -Iprotocol -Iemulator -Ihostdrv -MMD -MP
ifneq ($(SANITIZE),)
CFLAGS_BASE += -fsanitize=$(SANITIZE) -fno-omit-frame-pointer -fno-sanitize-recover=all
LDFLAGS += -fsanitize=$(SANITIZE)
BUILD := $(BUILD)-san
endif
CFLAGS += $(CFLAGS_BASE)
LDLIBS += -lm

# libassimp (mesh import) is optional only in the sense that pkg-config must find it.
ASSIMP_CFLAGS := $(shell pkg-config --cflags assimp 2>/dev/null)
ASSIMP_LIBS := $(shell pkg-config --libs assimp 2>/dev/null)

EMU_LIB_SRC := $(filter-out emulator/tm3emu_main.c,$(wildcard emulator/*.c))
DRV_LIB_SRC := $(filter-out hostdrv/tm3_main.c,$(wildcard hostdrv/*.c))
BENCH_SRC := $(wildcard tests/bench*.c)
TEST_SRC := $(filter-out tests/conformance.c $(BENCH_SRC),$(wildcard tests/*.c))

EMU_LIB_OBJ := $(EMU_LIB_SRC:%.c=$(BUILD)/%.o)
DRV_LIB_OBJ := $(DRV_LIB_SRC:%.c=$(BUILD)/%.o)
TEST_OBJ := $(TEST_SRC:%.c=$(BUILD)/%.o)

all: $(BUILD)/tm3emu $(BUILD)/tm3 $(BUILD)/libtm3drv.a $(BUILD)/tm3-tests $(BUILD)/tm3-conformance $(if $(wildcard tests/bench.c),$(BUILD)/tm3-bench)

$(BUILD)/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(ASSIMP_CFLAGS) -c $< -o $@

$(BUILD)/libtm3emu.a: $(EMU_LIB_OBJ)
	ar rcs $@ $^
$(BUILD)/libtm3drv.a: $(DRV_LIB_OBJ)
	ar rcs $@ $^

$(BUILD)/tm3emu: $(BUILD)/emulator/tm3emu_main.o $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)
$(BUILD)/tm3: $(BUILD)/hostdrv/tm3_main.o $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -o $@ $^ $(ASSIMP_LIBS) $(LDLIBS)
$(BUILD)/tm3-conformance: $(BUILD)/tests/conformance.o
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)
$(BUILD)/tm3-tests: $(TEST_OBJ) $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -o $@ $^ $(ASSIMP_LIBS) $(LDLIBS)
$(BUILD)/tm3-bench: $(BENCH_SRC:%.c=$(BUILD)/%.o) $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -o $@ $^ $(ASSIMP_LIBS) $(LDLIBS)

test: all
	$(BUILD)/tm3-tests --bin $(BUILD)

bench: all
	$(BUILD)/tm3-bench --bin $(BUILD)

clean:
	rm -rf build build-san

.PHONY: all test bench clean
-include $(shell find $(BUILD) -name '*.d' 2>/dev/null)
