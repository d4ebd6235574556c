"""Scripted style experts: Markov Gaussian policies in torch ops, one family per task.

Every expert maps ``observation [..., d]`` to ``(loc [..., a], scale [..., a])`` (see
:class:`ScriptedExpert`); experts of one class with different styles stack and ``vmap``.
:func:`expert_actor` wraps one as a TorchRL actor for ``env.rollout`` and collectors.

Examples:
    >>> from flair_envs.experts import inverted_pendulum_styles, expert_actor
    >>> actors = [expert_actor(e) for e in inverted_pendulum_styles(3)]
    >>> len(actors)
    3
"""

from flair_envs.experts.actor import ScriptedExpert, expert_actor
from flair_envs.experts.cartpole import (
    CARTPOLE_STYLES,
    CartpoleSwingupExpert,
    cartpole_swingup_styles,
)
from flair_envs.experts.inverted_pendulum import (
    IP_GAINS,
    IP_STYLES,
    InvertedPendulumExpert,
    inverted_pendulum_styles,
)
from flair_envs.experts.lunar_lander import LL_STYLES, LunarLanderExpert, lunar_lander_styles

#: Style factories by :func:`torchrl_flair.envs.make_env` name.
STYLE_FACTORIES = {
    "InvertedPendulum": inverted_pendulum_styles,
    "LunarLanderContinuous": lunar_lander_styles,
    "dmc/cartpole-swingup": cartpole_swingup_styles,
}

__all__ = [
    "CARTPOLE_STYLES",
    "IP_GAINS",
    "IP_STYLES",
    "LL_STYLES",
    "STYLE_FACTORIES",
    "CartpoleSwingupExpert",
    "InvertedPendulumExpert",
    "LunarLanderExpert",
    "ScriptedExpert",
    "cartpole_swingup_styles",
    "expert_actor",
    "inverted_pendulum_styles",
    "lunar_lander_styles",
]
