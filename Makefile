# tm3rt build.  `make` builds everything into build/; `make test` runs every test and
# ends with "N passed, N failed"; `make bench` runs the benchmarks.
# Sanitizers: make SANITIZE=address,undefined   Compiler: make CC=clang
CC ?= cc
BUILD ?= build
SANITIZE ?=
OPT ?= -O2
CFLAGS_BASE = -std=c11 -D_GNU_SOURCE -Wall -Wextra -Werror -g $(OPT) -MMD -MP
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
CXXFLAGS_BASE = -std=c++17 -Wall -Wextra -Werror -g $(OPT) -MMD -MP
ifneq ($(SANITIZE),)
CXXFLAGS_BASE += -fsanitize=$(SANITIZE) -fno-omit-frame-pointer -fno-sanitize-recover=all
# no UBSan checks of C++ alone in the shim (vptr; clang's function too): the C driver
# that links the programs does not bring clang's C++ half of the UBSan runtime, which
# holds their handlers (docs/image.md "clang + SANITIZE=undefined")
COMMA := ,
CXX_ONLY_UBSAN := $(if $(findstring clang,$(CXX)),vptr$(COMMA)function,vptr)
CXXFLAGS_BASE += $(if $(findstring undefined,$(SANITIZE)),-fno-sanitize=$(CXX_ONLY_UBSAN))
endif
CXXFLAGS += $(CXXFLAGS_BASE)

# Libraries found through pkg-config (installed by .ci/install-deps).
ASSIMP_CFLAGS := $(shell pkg-config --cflags assimp 2>/dev/null)
ASSIMP_LIBS := $(shell pkg-config --libs assimp 2>/dev/null)
OIIO_CFLAGS := $(shell pkg-config --cflags OpenImageIO 2>/dev/null)
OIIO_LIBS := $(shell pkg-config --libs OpenImageIO 2>/dev/null)
PCAP_LIBS := $(shell pkg-config --libs libpcap 2>/dev/null || echo -lpcap)
JANSSON_LIBS := $(shell pkg-config --libs jansson 2>/dev/null || echo -ljansson)
PNG_LIBS := $(shell pkg-config --libs libpng 2>/dev/null || echo -lpng)
# tm3-sweep, the sweep under MPI (hostdrv/sweep/tm3_sweep_mpi.c), is built only where Open MPI is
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
# loaded on first use (hostdrv/io/image_module.h), so only image work pays its start-up.
HOST_LIBS = $(ASSIMP_LIBS) $(PCAP_LIBS) $(JANSSON_LIBS) $(LIBUSB_LIBS) $(PNG_LIBS) -ldl

# ---- layers (docs/architecture.md "Layers"; README.md "Layout") ---------------------
# Each folder is one layer, built into its own library, and compiled with the include
# paths of just the layers it may use: a file that reaches past them fails to build.
#   protocol/          the wire contract (headers only)          uses nothing
#   protocol/model/    the bit-exact model both sides share      protocol
#   emulator/sim/      simulation kernel: time, links, chip runtime, SRAM   protocol
#   emulator/roles/    the chip roles (jig, isect, hier, shader)  sim model protocol
#   emulator/board/    the board: host link, registers, DMA, runs     roles sim protocol
#   emulator/usbdev/   the board presented as a USB device        protocol
#   scenes/            the mesh type and the built-in scenes      protocol
#   hostdrv/driver/    the host driver (socket and USB transports)    protocol
#   hostdrv/trace/     trace capture and its file formats          driver protocol
#   hostdrv/io/        mesh loading, images, output paths          scenes
#   hostdrv/render/    scene compiler, hierarchy builder, render library
#                                                 driver model scenes protocol
#   hostdrv/ref/       software references, POV-Ray, stability   render io driver model scenes protocol
#   hostdrv/sweep/     design-space sweeps (tm3 sweep, tm3-sweep)  nothing
#   hostdrv/cli/       the tm3 commands: thin clients of the above     all host layers
LAYERS := model sim roles board usbdev scenes driver trace io render ref sweep cli
DIR_model := protocol/model
DIR_sim := emulator/sim
DIR_roles := emulator/roles
DIR_board := emulator/board
DIR_usbdev := emulator/usbdev
DIR_scenes := scenes
DIR_driver := hostdrv/driver
DIR_trace := hostdrv/trace
DIR_io := hostdrv/io
DIR_render := hostdrv/render
DIR_ref := hostdrv/ref
DIR_sweep := hostdrv/sweep
DIR_cli := hostdrv/cli
USES_model :=
USES_sim :=
USES_roles := sim model
USES_board := roles sim
USES_usbdev :=
USES_scenes :=
USES_driver :=
USES_trace := driver
USES_io := scenes
USES_render := driver model scenes
USES_ref := render io driver model scenes
USES_sweep :=
USES_cli := ref render trace io driver model scenes sweep
# -I for a layer: itself, the layers it uses, and protocol/ (every layer but sweep and io)
layer_inc = -I$(DIR_$(1)) $(foreach u,$(USES_$(1)),-I$(DIR_$(u))) $(if $(filter sweep io,$(1)),,-Iprotocol)
$(foreach l,$(LAYERS),$(eval $(BUILD)/$(DIR_$(l))/%.o: LAYER_INC = $(call layer_inc,$(l))))
# programs: tm3emu uses the board's layers; tests, benches and fuzz harnesses use all
$(BUILD)/emulator/tm3emu_main.o: LAYER_INC = $(call layer_inc,board)
ALL_INC := -Iprotocol $(foreach l,$(LAYERS),-I$(DIR_$(l)))
LAYER_INC ?= $(ALL_INC)

