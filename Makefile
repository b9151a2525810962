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
PCAP_LIBS := $(shell pkg-config --libs libpcap 2>/dev/null || echo -lpcap)
JANSSON_LIBS := $(shell pkg-config --libs jansson 2>/dev/null || echo -ljansson)
# tm3-sweep, the sweep under MPI (hostdrv/mpi/), is built only where Open MPI is
# installed (pkg-config ompi-c); nothing else needs MPI.
MPI_CFLAGS := $(shell pkg-config --cflags ompi-c 2>/dev/null)
MPI_LIBS := $(shell pkg-config --libs ompi-c 2>/dev/null)
MPI_SWEEP := $(if $(MPI_LIBS),$(BUILD)/tm3-sweep)
# USB (docs/protocol.md §10): the driver's transport uses libusb; the bridge that
# presents an emulated board as a USB device (build/tm3-usbdev) uses umockdev.
LIBUSB_CFLAGS := $(shell pkg-config --cflags libusb-1.0 2>/dev/null)
LIBUSB_LIBS := $(shell pkg-config --libs libusb-1.0 2>/dev/null)
UMOCKDEV_CFLAGS := $(shell pkg-config --cflags umockdev-1.0 2>/dev/null)
UMOCKDEV_LIBS := $(shell pkg-config --libs umockdev-1.0 2>/dev/null)
# OpenImageIO is not linked into the tools: its shim is the module libtm3image.so,
# loaded on first use (hostdrv/image_module.h), so only image work pays its start-up.
HOST_LIBS = $(ASSIMP_LIBS) $(PCAP_LIBS) $(JANSSON_LIBS) $(LIBUSB_LIBS) -ldl

