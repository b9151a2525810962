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

# C++ (the one OpenImageIO shim) follows the C compiler unless CXX is given.
ifeq ($(origin CXX),default)
CXX := $(if $(findstring clang,$(CC)),clang++,g++)
endif
CXXFLAGS_BASE = -std=c++17 -Wall -Wextra -Werror -g $(OPT) -Iprotocol -Iemulator -Ihostdrv -MMD -MP
ifneq ($(SANITIZE),)
CXXFLAGS_BASE += -fsanitize=$(SANITIZE) -fno-omit-frame-pointer -fno-sanitize-recover=all
endif
CXXFLAGS += $(CXXFLAGS_BASE)

# Libraries found through pkg-config (installed by .ci/install-deps).
ASSIMP_CFLAGS := $(shell pkg-config --cflags assimp 2>/dev/null)
ASSIMP_LIBS := $(shell pkg-config --libs assimp 2>/dev/null)
OIIO_CFLAGS := $(shell pkg-config --cflags OpenImageIO 2>/dev/null)
OIIO_LIBS := $(shell pkg-config --libs OpenImageIO 2>/dev/null)
HOST_LIBS = $(ASSIMP_LIBS) $(OIIO_LIBS) -lstdc++

EMU_LIB_SRC := $(filter-out emulator/tm3emu_main.c,$(wildcard emulator/*.c))
DRV_LIB_SRC := $(filter-out hostdrv/tm3_main.c,$(wildcard hostdrv/*.c)) $(wildcard scenes/*.c)
DRV_LIB_CXX := $(wildcard hostdrv/*.cpp)
BENCH_SRC := $(wildcard tests/bench*.c)
TEST_SRC := $(filter-out tests/conformance.c $(BENCH_SRC),$(wildcard tests/*.c))

EMU_LIB_OBJ := $(EMU_LIB_SRC:%.c=$(BUILD)/%.o)
DRV_LIB_OBJ := $(DRV_LIB_SRC:%.c=$(BUILD)/%.o) $(DRV_LIB_CXX:%.cpp=$(BUILD)/%.o)
TEST_OBJ := $(TEST_SRC:%.c=$(BUILD)/%.o)

all: $(BUILD)/tm3emu $(BUILD)/tm3 $(BUILD)/libtm3drv.a $(BUILD)/tm3-tests $(BUILD)/tm3-conformance $(if $(wildcard tests/bench.c),$(BUILD)/tm3-bench)

$(BUILD)/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(ASSIMP_CFLAGS) -c $< -o $@

$(BUILD)/%.o: %.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) $(OIIO_CFLAGS) -c $< -o $@

$(BUILD)/libtm3emu.a: $(EMU_LIB_OBJ)
	ar rcs $@ $^
$(BUILD)/libtm3drv.a: $(DRV_LIB_OBJ)
	ar rcs $@ $^

$(BUILD)/tm3emu: $(BUILD)/emulator/tm3emu_main.o $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)
$(BUILD)/tm3: $(BUILD)/hostdrv/tm3_main.o $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)
$(BUILD)/tm3-conformance: $(BUILD)/tests/conformance.o
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)
$(BUILD)/tm3-tests: $(TEST_OBJ) $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)
$(BUILD)/tm3-bench: $(BENCH_SRC:%.c=$(BUILD)/%.o) $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)

test: all
	$(BUILD)/tm3-tests --bin $(BUILD)

bench: all
	$(BUILD)/tm3-bench --bin $(BUILD)

clean:
	rm -rf build build-san

.PHONY: all test bench clean
-include $(shell find $(BUILD) -name '*.d' 2>/dev/null)
