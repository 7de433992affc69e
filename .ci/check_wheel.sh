#!/usr/bin/env bash
# What `pip install` gives: build the wheel, install it into a fresh virtual environment and, from
# outside the checkout, make TwinBody-Case1-v0 and land it with the expert; the random-drop expert
# plans from the shipped library. The wheel must hold `twinbody_gym` alone (no top-level `agents`).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$PY" -m pip wheel --quiet --no-deps --wheel-dir "$tmp/dist" . 2>&1 | grep -v "^WARNING: Location" || true
wheel=$(ls "$tmp"/dist/twinbody_gym-*.whl)
"$PY" - "$wheel" <<'EOF_PY'
import sys, zipfile
names = zipfile.ZipFile(sys.argv[1]).namelist()
tops = sorted({n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")})
assert tops == ["twinbody_gym"], f"the wheel installs {tops}, not twinbody_gym alone"
for env_id in ("TwinBody-v0", "TwinBody-Goal-v0"):
    assert f"twinbody_gym/data/plans_{env_id}.npz" in names, f"the plan library of {env_id} is not in the wheel"
print(f"wheel: {sys.argv[1].rsplit('/', 1)[-1]}, top-level packages {tops}, both plan libraries included")
EOF_PY
"$PY" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install --quiet "$wheel" 2>&1 | grep -v "^WARNING: Location" || true
cd "$tmp"  # away from the checkout: only the installed package can be imported
"$tmp/venv/bin/python" - <<'EOF_PY'
import importlib.util, warnings
import gymnasium as gym
import twinbody_gym
from twinbody_gym.expert import ExpertPolicy
from twinbody_gym.optimal_control import Weights

assert importlib.util.find_spec("agents") is None, "an `agents` package was installed"
assert "site-packages" in twinbody_gym.__file__, twinbody_gym.__file__
env = gym.make("TwinBody-Case1-v0")
expert = ExpertPolicy.for_env(env, weights=Weights.for_case(1))
obs, _ = env.reset(seed=0)
while True:
    obs, _, terminated, truncated, info = env.step(expert.predict(obs)[0])
    if terminated or truncated:
        break
assert info["is_success"], info
print(f"installed wheel: TwinBody-Case1-v0 landed by the expert ({info['orientation_error_deg']:.3f} deg off)")
warnings.simplefilter("error")  # the default library must fit TwinBody-v0: no "plans without" warning
expert = ExpertPolicy.for_env(gym.make("TwinBody-v0"))
assert expert.ocp.library is not None and len(expert.ocp.library) > 0
print(f"installed wheel: the expert of TwinBody-v0 uses the shipped library ({len(expert.ocp.library)} drops)")
expert = ExpertPolicy.for_env(gym.make("TwinBody-Goal-v0"))
assert expert.ocp.library is not None and expert.ocp.library.header["env_id"] == "TwinBody-Goal-v0"
print(f"installed wheel: the expert of TwinBody-Goal-v0 uses the goal library ({len(expert.ocp.library)} drops)")
from twinbody_gym.replanning import ReplanningExpert

robust = gym.make("TwinBody-Robust-v0")
expert = ReplanningExpert.for_env(robust)  # the shipped library serves the robust env's drops too
assert expert.ocp.library is not None and expert.motor_time_constant == robust.unwrapped.perturbations.motor_time_constant
print("installed wheel: the re-planning expert of TwinBody-Robust-v0 is built with the shipped library")
EOF_PY
