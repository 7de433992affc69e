"""The observation layout of the envs by name, without MuJoCo: read by the env, the expert and the agents."""

from __future__ import annotations


class Obs:
    """Where each quantity sits in the observation vector (the observation table of :class:`twinbody_gym.envs.twinbody_v0.TwinBodyEnv`)."""

    R_L = slice(0, 9)  # L-body orientation, world from body, row-major
    omega_L = slice(9, 12)  # L-body angular velocity, L frame (rad/s)
    omega_R = slice(12, 15)  # R-body angular velocity, R frame (rad/s)
    theta_R = slice(15, 17)  # hinge angles (rad)
    theta_R_dot = slice(17, 19)  # hinge rates (rad/s)
    com_height = 19  # m
    com_speed = 20  # vertical speed of the CoM (m/s), negative falling
    time_to_landing = 21  # s, if the posture were frozen now
    R_target = slice(22, 31)  # a target L-body orientation, row-major
    yaw_free = 31  # 1 for a face target
    size = 32
