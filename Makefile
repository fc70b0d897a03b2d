# Every target bootstraps .venv itself, so each works on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test demo bench lint install clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# torch is pinned first: that CPU wheel is on this machine's disk, while a loose torch
# requirement (stable-baselines3 asks for one) would pull a multi-GB CUDA build.
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install -q "torch==2.13.0"
	$(BIN)/pip install -q -e ".[dev,rl,video,ray]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .

demo: $(STAMP)
	MUJOCO_GL=egl $(BIN)/stepstone walk --steps 100 --payload 0 --physics hybrid --json demo_out/walk.json --plots demo_out/walk
	# The paper's experiment, robust vs nominal: `reproduce` exits 1 when a run violates a
	# constraint (the nominal controller does, by design), which must not stop the demo.
	-MUJOCO_GL=egl $(BIN)/stepstone reproduce --controller robust --payload 15 --json demo_out/reproduce_robust_15kg.json --figures demo_out/figures
	-MUJOCO_GL=egl $(BIN)/stepstone reproduce --controller nominal --payload 15 --json demo_out/reproduce_nominal_15kg.json --figures demo_out/figures
	-MUJOCO_GL=egl $(BIN)/stepstone reproduce --controller robust --payload 5 --json demo_out/reproduce_robust_5kg.json --figures demo_out/figures

bench: $(STAMP)
	$(BIN)/stepstone bench --json benchmarks/results.json

clean:
	rm -rf $(VENV) demo_out .pytest_cache
