"""Environments: :func:`make_env`, :func:`list_envs` and the batched in-process env."""

from torchrl_flair.envs.batched import PROTOCOLS, BatchedSimEnv
from torchrl_flair.envs.registry import (
    EnvInfo,
    UnknownEnvError,
    env_info,
    list_envs,
    make_env,
    register_env,
)
from torchrl_flair.envs.sims import VectorSim

__all__ = [
    "PROTOCOLS",
    "BatchedSimEnv",
    "EnvInfo",
    "UnknownEnvError",
    "VectorSim",
    "env_info",
    "list_envs",
    "make_env",
    "register_env",
]
