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

# The live viewer's browser test (tests/test_viewer.py) needs Debian's Chromium: installed
# here as root, else named (without it that one test is skipped, and says so).
CHROMIUM ?= /usr/bin/chromium
$(CHROMIUM):
	@if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium \
		|| echo "could not install chromium: the viewer's browser test will be skipped"; \
	else echo "the viewer's browser test needs Chromium: sudo apt-get install chromium"; fi

test: $(STAMP) | $(CHROMIUM)
	$(BIN)/python -m pytest -q -n 2

lint: $(STAMP)
	$(BIN)/ruff check cervixmj tests viz benchmarks

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_induction.py

clean:
	rm -rf $(VENV) results
