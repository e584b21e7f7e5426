# moc: `make demo` runs the main job, `make test` runs the whole suite; both set everything up first.
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup demo demo-stop test lint typecheck pytest bench clean

setup:
	@bash scripts/setup.sh

demo: setup
	$(BIN)/moc demo --out demo-output

# The demo leaves its object database running (so its page can be opened); this stops it.
demo-stop:
	@test ! -x $(BIN)/python || $(BIN)/python -c "from moc.server.local import stop_local_server as s; print('stopped' if s('demo-output/server') else 'no demo server running')"

lint: setup
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/ruff format --check src tests benchmarks scripts
	$(BIN)/lint-imports

typecheck: setup
	$(BIN)/mypy

pytest: setup
	$(BIN)/python -m pytest -q -n 2 --dist loadscope

test: lint typecheck pytest

bench: setup
	$(BIN)/python benchmarks/sim_speed.py

clean: demo-stop
	rm -rf $(VENV) demo-output .pytest_cache .mypy_cache .ruff_cache
