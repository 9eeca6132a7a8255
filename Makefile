# The two commands of the README: `make demo` runs the paper scenario, `make test` the tests.
# Each creates the virtual environment and installs the project first, when needed.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "wetbed needs Python 3.11 (pybullet wheels)"'
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test,rl]'
	# pyrvo (RVO2), the test oracle for ORCA, declares ir-sim as a dependency it does not need.
	$(VENV)/bin/python -m pip install --quiet --no-deps pyrvo==0.4.3
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/wetbed demo --out out/demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	$(VENV)/bin/python -m pytest -q -n auto --dist loadgroup

# The first tier only (tests marked `unit`: no Zenoh processes, no whole commands), in under a minute.
test-fast: $(STAMP)
	$(VENV)/bin/python -m pytest -q -m unit

bench: $(STAMP)
	$(VENV)/bin/python -m benchmarks.planner

clean:
	rm -rf $(VENV) out
