"""twinbody_gym: landing-posture control of a falling twin-body device (a flip phone).

Importing the package registers the Gymnasium environments:

* ``TwinBody-v0``: random drops (0.5-1.8 m, any orientation), target: battery face down;
* ``TwinBody-Case1-v0`` and ``TwinBody-Case2-v0``: the paper's Table I cases;
* ``TwinBody-Goal-v0``: random drops, a desired posture drawn per episode (Dict observations);
* ``TwinBody-Robust-v0``: random drops as they happen (spin at release, sensor noise, motor lag,
  model errors: :mod:`twinbody_gym.perturbations`).
"""

from gymnasium.envs.registration import register

from twinbody_gym.ids import CASE_ENV_IDS, ENV_ID, ENV_IDS, GOAL_ENV_ID, ROBUST_ENV_ID
from twinbody_gym.params import TwinBodyParams

__version__ = "0.32.0"

_ENTRY_POINT = "twinbody_gym.envs.twinbody_v0:TwinBodyEnv"
# No TimeLimit at registration: the env truncates by itself after `max_flight_time` seconds (3 s),
# so the limit holds in time whatever the control frequency.
register(id=ENV_ID, entry_point=_ENTRY_POINT)
for _case, _id in CASE_ENV_IDS.items():
    register(id=_id, entry_point=_ENTRY_POINT, kwargs={"case": _case})
register(id=GOAL_ENV_ID, entry_point="twinbody_gym.envs.twinbody_goal_v0:TwinBodyGoalEnv")
register(id=ROBUST_ENV_ID, entry_point="twinbody_gym.envs.twinbody_robust_v0:TwinBodyRobustEnv")

__all__ = ["CASE_ENV_IDS", "ENV_ID", "ENV_IDS", "GOAL_ENV_ID", "ROBUST_ENV_ID", "TwinBodyParams", "__version__"]
