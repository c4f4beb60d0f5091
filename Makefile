# The two commands of the README: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Reinstall when the project's metadata changes.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/cervixmj reproduce --out results/reproduce
	$(BIN)/cervixmj simulate --model full --out results/full --rrd results/full.rrd
	$(BIN)/cervixmj balloons --out results/balloons
	$(BIN)/cervixmj render --model full --camera cutaway --size 1280x720 --out results/full_cutaway.mp4

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

lint: $(STAMP)
	$(BIN)/ruff check cervixmj tests viz benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_induction.py

clean:
	rm -rf $(VENV) results
