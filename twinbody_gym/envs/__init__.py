"""Gymnasium environments of the package (one per file, as in Gymnasium's MuJoCo envs)."""

from twinbody_gym.envs.twinbody_goal_v0 import TwinBodyGoalEnv
from twinbody_gym.envs.twinbody_robust_v0 import TwinBodyRobustEnv
from twinbody_gym.envs.twinbody_v0 import TwinBodyEnv

__all__ = ["TwinBodyEnv", "TwinBodyGoalEnv", "TwinBodyRobustEnv"]
