# Two commands on a fresh machine (Python >= 3.10 and make):
#   make demo   set up .venv, install kdgc, run the paper's experiment (plots in results/paper)
#   make test   set up .venv with the test extra, run ruff and the test suite
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= results/paper
# the robot tests' files (a 1 kHz loop against franky-sim in real time: run alone, after
# the parallel run, which deselects them; collecting only these saves the suite's 8 s of
# collection; tests/test_architecture.py checks that no robot test lives elsewhere)
ROBOT_TESTS := $(wildcard tests/test_franka*.py)

.PHONY: demo test install install-test bench clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

# (--no-compile: the dependencies' modules are byte-compiled when first imported, not all
# at install; measured here: the test extra's install 63 s -> 39 s)
$(VENV)/.installed: pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install -q --no-compile -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install -q --no-compile -e '.[test]'
	touch $@ $(VENV)/.installed

install: $(VENV)/.installed
install-test: $(VENV)/.installed-test

demo: install
	$(VENV)/bin/kdgc paper all --out $(OUT)

test: install-test
	$(VENV)/bin/ruff check kdgc tests benchmarks
	$(PY) -m pytest -q -n auto --dist worksteal -m 'not robot'
	$(PY) -m pytest -q -m 'robot and not unsteady' $(ROBOT_TESTS)

bench: install
	$(PY) benchmarks/bench_step.py

clean:
	rm -rf $(VENV) results build dist *.egg-info
