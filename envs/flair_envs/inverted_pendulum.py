"""The authors' fixed-horizon Inverted Pendulum as a plain gymnasium env.

``rllab_implementation/inverse_rl/envs/invertedpendulum_env.py`` of the reference: gymnasium's
``inverted_pendulum.xml`` with frame skip 2, reward ``-|qpos[1]|`` (pole angle), no termination on
falling, 1000 steps. torchrl_flair's batched ``make_env("InvertedPendulum")`` steps the same
model on raw ``MjData`` (faster); this class is for users who want a gymnasium env, and is the
ground truth the batched version is tested against.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.inverted_pendulum_v5 import InvertedPendulumEnv

GYM_ID = "flair_envs/InvertedPendulumRef-v0"


class InvertedPendulumReferenceEnv(InvertedPendulumEnv):
    """gymnasium ``InvertedPendulum-v5`` with the reference reward and no termination."""

    def step(self, action: np.ndarray):
        self.do_simulation(action, self.frame_skip)
        obs = self._get_obs()
        reward = -abs(float(obs[1]))
        if self.render_mode == "human":
            self.render()
        return obs, reward, False, False, {"pole_angle": float(obs[1])}


def register_gymnasium() -> None:
    """Registers :data:`GYM_ID` with gymnasium (idempotent)."""
    if GYM_ID not in gym.registry:
        gym.register(
            GYM_ID,
            entry_point="flair_envs.inverted_pendulum:InvertedPendulumReferenceEnv",
            max_episode_steps=1000,
        )
