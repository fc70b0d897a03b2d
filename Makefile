# Every target bootstraps .venv itself, so each works on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test test-quick demo bench lint install clean train evaluate docs

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# torch is pinned first, from PyTorch's CPU index where this machine's local CPU wheel is
# missing: a loose torch requirement (stable-baselines3 asks for one) would pull a
# multi-GB CUDA build from PyPI. constraints.txt pins what the shipped results need.
$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	$(BIN)/pip install -q -c constraints.txt "torch==2.13.0" \
		--extra-index-url https://download.pytorch.org/whl/cpu --timeout 10 --retries 1
	$(BIN)/pip install -q -c constraints.txt -e ".[dev,rl,video,ray]"
	@echo "compiling kernels (first run only, cached in __pycache__)"
	$(BIN)/python -m benchmarks.warm
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q

# The suite without the tests marked slow (gait optimization, long campaigns).
test-quick: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python -m pytest -q -m "not slow"

# The documentation site (build/site), warnings as errors; the tutorial is executed.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 MUJOCO_GL=egl $(BIN)/mkdocs build --strict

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
	$(BIN)/python -m benchmarks --json benchmarks/results.json

# The shipped residual policy (agents/data/ppo_residual.zip) comes from this target. The run
# lives in runs/ppo_residual (checkpoints, progress.csv/.log, eval.csv, TensorBoard);
# --resume continues it after an interruption (make train again).
train: $(STAMP)
	$(BIN)/stepstone train --algo ppo --mode residual --base hzd --filter on --steps 60000 --seed 0 --envs 2 --repeat 10 --out runs/ppo_residual --resume --quiet
	$(BIN)/stepstone train-curves runs/ppo_residual --out runs/ppo_residual/curves.png
	cp runs/ppo_residual/ppo_residual.zip runs/ppo_residual/ppo_residual.json agents/data/

# Baselines (one gait, the gait library, nominal) vs the learned residual on either base,
# on 100 seeded random episodes and on the paper's stones: the README's table is
# runs/eval_random.md (the report: success by payload band with Wilson intervals, ...).
EVAL_AGENTS := hzd,hzd-library,hzd-nominal,ppo,ppo-residual-library
evaluate: $(STAMP)
	$(BIN)/stepstone evaluate --agents $(EVAL_AGENTS) --filter on,off --scenario random --episodes 100 --payload-range 0:15 --seed 0 --workers 2 --json runs/eval_random.json --csv runs/eval_random.csv --markdown runs/eval_random.md --plots runs/eval_random_plots
	$(BIN)/stepstone evaluate --agents $(EVAL_AGENTS) --filter on,off --scenario paper --episodes 10 --payload-range 0:15 --seed 0 --workers 2 --json runs/eval_paper.json --csv runs/eval_paper.csv --markdown runs/eval_paper.md --plots runs/eval_paper_plots

clean:
	rm -rf $(VENV) demo_out .pytest_cache
