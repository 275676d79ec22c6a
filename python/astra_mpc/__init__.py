"""Astra-MPC for Python: the pick-and-place suites as Gymnasium environments.

Each ``step`` is one keypose decision: the Rust core plans it (QP inverse kinematics,
collision checking, RRT-Connect, jerk-limited trajectories) and executes it through the 1 kHz
Controller in the rapier3d simulation of a Franka Panda, exactly as ``astra run`` does.

>>> import gymnasium as gym
>>> import astra_mpc  # registers the environments
>>> env = gym.make("astra_mpc/PickPlace-seen_2_4-v0")
>>> obs, info = env.reset(seed=0)
>>> obs, reward, terminated, truncated, info = env.step(env.unwrapped.expert_action())
"""

from ._core import Core
from .env import AstraPickPlace, EVAL_SPLITS, register_envs

__all__ = ["AstraPickPlace", "Core", "EVAL_SPLITS", "register_envs"]

register_envs()
