"""Custom tasks and scripted experts for torchrl_flair (import name ``flair_envs``).

Importing this package registers its gymnasium ids (``flair_envs/InvertedPendulumRef-v0``) and
its torchrl_flair registry entries.
"""

from flair_envs import experts
from flair_envs.inverted_pendulum import InvertedPendulumReferenceEnv, register_gymnasium

register_gymnasium()

__all__ = ["InvertedPendulumReferenceEnv", "experts", "register_gymnasium"]
