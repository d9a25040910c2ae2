# Two entry points, both usable on a fresh clone: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test test-all bench lint clean

$(STAMP): pyproject.toml
	@# MuJoCo's offscreen renderer (figure 3) needs EGL; install Debian's packages when we can.
	@ldconfig -p 2>/dev/null | grep -q libEGL_mesa || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null \
	  && (apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null) \
	  || echo "note: libegl1 libegl-mesa0 libgl1-mesa-dri missing: figure 3 cannot render"; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# The CPU build of torch first: a plain `torch` would pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# The main job on a small budget: the thesis' figure-5 study at the smoke budget (72 jobs, about
# two minutes on 2 cores), into the SQLite store db/roboaux.sqlite, then its figure.
demo: $(STAMP)
	$(BIN)/roboaux study run individual-losses --budget smoke
	$(BIN)/roboaux report figure5

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m ''

bench: $(STAMP)
	$(BIN)/pip install -q -e '.[bench]'
	OMP_NUM_THREADS=1 $(BIN)/python bench/throughput.py

lint: $(STAMP)
	$(BIN)/ruff check roboaux_lab tests bench
	$(BIN)/mypy roboaux_lab

clean:
	rm -rf $(VENV)
