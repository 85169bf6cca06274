# Two commands on a fresh machine: `make demo` and `make test`. Both do the whole set-up first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# ROS 2 discovery stays on this host; every test or launcher process picks its own domain id.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: setup demo test test-slow bench lint clean

setup: $(STAMP)

# The ros-jazzy-* wheels only where no ROS 2 is installed (CONTRACT.md: never forced onto ROS).
# requirements/install.py: uv when it can be had (same packages as pip, in parallel), else pip.
$(STAMP): setup.py requirements/ros.txt requirements/dev.txt requirements/install.py package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	if [ -f /opt/ros/jazzy/setup.bash ]; then \
	  echo "ROS 2 Jazzy found in /opt/ros/jazzy: not installing the ros-jazzy-* wheels"; \
	  $(PY) requirements/install.py -r requirements/dev.txt -e .; \
	else \
	  $(PY) requirements/install.py -r requirements/ros.txt -r requirements/dev.txt -e .; \
	fi
	$(PY) -m slip_ukf_ros.core.jit  # compile the numba kernels once per machine (cached on disk)
	touch $(STAMP)

demo: setup
	$(PY) -m slip_ukf_ros.app.demo

# Two pytest-xdist workers by default, one group per module (test/conftest.py: module fixtures run once,
# longest groups first); PYTEST_WORKERS=0 runs serially (docs/test_suite.md).
PYTEST_WORKERS ?= 2
XDIST := $(if $(filter 0,$(PYTEST_WORKERS)),,-n $(PYTEST_WORKERS) --dist loadgroup --no-loadscope-reorder)

test: setup
	$(PY) -m pytest -q -m "not slow" $(XDIST)

test-slow: setup
	$(PY) -m pytest -q -m slow $(XDIST)

bench: setup
	$(PY) benchmarks/run_all.py

# One linter and one formatter over the tree (pyproject.toml [tool.ruff]); .ci/run runs this before the tests.
lint: setup
	$(VENV)/bin/ruff check slip_ukf_ros test benchmarks docs launch
	$(VENV)/bin/ruff format --check slip_ukf_ros test benchmarks docs launch

clean:
	rm -rf $(VENV) build install log runs *.egg-info
