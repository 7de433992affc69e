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
    # TwinBody-Goal-v0's flat observation (FlatGoalObservation) goes on with the rest of the goal:
    theta_R_target = slice(32, 34)  # target hinge angles (rad), zeros where free
    hinges_fixed = 34  # 1 if the target fixes the hinge angles
    goal = slice(22, 35)  # the whole goal vector (Goal)
    flat_goal_size = 35


class Goal:
    """Where each quantity sits in a goal vector (:mod:`twinbody_gym.goals`): the desired and the
    achieved goals of ``TwinBody-Goal-v0``. Its first ten entries are those of :class:`Obs` from
    ``Obs.R_target`` on."""

    R = slice(0, 9)  # L-body orientation, row-major (a face goal: the one with zero yaw)
    yaw_free = 9  # 1 for a face goal
    theta_R = slice(10, 12)  # hinge angles (rad); zeros where free
    hinges_fixed = 12  # 1 if the goal fixes the hinge angles
    size = 13
