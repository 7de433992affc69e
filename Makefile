# Two entry points (see README): `make train` (set up, then the main job) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# torch for stable-baselines3. 2.13.0 is a CPU build on the project's machines; any torch >= 2.1
# works elsewhere (`make test TORCH=torch`).
TORCH ?= torch==2.13.0
export MUJOCO_GL ?= egl

.PHONY: setup train test lint bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH)"
	$(PY) -m pip install --quiet -e ".[train,test]"
	touch $@

setup: $(VENV)/.installed

train: setup
	$(PY) train.py

test: setup
	$(PY) -m ruff check .
	$(PY) -m pytest -q

bench: setup
	$(PY) bench/env_speed.py

clean:
	rm -rf $(VENV) build *.egg-info
