# Two commands do everything on a fresh Debian/Ubuntu machine:
#   make test   install missing packages, build, run the whole test suite under validation
#   make bench  install missing packages, build (release), run the benchmark
SHELL := /bin/bash
CARGO ?= cargo
# Real scenes: $SIROH_SCENE_DIR, else ../shared/scenes beside the clone when it exists.
SIROH_SCENE_DIR ?= $(if $(wildcard ../shared/scenes),$(abspath ../shared/scenes),)
export SIROH_SCENE_DIR
SIROH_REFERENCE_DIR ?= $(if $(wildcard ../shared/reference),$(abspath ../shared/reference),)
export SIROH_REFERENCE_DIR

.PHONY: deps build test bench lint fmt clean

deps:
	@scripts/install-deps.sh

build: deps
	$(CARGO) build --release

test: deps
	$(CARGO) test --profile ci --all-targets

lint: deps
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets -- -D warnings

bench: build
	target/release/siroh info --scan 16
	target/release/siroh bench --json out/bench.json --csv out/bench.csv --md out/bench.md --svg-dir out

fmt:
	$(CARGO) fmt

clean:
	$(CARGO) clean
