# cp_ptp_planner: the two commands are `make test` and `make demo`.
# Everything installs into .venv from PyPI; nothing outside the checkout is needed.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
ROBOT  ?= ur5
STAMP  := $(VENV)/.installed
BENCH_STAMP := $(VENV)/.installed-bench

# DDS stays on loopback for every process started from here.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONUNBUFFERED := 1

.PHONY: venv test demo bench bench-deps lint fuzz explore soak clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements-test.txt setup.py setup.cfg package.xml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip setuptools wheel
	$(PIP) install -r requirements.txt -r requirements-test.txt
	$(PIP) install --no-deps -e .
	touch $@

$(BENCH_STAMP): $(STAMP) requirements-bench.txt
	$(PIP) install -r requirements-bench.txt
	touch $@

bench-deps: $(BENCH_STAMP)

test: $(STAMP)
	$(PY) -m pytest -q -rfER -p no:cacheprovider test

lint: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider test/test_flake8.py test/test_pep257.py

demo: $(STAMP)
	$(PY) -m cp_ptp_planner.demo --robot $(ROBOT) --out out

bench: $(BENCH_STAMP)
	$(PY) bench/run_all.py

fuzz: $(STAMP)
	CP_PTP_FUZZ_EXAMPLES=10000 $(PY) -m pytest -q -p no:cacheprovider -m slow \
		test/test_ros_robustness.py test/test_ros_arm_sim_fuzz.py

# The core's property tests on fresh random draws (`make test` draws the same ones each run).
explore: $(STAMP)
	CP_PTP_HYPOTHESIS_PROFILE=explore $(PY) -m pytest -q -p no:cacheprovider test/test_core_*.py

soak: $(STAMP)
	CP_PTP_SOAK_MOTIONS=500 $(PY) -m pytest -q -s -p no:cacheprovider -m slow test/test_ros_soak.py

clean:
	rm -rf $(VENV) out build install log *.egg-info
