# The README's two set-up commands: `make run` and `make test`.
# Both create .venv when missing and install what they need; every install
# uses constraints.txt (torch==2.13.0, the CPU build).

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP := $(BIN)/python -m pip
PIP_INSTALL := $(PIP) install --disable-pip-version-check -q -c constraints.txt
RUN_ARGS ?= run --action squeegee --backend sim

.PHONY: run test lint format bench system-deps system-deps-test clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP_INSTALL) -e .
	touch $@

$(VENV)/.installed-dev: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP_INSTALL) -e '.[dev]'
	touch $@ $(VENV)/.installed

system-deps:
	@bash .ci/system-deps

system-deps-test:
	@bash .ci/system-deps test

# The default simulated job: squeegee on its demo scene, recorded under runs/.
run: system-deps $(VENV)/.installed
	$(BIN)/executive $(RUN_ARGS)

lint: $(VENV)/.installed-dev
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(VENV)/.installed-dev
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

test: system-deps-test $(VENV)/.installed-dev lint
	$(BIN)/python -m pytest

bench: system-deps $(VENV)/.installed
	@for script in bench/probe_*.py; do \
		echo "== $$script"; \
		$(BIN)/python $$script || exit 1; \
	done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info
