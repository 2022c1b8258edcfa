# Developer habits in one place. `make test` is what CI runs (see .ci/run).
PY ?= python

.PHONY: dev test lint stubtest bench fmt

dev:            ## build the extension into the active venv
	maturin develop --release

test:           ## Rust + Python tests (the README's test command, without the install)
	cargo test --locked
	$(PY) -m pytest -q

lint:           ## formatting and static checks
	cargo fmt --check
	cargo clippy --all-targets -- -D warnings
	cargo clippy --features python -- -D warnings
	$(PY) -m mypy python/faceexpr --ignore-missing-imports

stubtest:       ## the hand-written _core.pyi against the built module
	$(PY) -m mypy.stubtest faceexpr._core

bench:          ## benchmarks (not part of the test run); results go to benchmarks/*.md
	cargo bench
	$(PY) benchmarks/bench_formats.py
	$(PY) benchmarks/bench_geometry.py
	$(PY) benchmarks/morph/run.py

fmt:
	cargo fmt
