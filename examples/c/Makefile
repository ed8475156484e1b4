# examples/c: sandlash's C API from plain C.
#
#     make -C examples/c                        # the model of paper-sim
#     make -C examples/c MODEL=path/to/axis.h   # a header from `sandlash codegen SYSTEM --out axis.h`
#
# builds build/estimate (and build/bench, build/check) against the static library
# target/release/libsandlash_ffi.a, which cargo builds in release first.
#
#     make -C examples/c REAL=f32                          # float arithmetic
#     make -C examples/c CAPACITY=max-states-4,max-outputs-1 REAL=f32
#
# builds the same programs against a firmware build of the library (the features of
# sandlash-ffi, with std so that the programs run here) in its own cargo target
# directory and its own build folder (build-f32, build-max-states-4-max-outputs-1-f32,
# ...), with the header's defines to match (-DSANDLASH_F32, -DSANDLASH_MAX_STATES_4, ...).

ROOT    := $(abspath ../..)
CC      ?= cc
CFLAGS  ?= -O2 -std=c99 -Wall -Wextra -Werror
CARGO   ?= cargo
SANDLASH ?= $(ROOT)/.venv/bin/sandlash
# the library's build: f64 or f32, and the capacity features (empty: 16 states, 4 outputs)
REAL    ?= f64
CAPACITY ?=
comma   := ,
FEATURES := $(strip $(subst $(comma), ,$(CAPACITY)) $(filter f32,$(REAL)))
ifeq ($(FEATURES),)
BUILD   ?= build
TARGET_DIR := $(ROOT)/target
CARGO_FEATURES :=
DEFINES :=
else
TAG     := $(subst $(eval) ,-,$(FEATURES))
BUILD   ?= build-$(TAG)
TARGET_DIR := $(ROOT)/target/ffi-$(TAG)
CARGO_FEATURES := --no-default-features --features std,$(subst $(eval) ,$(comma),$(FEATURES))
DEFINES := $(foreach f,$(FEATURES),-DSANDLASH_$(shell echo $(f) | tr a-z- A-Z_))
endif
LIB     := $(TARGET_DIR)/release/libsandlash_ffi.a
# what the static library needs from the system (rustc --print native-static-libs)
LDLIBS  := -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc

# the default model: paper-sim, generated from the package in the repository's .venv
MODEL   ?= $(BUILD)/paper-sim.h
MODEL_ABS := $(abspath $(MODEL))

.PHONY: all lib clean FORCE
all: $(BUILD)/estimate $(BUILD)/bench $(BUILD)/check

# cargo decides whether anything changed
lib:
	cd $(ROOT) && $(CARGO) build -p sandlash-ffi --release --quiet $(CARGO_FEATURES) --target-dir $(TARGET_DIR)

$(LIB): lib

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/paper-sim.h: | $(BUILD)
	$(SANDLASH) codegen paper-sim --out $@ --quiet

# the model the programs include: a copy of MODEL, replaced only when MODEL's content
# differs, so that another MODEL rebuilds them and the same one does not
$(BUILD)/model.h: $(MODEL) FORCE | $(BUILD)
	cmp -s $(MODEL_ABS) $@ || cp $(MODEL_ABS) $@

FORCE:

$(BUILD)/estimate: estimate.c $(BUILD)/model.h $(ROOT)/include/sandlash.h lib
	$(CC) $(CFLAGS) $(DEFINES) -I$(ROOT)/include -I$(BUILD) -o $@ estimate.c $(LIB) $(LDLIBS)

$(BUILD)/bench: bench.c $(BUILD)/model.h $(ROOT)/include/sandlash.h lib
	$(CC) $(CFLAGS) $(DEFINES) -I$(ROOT)/include -I$(BUILD) -o $@ bench.c $(LIB) $(LDLIBS)

$(BUILD)/check: check.c $(BUILD)/model.h $(ROOT)/include/sandlash.h lib
	$(CC) $(CFLAGS) $(DEFINES) -I$(ROOT)/include -I$(BUILD) -o $@ check.c $(LIB) $(LDLIBS)

clean:
	rm -rf $(BUILD)