# one library per layer; programs (a main) stay out of them
PROGRAM_SRC := emulator/tm3emu_main.c hostdrv/cli/tm3_main.c hostdrv/sweep/tm3_sweep_mpi.c
$(foreach l,$(LAYERS),$(eval SRC_$(l) := $(filter-out $(PROGRAM_SRC),$(wildcard $(DIR_$(l))/*.c))))
$(foreach l,$(LAYERS),$(eval LIB_$(l) := $(BUILD)/libtm3$(l).a))
# link order: a library before the ones it uses.  The model comes last in every
# list (both sides use it); make's $^ keeps only a prerequisite's first place, so
# HOST_LAYER_LIBS leaves it out and each program names it after everything else.
EMU_LIBS := $(LIB_board) $(LIB_roles) $(LIB_sim) $(LIB_model)
HOST_LAYER_LIBS := $(LIB_cli) $(LIB_ref) $(LIB_render) $(LIB_trace) $(LIB_io) $(LIB_driver) $(LIB_scenes) $(LIB_sweep)
DRV_LIB_CXX := $(wildcard hostdrv/io/*.cpp)
BENCH_SRC := $(wildcard tests/bench*.c)
TEST_SRC := $(filter-out tests/conformance.c tests/conf_usb.c tests/usb_std.c tests/soak.c $(BENCH_SRC),$(wildcard tests/*.c))

LIB_OBJ := $(foreach l,$(filter-out usbdev,$(LAYERS)),$(SRC_$(l):%.c=$(BUILD)/%.o))
IMAGE_MODULE := $(BUILD)/libtm3image.so
IMAGE_MODULE_OBJ := $(DRV_LIB_CXX:%.cpp=$(BUILD)/%.o)
TEST_OBJ := $(TEST_SRC:%.c=$(BUILD)/%.o)
# Every external function has a prototype in a header; for the tests that means a
# TM3_TEST missing from tests/test_list.h (which the runner would never run) fails
# the build.
$(LIB_OBJ) $(TEST_OBJ): CFLAGS += -Wmissing-prototypes
$(IMAGE_MODULE_OBJ): CXXFLAGS += -fPIC

all: $(BUILD)/tm3emu $(BUILD)/tm3 $(BUILD)/tm3-usbdev $(IMAGE_MODULE) $(foreach l,$(filter-out usbdev,$(LAYERS)),$(LIB_$(l))) $(BUILD)/tm3-tests $(BUILD)/tm3-conformance $(BUILD)/tm3-usbstd $(if $(wildcard tests/bench.c),$(BUILD)/tm3-bench) $(BUILD)/tm3-soak $(BUILD)/example-render $(MPI_SWEEP)

$(BUILD)/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(LAYER_INC) $(ASSIMP_CFLAGS) -c $< -o $@

$(BUILD)/%.o: %.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) $(LAYER_INC) $(OIIO_CFLAGS) -c $< -o $@

define layer_lib
$$(LIB_$(1)): $$(SRC_$(1):%.c=$$(BUILD)/%.o)
	rm -f $$@ && ar rcs $$@ $$^
endef
$(foreach l,$(filter-out usbdev,$(LAYERS)),$(eval $(call layer_lib,$(l))))
$(IMAGE_MODULE): $(IMAGE_MODULE_OBJ)
	$(CXX) $(LDFLAGS) -shared -o $@ $^ $(OIIO_LIBS)

$(BUILD)/hostdrv/driver/tm3drv_usb.o: CFLAGS += $(LIBUSB_CFLAGS)
$(BUILD)/hostdrv/driver/tm3drv_usb.o: | usb-deps
$(BUILD)/emulator/usbdev/tm3usbdev.o: | usb-deps
usb-deps:
	@pkg-config --exists libusb-1.0 || { echo "build: libusb-1.0 not found by pkg-config: run sh .ci/install-deps (Debian: libusb-1.0-0-dev)"; exit 1; }
	@pkg-config --exists umockdev-1.0 || { echo "build: umockdev-1.0 not found by pkg-config: run sh .ci/install-deps (Debian: umockdev libumockdev-dev)"; exit 1; }
$(BUILD)/emulator/usbdev/tm3usbdev.o: CFLAGS += $(UMOCKDEV_CFLAGS) -Wmissing-prototypes
$(BUILD)/tm3-usbdev: $(BUILD)/emulator/usbdev/tm3usbdev.o
	$(CC) $(LDFLAGS) -o $@ $^ $(UMOCKDEV_LIBS) $(LDLIBS)
$(BUILD)/tm3emu: $(BUILD)/emulator/tm3emu_main.o $(EMU_LIBS)
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)
$(BUILD)/tm3: $(BUILD)/hostdrv/cli/tm3_main.o $(HOST_LAYER_LIBS) $(LIB_model) | $(IMAGE_MODULE)
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)
$(BUILD)/hostdrv/sweep/tm3_sweep_mpi.o: CFLAGS += $(MPI_CFLAGS)
$(BUILD)/tm3-sweep: $(BUILD)/hostdrv/sweep/tm3_sweep_mpi.o $(LIB_sweep)
	$(CC) $(LDFLAGS) -o $@ $^ $(MPI_LIBS) $(JANSSON_LIBS) $(LDLIBS)
$(BUILD)/tests/conf_usb.o: CFLAGS += $(LIBUSB_CFLAGS)
$(BUILD)/tests/conf_usb.o: | usb-deps
$(BUILD)/tm3-conformance: $(BUILD)/tests/conformance.o $(BUILD)/tests/conf_usb.o
	$(CC) $(LDFLAGS) -o $@ $^ $(LIBUSB_LIBS) -lpthread $(LDLIBS)
# tm3-usbstd: the USB 2.0 standard requests, one libusb call each (tests/test_usb.c)
$(BUILD)/tests/usb_std.o: CFLAGS += $(LIBUSB_CFLAGS)
$(BUILD)/tests/usb_std.o: | usb-deps
$(BUILD)/tm3-usbstd: $(BUILD)/tests/usb_std.o
	$(CC) $(LDFLAGS) -o $@ $^ $(LIBUSB_LIBS) $(LDLIBS)
# docs/examples/render_library.c: a program that renders through the libraries alone
# (no CLI), compiled with just the include paths of the layers it uses
$(BUILD)/docs/examples/%.o: LAYER_INC = -Iprotocol $(call layer_inc,render)
$(BUILD)/example-render: $(BUILD)/docs/examples/render_library.o $(LIB_render) $(LIB_driver) $(LIB_scenes) $(LIB_model)
	$(CC) $(LDFLAGS) -o $@ $^ $(LIBUSB_LIBS) $(LDLIBS)
$(BUILD)/tm3-tests: $(TEST_OBJ) $(HOST_LAYER_LIBS) $(EMU_LIBS) | $(IMAGE_MODULE)
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)
$(BUILD)/tm3-bench: $(BENCH_SRC:%.c=$(BUILD)/%.o) $(HOST_LAYER_LIBS) $(EMU_LIBS) | $(IMAGE_MODULE)
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)
$(BUILD)/tm3-soak: $(BUILD)/tests/soak.o $(HOST_LAYER_LIBS) $(EMU_LIBS) | $(IMAGE_MODULE)
	$(CC) $(LDFLAGS) -o $@ $^ $(HOST_LIBS) $(LDLIBS)

# TEST_SKIP: names (substrings) of tests to leave out, each listed as skipped; CI's
# sanitized run leaves out the placement variants that repeat the plain run's
# coverage (.ci/run says which and why).
TEST_SKIP ?=
test: all check-layers
	$(BUILD)/tm3-tests --bin $(BUILD) $(foreach t,$(TEST_SKIP),--skip $(t))

# `make check-layers`: the include paths really keep each layer to the layers it may
# use: for every layer, one header of every layer it may not use must fail to be found.
RPAREN := )
HEADER_OF = $(firstword $(wildcard $(DIR_$(1))/*.h))
check-layers:
	@fails=0; n=0; for pair in $(foreach l,$(LAYERS),$(foreach o,$(filter-out $(l) $(USES_$(l)),$(LAYERS)),$(if $(call HEADER_OF,$(o)),$(l):$(o):$(notdir $(call HEADER_OF,$(o)))))); do \
	    l=$${pair%%:*}; rest=$${pair#*:}; o=$${rest%%:*}; h=$${rest#*:}; n=$$((n+1)); \
	    case $$l in $(foreach l,$(LAYERS),$(l)$(RPAREN) inc="$(call layer_inc,$(l))";;) esac; \
	    if printf '#include "%s"\n' "$$h" | $(CC) -fsyntax-only -x c $$inc - 2>/dev/null; then \
	        echo "check-layers: layer $$l can include $$h of layer $$o, which it may not use"; fails=$$((fails+1)); fi; \
	done; test $$fails -eq 0 && echo "check-layers: $$n forbidden includes refused"

# `make soak` renders SOAK_N times (default 1000) back to back on one board, checking
# every image and the memory and descriptors of every process (docs/reliability.md).
SOAK_N ?= 1000
soak: all
	$(BUILD)/tm3-soak --bin $(BUILD) -n $(SOAK_N)

# `make results` runs the plan docs/results/plan.json with `tm3 sweep` (223 runs: 183
# renders on the board and 40 POV-Ray runs) into $(BUILD)/results/runs.jsonl, then
# tools/results.py reads those runs and, with the words of tools/results_template.md,
# writes results.md, results/tables.md (the long tables), results/figures.json (the
# commands behind each chart) and results/*.png into $(BUILD)/results/: no tracked
# file changes.  `make results-update` (or RESULTS_UPDATE=1)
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
	$(BUILD)/tm3-bench --bin $(BUILD) --before $(BUILD)/before/build --render-dat $(RESULTS_OUT)/results/bench_render.dat --usb-md $(RESULTS_OUT)/results/bench_usb.md --placement-md $(RESULTS_OUT)/results/bench_placement.md
	$(RESULTS)

results: $(BUILD)/tm3
	$(RESULTS)
results-update:
	$(MAKE) results RESULTS_UPDATE=1

.PHONY: usb-deps
clean:
	rm -rf build build-san build-clang

# ---- fuzzing (tests/fuzz/, docs/reliability.md) --------------------------------------
# `make fuzz` builds every tests/fuzz/fuzz_NAME.c with clang's libFuzzer, AddressSanitizer
# and UBSan into build-fuzz/ and runs each for FUZZ_SECONDS; `make fuzz-smoke` replays
# tests/fuzz/regress/ and runs each for FUZZ_SMOKE_SECONDS (CI).  FUZZ_TARGETS=NAME...
# picks targets.  The project's sources are built by a sub-make with BUILD=build-fuzz.
FUZZ_BUILD = build-fuzz
FUZZ_SECONDS ?= 300
FUZZ_SMOKE_SECONDS ?= 15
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
$(BUILD)/fuzz_%: $(BUILD)/tests/fuzz/fuzz_%.o $(FUZZ_HARNESS_SRC:%.c=$(BUILD)/%.o) $(HOST_LAYER_LIBS) $(EMU_LIBS)
	$(CC) $(LDFLAGS) -fsanitize=fuzzer -o $@ $^ -Wl,--as-needed $(HOST_LIBS) $(LDLIBS)

# ---- make install, libtm3.so, man pages: mk/install.mk ---------------------------------
include mk/install.mk

.PRECIOUS: $(BUILD)/tests/fuzz/%.o
.PHONY: all test check-layers soak bench results results-update clean fuzz fuzz-build fuzz-smoke
-include $(shell find $(BUILD) -name '*.d' 2>/dev/null)
