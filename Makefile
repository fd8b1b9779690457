# Every target sets up .venv itself on first use: a fresh machine needs only Python 3.11.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
# No default participant: a real participant's folder is never written to unnoticed. A simulated
# or --pilot run without PARTICIPANT goes to the pilot id PILOT01 (and is marked a pilot).
PARTICIPANT ?= $(if $(or $(findstring --simulated,$(ARGS)),$(findstring --pilot,$(ARGS))),PILOT01,)
ARGS ?=

.PHONY: run test lint smoke bench docs format clean

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or: make PYTHON=python3 ...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,ray]'
	@touch $(STAMP)

## run: the whole study for $(PARTICIPANT) on the simulated Sawyer; the experimenter types the choices
run: $(STAMP)
	@test -n "$(PARTICIPANT)" || { echo "make run needs PARTICIPANT=P07 (the participant's id); a pilot: make run ARGS=\"--simulated --seed 1\" (PILOT01)"; exit 2; }
	$(BIN)/opto run --participant $(PARTICIPANT) $(ARGS)

## test: the test suite (headless), on every core (pytest-xdist)
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist worksteal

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
