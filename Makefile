# Two commands on a fresh machine: `make run` and `make test`.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test lint model clean

$(PY):
	python3.11 -m venv $(VENV) || python3 -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# Without ARGS: both laws (Jacobian, shipped ANN) on the default scenario, side by side.
run: $(STAMP)
	$(PY) run_all.py $(or $(ARGS),--compare)

test: $(STAMP)
	$(PY) -m ruff check src tests bench launch run_all.py
	$(PY) -m pytest -q $(PYTEST_ARGS)

# Regenerates the shipped ANN model from scratch (patterns, training, DAgger; ~5 min on 2 cores).
model: $(STAMP)
	$(VENV)/bin/annvs-train --regenerate models/ --workers 2

lint: $(STAMP)
	$(PY) -m ruff check src tests bench launch run_all.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