EMU_LIB_SRC := $(filter-out emulator/tm3emu_main.c,$(wildcard emulator/*.c))
DRV_LIB_SRC := $(filter-out hostdrv/tm3_main.c,$(wildcard hostdrv/*.c)) $(wildcard scenes/*.c)
DRV_LIB_CXX := $(wildcard hostdrv/*.cpp)
BENCH_SRC := $(wildcard tests/bench*.c)
TEST_SRC := $(filter-out tests/conformance.c tests/conf_usb.c tests/soak.c $(BENCH_SRC),$(wildcard tests/*.c))

EMU_LIB_OBJ := $(EMU_LIB_SRC:%.c=$(BUILD)/%.o)
DRV_LIB_OBJ := $(DRV_LIB_SRC:%.c=$(BUILD)/%.o)
IMAGE_MODULE := $(BUILD)/libtm3image.so
IMAGE_MODULE_OBJ := $(DRV_LIB_CXX:%.cpp=$(BUILD)/%.o)
TEST_OBJ := $(TEST_SRC:%.c=$(BUILD)/%.o)
# Every external function has a prototype in a header; for the tests that means a
# TM3_TEST missing from tests/test_list.h (which the runner would never run) fails
# the build.
$(EMU_LIB_OBJ) $(DRV_LIB_OBJ) $(TEST_OBJ): CFLAGS += -Wmissing-prototypes
$(IMAGE_MODULE_OBJ): CXXFLAGS += -fPIC

all: $(BUILD)/tm3emu $(BUILD)/tm3 $(BUILD)/tm3-usbdev $(IMAGE_MODULE) $(BUILD)/libtm3drv.a $(BUILD)/tm3-tests $(BUILD)/tm3-conformance $(if $(wildcard tests/bench.c),$(BUILD)/tm3-bench) $(BUILD)/tm3-soak $(MPI_SWEEP)

$(BUILD)/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(ASSIMP_CFLAGS) -c $< -o $@

$(BUILD)/%.o: %.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) $(OIIO_CFLAGS) -c $< -o $@

$(BUILD)/libtm3emu.a: $(EMU_LIB_OBJ)
	rm -f $@ && ar rcs $@ $^
$(BUILD)/libtm3drv.a: $(DRV_LIB_OBJ)
	rm -f $@ && ar rcs $@ $^
$(IMAGE_MODULE): $(IMAGE_MODULE_OBJ)
	$(CXX) $(LDFLAGS) -shared -o $@ $^ $(OIIO_LIBS)

$(BUILD)/hostdrv/tm3drv_usb.o: CFLAGS += $(LIBUSB_CFLAGS)
$(BUILD)/hostdrv/tm3drv_usb.o: | usb-deps
$(BUILD)/usbdev/tm3usbdev.o: | usb-deps
usb-deps:
	@pkg-config --exists libusb-1.0 || { echo "build: libusb-1.0 not found by pkg-config: run sh .ci/install-deps (Debian: libusb-1.0-0-dev)"; exit 1; }
	@pkg-config --exists umockdev-1.0 || { echo "build: umockdev-1.0 not found by pkg-config: run sh .ci/install-deps (Debian: umockdev libumockdev-dev)"; exit 1; }
$(BUILD)/usbdev/tm3usbdev.o: CFLAGS += $(UMOCKDEV_CFLAGS) -Wmissing-prototypes
$(BUILD)/tm3-usbdev: $(BUILD)/usbdev/tm3usbdev.o
	$(CC) $(LDFLAGS) -o $@ $^ $(UMOCKDEV_LIBS) $(LDLIBS)
$(BUILD)/tm3emu: $(BUILD)/emulator/tm3emu_main.o $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)
$(BUILD)/tm3: $(BUILD)/hostdrv/tm3_main.o $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a | $(IMAGE_MODULE)
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)
$(BUILD)/hostdrv/mpi/%.o: hostdrv/mpi/%.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(MPI_CFLAGS) -c $< -o $@
$(BUILD)/tm3-sweep: $(BUILD)/hostdrv/mpi/tm3_sweep_mpi.o $(BUILD)/libtm3drv.a
	$(CC) $(LDFLAGS) -o $@ $^ $(MPI_LIBS) $(JANSSON_LIBS) $(LDLIBS)
$(BUILD)/tests/conf_usb.o: CFLAGS += $(LIBUSB_CFLAGS)
$(BUILD)/tests/conf_usb.o: | usb-deps
$(BUILD)/tm3-conformance: $(BUILD)/tests/conformance.o $(BUILD)/tests/conf_usb.o
	$(CC) $(LDFLAGS) -o $@ $^ $(LIBUSB_LIBS) -lpthread $(LDLIBS)
$(BUILD)/tm3-tests: $(TEST_OBJ) $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a | $(IMAGE_MODULE)
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)
$(BUILD)/tm3-bench: $(BENCH_SRC:%.c=$(BUILD)/%.o) $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a | $(IMAGE_MODULE)
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)
$(BUILD)/tm3-soak: $(BUILD)/tests/soak.o $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a | $(IMAGE_MODULE)
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)

test: all
	$(BUILD)/tm3-tests --bin $(BUILD)

# `make soak` renders SOAK_N times (default 1000) back to back on one board, checking
# every image and the memory and descriptors of every process (docs/reliability.md).
SOAK_N ?= 1000
soak: all
	$(BUILD)/tm3-soak --bin $(BUILD) -n $(SOAK_N)

# `make results` runs the plan docs/results/plan.json with `tm3 sweep` (213 runs: 173
# renders on the board and 40 POV-Ray runs) into $(BUILD)/results/runs.jsonl, then
# tools/results.py reads those runs and writes results.md and results/*.png into
# $(BUILD)/results/: no tracked file changes.  `make results-update` (or RESULTS_UPDATE=1)
# writes docs/results.md and docs/results/* instead.  RESULTS_JOBS=N runs N at once
# (default 1: the timing sections want a quiet machine); RESULTS_RESUME=1 keeps the runs
# already in runs.jsonl (tm3 sweep --resume).  RESULTS_QUICK=1: docs/results/plan-quick.json,
# small sizes, into $(BUILD)/results-quick/ (never docs/).  How long it takes: README.md.
# `make bench` runs it after tm3-bench.  Without gnuplot it writes the tables and says the
# charts were skipped.
RESULTS_QUICK_ON = $(filter-out 0,$(RESULTS_QUICK))
RESULTS_UPDATE_ON = $(and $(filter-out 0,$(RESULTS_UPDATE)),$(if $(RESULTS_QUICK_ON),,1))
RESULTS_JOBS ?= 1
RESULTS_PLAN = docs/results/plan$(if $(RESULTS_QUICK_ON),-quick).json
RESULTS_DIR = $(BUILD)/results$(if $(RESULTS_QUICK_ON),-quick)
RESULTS_OUT = $(if $(RESULTS_UPDATE_ON),docs,$(RESULTS_DIR))
RESULTS_SWEEP = $(BUILD)/tm3 sweep $(RESULTS_PLAN) -o $(RESULTS_DIR)/runs.jsonl -j $(RESULTS_JOBS) \
	$(if $(filter-out 0,$(RESULTS_RESUME)),--resume,--overwrite)
# (a sweep with failed runs exits 1 and the document lists them; a usage or plan error, 2, stops)
RESULTS = mkdir -p $(RESULTS_DIR) && { $(RESULTS_SWEEP) || test $$? -eq 1; } && \
	python3 tools/results.py --tm3 $(BUILD)/tm3 --runs $(RESULTS_DIR)/runs.jsonl --plan $(RESULTS_PLAN) \
	--sweep "$(RESULTS_SWEEP)" --out $(RESULTS_OUT) $(if $(RESULTS_QUICK_ON),--quick)

# The render section of `make bench` times this build against BENCH_BEFORE, the last
# commit whose chips met at a barrier every window (issue 12), exported from git and
# built in $(BUILD)/before; without git history that column is left out.
BENCH_BEFORE ?= 171beb8
$(BUILD)/before/build/tm3:
	rm -rf $(BUILD)/before && mkdir -p $(BUILD)/before
	if git cat-file -e $(BENCH_BEFORE)^{commit} 2>/dev/null; then \
	    git archive $(BENCH_BEFORE) | tar -x -C $(BUILD)/before && \
	    $(MAKE) -C $(BUILD)/before CC=$(CC) build/tm3 build/tm3emu > $(BUILD)/before/build.log 2>&1 || \
	    echo "bench: building $(BENCH_BEFORE) failed, see $(BUILD)/before/build.log"; \
	else echo "bench: commit $(BENCH_BEFORE) is not in this clone: no 'before' column"; fi

bench: all $(BUILD)/before/build/tm3
	mkdir -p $(RESULTS_OUT)/results
	$(BUILD)/tm3-bench --bin $(BUILD) --before $(BUILD)/before/build --render-dat $(RESULTS_OUT)/results/bench_render.dat --usb-md $(RESULTS_OUT)/results/bench_usb.md
	$(RESULTS)

results: $(BUILD)/tm3
	$(RESULTS)
results-update:
	$(MAKE) results RESULTS_UPDATE=1

.PHONY: usb-deps
clean:
	rm -rf build build-san

# ---- fuzzing (tests/fuzz/, docs/reliability.md) --------------------------------------
# `make fuzz` builds every tests/fuzz/fuzz_NAME.c with clang's libFuzzer, AddressSanitizer
# and UBSan into build-fuzz/ and runs each for FUZZ_SECONDS; `make fuzz-smoke` replays
# tests/fuzz/regress/ and runs each for FUZZ_SMOKE_SECONDS (CI).  FUZZ_TARGETS=NAME...
# picks targets.  The project's sources are built by a sub-make with BUILD=build-fuzz.
FUZZ_BUILD = build-fuzz
FUZZ_SECONDS ?= 300
FUZZ_SMOKE_SECONDS ?= 20
# targets fuzz-smoke only replays (reproducers and seeds), e.g. mesh should assimp,
# large and uninstrumented, turn out to fail at random again (docs/reliability.md)
FUZZ_SMOKE_REPLAY_ONLY ?=
FUZZ_TARGETS ?= $(patsubst tests/fuzz/fuzz_%.c,%,$(wildcard tests/fuzz/fuzz_*.c))
FUZZ_HARNESS_SRC := $(wildcard tests/fuzz/harness_*.c)

fuzz-build:
	@test -f "$$(clang -print-file-name=libclang_rt.fuzzer-$$(uname -m).a)" || \
		{ echo "make fuzz: clang's libFuzzer runtime is missing (Debian: apt-get install libclang-rt-dev)"; exit 1; }
	$(MAKE) CC=clang CXX=clang++ SANITIZE=fuzzer-no-link,address,undefined BUILD=$(FUZZ_BUILD) \
		$(FUZZ_TARGETS:%=$(FUZZ_BUILD)/fuzz_%)
fuzz: fuzz-build
	sh tests/fuzz/run.sh $(FUZZ_BUILD) $(FUZZ_SECONDS) $(FUZZ_TARGETS)
fuzz-smoke: fuzz-build
	FUZZ_REPLAY_ONLY="$(FUZZ_SMOKE_REPLAY_ONLY)" sh tests/fuzz/run.sh $(FUZZ_BUILD) $(FUZZ_SMOKE_SECONDS) $(FUZZ_TARGETS)

# (used by the sub-make above, where BUILD is build-fuzz and CFLAGS carry the sanitizers;
# --as-needed keeps libraries no target calls out of the fuzzed process; OpenImageIO is
# never linked, it is the image module)
$(BUILD)/fuzz_%: $(BUILD)/tests/fuzz/fuzz_%.o $(FUZZ_HARNESS_SRC:%.c=$(BUILD)/%.o) $(BUILD)/libtm3drv.a $(BUILD)/libtm3emu.a
	$(CC) $(LDFLAGS) -fsanitize=fuzzer -o $@ $^ -Wl,--as-needed $(HOST_LIBS) $(LDLIBS)

.PRECIOUS: $(BUILD)/tests/fuzz/%.o
.PHONY: all test soak bench results results-update clean fuzz fuzz-build fuzz-smoke
-include $(shell find $(BUILD) -name '*.d' 2>/dev/null)
