# The README's commands. Each target sets itself up from nothing: a virtual
# environment in .venv, the Python dependencies from PyPI, the Rust extension built
# by maturin in release mode and installed into .venv.

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.deps-installed

.PHONY: all setup build demo test test-rust test-python typecheck bench wheel wheel-check firmware clean

all: test

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "maturin>=1.9,<2" "numpy>=1.24" "scipy>=1.10" "matplotlib>=3.7" "threadpoolctl>=3.1" \
		"pytest>=7" "mypy>=1.10" "numpydoc>=1.6" "control>=0.10" "hypothesis>=6.0" \
		"pyarrow>=14" "dask[distributed]>=2024.1"
	# tqdm draws the command line's progress bars; pandas (an optional extra) is
	# installed so that the DataFrame tests run
	$(PY) -m pip install --quiet "tqdm>=4.60" "pandas>=1.5"
	touch $(STAMP)

setup: $(STAMP)

build: $(STAMP)
	VIRTUAL_ENV=$(abspath $(VENV)) $(VENV)/bin/maturin develop --release --quiet

demo: build
	$(VENV)/bin/sandlash reproduce paper-sim --out out/paper-sim

test-rust:
	# std, with the serde derives the binding's checkpoints use (their round trips)
	cargo test -p sandlash-core --features serde --quiet
	# the core must also build, and pass its tests, as no_std (no default features),
	# and build as no_std with serde
	cargo test -p sandlash-core --no-default-features --quiet
	cargo check -p sandlash-core --no-default-features --features serde --quiet
	# the C API: bad input through raw pointers, bit-equality with the core, no
	# allocation in init/step (a counting allocator), and include/sandlash.h against
	# a fresh cbindgen generation (SANDLASH_WRITE_HEADER=1 rewrites it)
	cargo test -p sandlash-ffi --quiet
	# the firmware capacity (4 states, 1 output), f64 and f32: a switched filter in
	# at most 1 KB (asserted; the sizes printed with --nocapture), and the f32 kf
	# against a textbook f64 Kalman filter
	cargo test -p sandlash-core --no-default-features --features max-states-4,max-outputs-1 --lib --quiet firmware
	cargo test -p sandlash-core --no-default-features --features max-states-4,max-outputs-1,f32 --lib --quiet firmware

# the package's types, checked against the extension's stub python/sandlash/_core.pyi
typecheck: build
	$(PY) -m mypy python/sandlash

test-python: build
	$(PY) -m pytest -q

test: test-rust typecheck test-python

bench: build
	$(PY) -m pip install --quiet "filterpy>=1.4"
	$(PY) benchmarks/bench_filters.py
	$(PY) benchmarks/bench_estimators.py
	$(PY) benchmarks/bench_identify.py
	# the filters from C (examples/c) against the Python API, and the state sizes
	$(PY) benchmarks/bench_c.py

# An abi3 wheel (CPython >= 3.10) tagged manylinux2014 in dist/, for users without
# Rust: cross-linked by zig (from PyPI) against glibc 2.17. Its own build in
# target/x86_64-unknown-linux-gnu, beside the one `make build` keeps.
wheel: $(STAMP)
	$(PY) -m pip install --quiet "ziglang>=0.12"
	rm -f dist/sandlash-*.whl
	PATH=$(abspath $(VENV))/bin:$$PATH VIRTUAL_ENV=$(abspath $(VENV)) $(VENV)/bin/maturin build --release \
		--zig --compatibility manylinux2014 --out dist

# The wheel installed into a fresh environment with no Rust on PATH, then
# `sandlash reproduce paper-sim` run from it (.ci/wheel-check.sh)
wheel-check: wheel
	bash .ci/wheel-check.sh

# The C API for a Cortex-M4F/M7 (docs/firmware.md): sandlash-ffi as a no_std staticlib
# with the firmware capacity and f32, then its size: the archive, and what a program
# calling every function of the API links of it (rust-lld, --gc-sections). Needs
# `rustup target add thumbv7em-none-eabihf` and llvm-size; not part of `make test`.
FIRMWARE_TARGET   ?= thumbv7em-none-eabihf
FIRMWARE_FEATURES ?= max-states-4,max-outputs-1,f32,panic-handler
LLVM_SIZE         ?= llvm-size
FIRMWARE_LIB      := target/$(FIRMWARE_TARGET)/firmware/libsandlash_ffi.a
RUST_LLD          = $(shell rustc --print sysroot)/lib/rustlib/$(shell rustc -vV | sed -n 's/^host: //p')/bin/rust-lld
OPEN_PAREN        := (
API_FUNCTIONS     = $(shell grep -o 'sandlash_[a-z_]*$(OPEN_PAREN)' include/sandlash.h | tr -d '$(OPEN_PAREN)' | sort -u)
firmware:
	cargo build -p sandlash-ffi --profile firmware --no-default-features --features $(FIRMWARE_FEATURES) --target $(FIRMWARE_TARGET)
	@echo "the archive ($(FIRMWARE_LIB)), all its objects:"
	@$(LLVM_SIZE) $(FIRMWARE_LIB) | awk 'NR > 1 {t += $$1; d += $$2; b += $$3} END {printf "  text %d  data %d  bss %d\n", t, d, b}'
	$(RUST_LLD) -flavor gnu --gc-sections --strip-debug -o target/$(FIRMWARE_TARGET)/firmware/api.elf --entry sandlash_filter_step \
		$(foreach f,$(API_FUNCTIONS),-u $(f)) $(FIRMWARE_LIB)
	@echo "linked, every function of the API kept (what a firmware calling all of them carries):"
	@$(LLVM_SIZE) target/$(FIRMWARE_TARGET)/firmware/api.elf

clean:
	rm -rf $(VENV) target out dist
