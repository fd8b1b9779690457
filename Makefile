# Every target sets up .venv itself on first use: a fresh machine needs only Python 3.11.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
# No default participant: a real participant's folder is never written to unnoticed. A simulated
# or --pilot run without PARTICIPANT goes to the pilot id PILOT01 (and is marked a pilot).
PARTICIPANT ?= $(if $(or $(findstring --simulated,$(ARGS)),$(findstring --pilot,$(ARGS))),PILOT01,)
ARGS ?=

.PHONY: run test check lint smoke bench docs format clean ros

# Every module of opto and what its commands import inside them (typer's help and errors too),
# imported once at install so that their bytecode is written: 1,573 of the venv's 10,433 files, not
# all of them (uv's --compile-bytecode, as pip does: test suites, pip, mypy, most of Ray), and a
# fresh clone's venv in 12 s, not 30 (docs/benchmarks.md, stop 44). A module missed here is compiled
# by the first process that may write bytecode (`make test`, a shell without the setting). In two
# processes of about the same length, one per core
WARM_OPTO := import importlib, pkgutil, opto_cli; \
	[importlib.import_module(m.name) for m in pkgutil.walk_packages(opto_cli.__path__, 'opto_cli.')]; \
	import matplotlib.pyplot, pyreadstat, pybullet_data, typer.rich_utils, rich.markdown, rich.traceback
WARM_MORE := import ray, scipy.stats

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or: make PYTHON=python3 ...)"; exit 1; }
	$(PYTHON) -m venv --without-pip $(VENV)
	@# uv (Astral's installer) puts in the same packages as pip in seconds where pip takes a minute
	@# (docs/benchmarks.md, stop 43), itself put in by $(PYTHON)'s pip (the venv's own pip, from
	@# ensurepip, took 4 s more). Where uv cannot be had, the venv's pip does it all
	$(PYTHON) -m pip --python $(BIN)/python install --quiet uv && $(BIN)/uv pip install --quiet --link-mode copy \
		--python $(BIN)/python pip -e '.[dev,ray]' || { echo "uv failed: installing with pip"; \
		$(BIN)/python -m ensurepip --default-pip >/dev/null || { echo "no pip for $(PYTHON) (Debian: apt install python3.11-venv)"; exit 1; }; \
		$(BIN)/python -m pip install --quiet --upgrade pip && $(BIN)/python -m pip install --quiet -e '.[dev,ray]'; }
	@# The bytecode of what opto imports, written by importing it: under PYTHONDONTWRITEBYTECODE
	@# (as on these machines) every `opto` would otherwise compile pandas, scipy and the rest
	@# afresh (`opto analyze` 3.3 s, not 1.3)
	PYTHONDONTWRITEBYTECODE= $(BIN)/python -c "$(WARM_MORE)" & more=$$!; \
		PYTHONDONTWRITEBYTECODE= $(BIN)/python -c "$(WARM_OPTO)" && wait $$more
	@touch $(STAMP)

# ROS 1 from Debian's packages, for `opto robot ros-bridge` and `ros-sim` (docs/ros.md). They install
# for the system's python3 (3.11, like the venv's) in /usr/lib/python3/dist-packages; the ROS
# commands reach ROS's own modules there through one import finder (opto_cli/robot/ros/__init__.py),
# not a .pth, so Debian's copies of other libraries never shadow the venv's.
ROS_PACKAGES := ros-core python3-rospy python3-actionlib python3-genpy python3-actionlib-msgs \
	python3-std-msgs python3-std-srvs python3-rosgraph-msgs python3-sensor-msgs \
	python3-geometry-msgs python3-trajectory-msgs

## ros: install ROS 1 (roscore, rospy, actionlib, the message packages) with apt-get; needs root
ros:
	@command -v apt-get >/dev/null 2>&1 || { echo "make ros needs apt-get (Debian or Ubuntu)"; exit 1; }
	@test "$$(id -u)" = 0 || { echo "make ros needs root: sudo make ros"; exit 1; }
	DEBIAN_FRONTEND=noninteractive apt-get update -qq
	DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(ROS_PACKAGES)

## run: the whole study for $(PARTICIPANT) on the simulated Sawyer; the experimenter types the choices
run: $(STAMP)
	@test -n "$(PARTICIPANT)" || { echo "make run needs PARTICIPANT=P07 (the participant's id); a pilot: make run ARGS=\"--simulated --seed 1\" (PILOT01)"; exit 2; }
	@# exit 3 is a pause (everything saved, the hint printed): not a failure of make's
	$(BIN)/opto run --participant $(PARTICIPANT) $(ARGS) || { code=$$?; test $$code -eq 3 || exit $$code; }

# The package's bytecode, written once before the tests: with PYTHONDONTWRITEBYTECODE set (as on
# these machines) every `opto` process a test starts would compile its modules again (~0.2 s each).
PYC := $(BIN)/python -m compileall -q -j 0 opto_cli >/dev/null
# The test run itself may write bytecode (PYTHONDONTWRITEBYTECODE emptied for it alone), into the
# gitignored __pycache__ folders as compileall does: pytest's assertion-rewritten test modules are
# then rewritten once, by xdist's controller before its workers start (tests/conftest.py), and not
# once per worker in every run (12 CPU s each). Outside `make test` and `make check` the setting
# keeps its meaning: a plain `pytest` under PYTHONDONTWRITEBYTECODE=1 writes nothing.
PYTEST := PYTHONDONTWRITEBYTECODE= $(BIN)/python -m pytest

# Two xdist workers more than cores: a fifth of the suite's wall time is tests waiting on the
# processes they start (ROS's, Ray's, a session's), and the extra workers fill those cores. On 2
# cores 4 workers ran the suite in 246 s, 3 in 252 s, 2 in 275 s (docs/benchmarks.md, stop 42);
# later 4 in 208 s, 3 in 214 s (stop 43).
TEST_WORKERS ?= $(shell echo $$(( $$(nproc 2>/dev/null || echo 1) + 2 )))

## test: the test suite (headless), on every core and then some (pytest-xdist: TEST_WORKERS)
test: $(STAMP)
	@$(PYC)
	$(PYTEST) -q -n $(TEST_WORKERS) --dist worksteal

## check: ruff, mypy and the tests not marked slow (no whole sessions, real processes, ROS or simulated studies)
check: lint
	@$(PYC)
	$(PYTEST) -q -n $(TEST_WORKERS) --dist worksteal -m "not slow"

## lint: ruff (style, imports) and mypy (strict on the whole package)
lint: $(STAMP)
	$(BIN)/ruff check opto_cli tests bench
	$(BIN)/ruff format --check opto_cli tests bench
	$(BIN)/mypy

## smoke: a whole simulated session, as CI runs it
smoke: $(STAMP)
	rm -rf .smoke-data
	$(BIN)/opto run --participant CI01 --simulated --seed 1 --data .smoke-data
	$(BIN)/opto sessions .smoke-data

## bench: speed figures (run on demand; not part of the tests)
bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

## docs: regenerate the analysis examples in docs/ (figures, analyze_example.txt) from a synthetic study
docs: $(STAMP)
	$(BIN)/python docs/make_docs.py

format: $(STAMP)
	$(BIN)/ruff format opto_cli tests bench
	$(BIN)/ruff check --fix opto_cli tests bench

clean:
	rm -rf $(VENV) .smoke-data .pytest_cache .mypy_cache .ruff_cache
