# Developer habits in one place. `make test` is what CI runs (see .ci/run).
PY ?= python

.PHONY: dev test test-data lint stubtest bench fmt

dev:            ## build the extension into the active venv
	maturin develop --release

test:           ## Rust + Python tests (the README's test command, without the install)
	cargo test --locked
	$(PY) -m pytest -q

test-data:      ## the Rust tests that need ../shared/data (ignored by a plain cargo test)
	cargo test --locked -- --ignored

lint:           ## the lint gate CI runs first: rustfmt, clippy -D warnings, ruff, mypy
	bash .ci/lint-source

stubtest:       ## the hand-written _core.pyi against the built module
	$(PY) -m mypy.stubtest faceexpr._core --allowlist stubtest-allowlist.txt

bench:          ## every benchmark (not part of the test run); each writes benchmarks/RESULTS_<topic>.md
	cargo bench
	for b in benchmarks/bench_*.py benchmarks/morph/bench_*.py; do $(PY) $$b || exit 1; done
	$(PY) benchmarks/synthesis/tune_surface.py --write benchmarks/synthesis/TUNING_surface.md
	$(PY) benchmarks/synthesis/bench_surface.py --write benchmarks/synthesis/RESULTS_surface.md

fmt:            ## apply the formatters (rustfmt, ruff format, ruff's safe fixes)
	cargo fmt
	$(PY) -m ruff format python tests examples benchmarks scripts
	$(PY) -m ruff check --fix python tests examples benchmarks scripts
