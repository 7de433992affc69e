# Two entry points (see README): `make train` (set up, then the main job) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# torch for stable-baselines3. 2.13.0 is a CPU build on the project's machines; any torch >= 2.1
# works elsewhere (`make test TORCH=torch`).
TORCH ?= torch==2.13.0
export MUJOCO_GL ?= egl

.PHONY: setup train dagger evaluate demo test wheel-check library bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH)"
	$(PY) -m pip install --quiet -e ".[train,zoo,minari,ray,test]"
	touch $@

setup: $(VENV)/.installed

# The main job: SAC with the default configuration (agents/sac.py), into a fresh folder under runs/.
train: setup
	$(PY) train.py

# DAgger with the expert as labeller on the shipped library's solved drops (the shipped policy's recipe).
dagger: setup
	$(PY) -m agents.dagger --out runs/dagger

# The landing report of the shipped policy against the expert and the baselines (README's table).
evaluate: setup
	$(PY) evaluate.py --json docs/report/report.json --plots docs/report

# The expert solves the paper's two drops, figures in docs/.
demo: setup
	$(PY) -m twinbody_gym.ocp --case 1 --plot docs/case1.png
	$(PY) -m twinbody_gym.ocp --case 2 --plot docs/case2.png

test: setup
	$(PY) -m ruff check .
	$(PY) -m pytest -q
	PY=$(PY) bash .ci/check_wheel.sh

# The wheel as users get it, installed into a fresh virtual environment (also part of `make test`).
wheel-check: setup
	PY=$(PY) bash .ci/check_wheel.sh

# Build (or extend, or resume) the plan library shipped with the package: all cores.
library: setup
	$(PY) -m twinbody_gym.library build --drops 3000

bench: setup
	$(PY) bench/env_speed.py
	$(PY) bench/expert_solve.py --json bench/results/expert_solve.json
	$(PY) bench/sac_speed.py --json bench/results/sac_speed.json

clean:
	rm -rf $(VENV) build *.egg-info
