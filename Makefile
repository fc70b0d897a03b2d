# Every target bootstraps .venv itself, so each works on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test test-quick demo bench lint install clean train train-hzd-residual evaluate docs results results-data

comma := ,
space := $(subst ,, )

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# torch is pinned first: the CPU wheel on this machine's disk when there is one, else
# from PyTorch's CPU index. A loose torch requirement (stable-baselines3 asks for one)
# would pull a multi-GB CUDA build from PyPI. The second torch line installs torch's own
# dependencies. constraints.txt pins what the shipped results need.
$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	@echo "installing into $(VENV) (a few minutes on a fresh clone)"
	$(BIN)/pip install -q --no-index --no-deps "torch==2.13.0" 2>/dev/null \
		|| $(BIN)/pip install -q --no-deps "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu
	$(BIN)/pip install -q -c constraints.txt "torch==2.13.0"
	$(BIN)/pip install -q -c constraints.txt -e ".[dev,rl,video,ray]"
	@echo "compiling the numba kernels (first run only, about 4-5 min on 2 cores; cached in __pycache__)"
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

# About 4 min after the install: a 100-step walk, then the paper's experiment at 15 kg
# with the robust controller and, as the contrast, the nominal one (which violates the
# contact constraints: its exit code 1 is the expected result, reported, not an error).
demo: $(STAMP)
	@echo "[1/4] walking 100 steps, hybrid model, no payload -> demo_out/walk"
	@MUJOCO_GL=egl $(BIN)/stepstone walk --steps 100 --payload 0 --physics hybrid --json demo_out/walk.json --plots demo_out/walk
	@echo "[2/4] the paper's experiment, robust controller, unknown 15 kg payload -> demo_out/figures"
	@MUJOCO_GL=egl $(BIN)/stepstone reproduce --controller robust --payload 15 --json demo_out/reproduce_robust_15kg.json --figures demo_out/figures
	@echo "[3/4] the contrast: the nominal controller, same 15 kg (expected to violate)"
	@MUJOCO_GL=egl $(BIN)/stepstone reproduce --controller nominal --payload 15 --json demo_out/reproduce_nominal_15kg.json --figures demo_out/figures \
		&& echo "unexpected: the nominal controller violated nothing" \
		|| echo "as expected: the nominal controller violates the constraints (exit code 1)"
	@echo "[4/4] the robust controller at 5 kg"
	@MUJOCO_GL=egl $(BIN)/stepstone reproduce --controller robust --payload 5 --json demo_out/reproduce_robust_5kg.json --figures demo_out/figures
	@echo "done: demo_out/"

bench: $(STAMP)
	$(BIN)/python -m benchmarks --json benchmarks/results.json

# The README's and docs/results.md's tables, from the JSON in docs/results/data/ (seconds).
results: $(STAMP)
	$(BIN)/python docs/results/build.py

# Rerun every command behind those tables, then rebuild them (hours on 2 cores).
results-data: $(STAMP)
	MUJOCO_GL=egl $(BIN)/python docs/results/build.py --run all

# The learned gait of the comparison: PPO residuals on the gait library, trained through
# the safety filter on random medium stones, one run per seed in runs/train/ (checkpoints,
# progress.csv/.log, eval.csv, TensorBoard); --resume continues an interrupted run (make
# train again). The shipped agents/data/ppo_residual_library.zip is the seed with the
# higher held-out success (README, "Learned gaits and evaluation").
TRAIN_SEEDS := 0 1
TRAIN_RUNS := $(foreach s,$(TRAIN_SEEDS),runs/train/ppo_residual_library_s$(s))
train: $(STAMP)
	for s in $(TRAIN_SEEDS); do \
		$(BIN)/stepstone train --algo ppo --mode residual --base library --filter on --steps 60000 --envs 1 --repeat 10 --scenario random --difficulty medium --n-stones 10 --seed $$s --checkpoint-every 10000 --eval-every 20000 --eval-episodes 10 --out runs/train/ppo_residual_library_s$$s --resume --quiet || exit 1; \
	done
	$(BIN)/stepstone train-curves $(TRAIN_RUNS) --out runs/train/curves.png --csv runs/train/curves.csv

# The earlier shipped residual on one gait (agents/data/ppo_residual.zip, spec "ppo").
train-hzd-residual: $(STAMP)
	$(BIN)/stepstone train --algo ppo --mode residual --base hzd --filter on --steps 60000 --seed 0 --envs 2 --repeat 10 --out runs/ppo_residual --resume --quiet
	$(BIN)/stepstone train-curves runs/ppo_residual --out runs/ppo_residual/curves.png
	cp runs/ppo_residual/ppo_residual.zip runs/ppo_residual/ppo_residual.json agents/data/

# Baselines against the learned gait on 200 seeded random medium episodes, payloads
# 0-15 kg (the README's table: runs/eval/medium_200.md), the learned residual's seeds
# aggregated by IQM; and the paper's stones.
EVAL_AGENTS := hzd,hzd-library,ppo-residual-library
EVAL_GROUP := learned=$(subst $(space),$(comma),$(foreach r,$(TRAIN_RUNS),ppo:$(r)/ppo_residual.zip))
evaluate: $(STAMP)
	$(BIN)/stepstone evaluate --agents $(EVAL_AGENTS) --policy-group $(EVAL_GROUP) --filter on,off --scenario random --difficulty medium --episodes 200 --payload-range 0:15 --seed 0 --workers 2 --json runs/eval/medium_200.json --csv runs/eval/medium_200.csv --markdown runs/eval/medium_200.md --plots runs/eval/medium_200_plots
	$(BIN)/stepstone evaluate --agents $(EVAL_AGENTS),hzd-nominal --filter on,off --scenario paper --episodes 10 --payload-range 0:15 --seed 0 --workers 2 --json runs/eval/paper.json --csv runs/eval/paper.csv --markdown runs/eval/paper.md --plots runs/eval/paper_plots

clean:
	rm -rf $(VENV) demo_out .pytest_cache
