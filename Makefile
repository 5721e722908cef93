# Two commands do all set-up: `make test` and `make demo`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# The CPU wheel of torch 2.13.0 lies on this machine's disk; an unpinned torch pulls a CUDA build.
TORCH  := torch==2.13.0

.PHONY: install test demo bench clean

install: $(STAMP)

$(STAMP): pyproject.toml Makefile
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "$(TORCH)"
	$(PY) -m pip install -q -e ".[dev]" "$(TORCH)"
	touch $(STAMP)

# Two workers, one per core of the development machine; each test file stays on one worker
# (its session fixtures are built once there). Plain `pytest` runs them in one process.
test: install
	$(PY) -m pytest -q -n 2 --dist loadfile

demo: install
	$(VENV)/bin/walkaid demo

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
