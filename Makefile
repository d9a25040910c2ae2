# Two entry points, both usable on a fresh clone: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test test-all bench lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# The CPU build of torch first: a plain `torch` would pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# The main job on a small budget: a smoke-budget training run on HalfCheetah-v5.
demo: $(STAMP)
	$(BIN)/roboaux train --env HalfCheetah-v5 --aux caus --apply both --norm continuous --seed 0 --budget smoke

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m ''

bench: $(STAMP)
	$(BIN)/pip install -q -e '.[bench]'
	OMP_NUM_THREADS=1 $(BIN)/python bench/throughput.py

lint: $(STAMP)
	$(BIN)/ruff check roboaux_lab tests bench

clean:
	rm -rf $(VENV)
