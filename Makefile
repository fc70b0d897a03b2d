# Every target bootstraps .venv itself, so each works on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test demo bench lint install clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install -q -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .

demo: $(STAMP)
	MUJOCO_GL=egl $(BIN)/stepstone walk --steps 100 --payload 0 --physics hybrid --json demo_out/walk.json --plots demo_out

bench: $(STAMP)
	$(BIN)/stepstone bench --json benchmarks/results.json

clean:
	rm -rf $(VENV) demo_out .pytest_cache
