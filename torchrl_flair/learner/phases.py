"""The replaceable pieces the learner composes: a trained :class:`Candidate` and the call
signatures of the search, AIRL and scoring functions (the seams tests and other back ends use).

The defaults (:meth:`FLAIR._search`, :meth:`FLAIR._train_airl`, :meth:`FLAIR.score_policy`) wrap
:func:`~torchrl_flair.mixture.optimize_mixture`, :class:`~torchrl_flair.training.AIRLTrainer`
and the search's own rollout + k-NN protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from tensordict import TensorDictBase
from torch import nn

from torchrl_flair.mixture.config import MixtureSearchConfig
from torchrl_flair.modules.policy_bank import PolicyBank
from torchrl_flair.modules.rewards import StateRewardNet
from torchrl_flair.training.config import AIRLConfig

__all__ = ["AIRLFn", "Candidate", "KLFn", "SearchFn", "SearchOutcome"]


@dataclass
class Candidate:
    """A candidate strategy trained on one demonstration (what an :class:`AIRLFn` returns).

    Attributes:
        policy: the prototype (``forward(obs) -> (loc, scale)``), of the bank's architecture.
        reward: its state reward ``R_m`` (raw states in; its input standardisation included).
        value: the discriminator's shaping net ``V_m`` (``None``: the MSRD phase starts a fresh
            one).
        episodes: training episodes spent.
        env_steps: training env steps spent.
        best: the kept evaluation's record (``AIRLResult.best``), if any.
    """

    policy: nn.Module
    reward: StateRewardNet
    value: nn.Module | None = None
    episodes: int = 0
    env_steps: int = 0
    best: dict[str, float] | None = field(default=None)


class SearchOutcome(Protocol):
    """What a :class:`SearchFn` returns (a :class:`~torchrl_flair.mixture.MixtureResult` is
    one): the best weights ``[M]``, their KL and the episodes and env steps spent."""

    weights: Any
    kl: float
    episodes: int
    env_steps: int


class SearchFn(Protocol):
    """``search_fn(demonstration, bank, config, *, history, callback, progress)``.

    ``config`` is the :class:`~torchrl_flair.mixture.MixtureSearchConfig` of this
    demonstration (ε, seed and, with the action fit, a
    :class:`~torchrl_flair.mixture.LikelihoodStrategy` already set); ``history`` a partial
    result to continue (or ``None``); ``callback`` is to be called with the partial result
    after every round.
    """

    def __call__(
        self,
        demonstration: TensorDictBase,
        bank: PolicyBank,
        config: MixtureSearchConfig,
        **kwargs: Any,
    ) -> SearchOutcome: ...


class AIRLFn(Protocol):
    """``airl_fn(demonstration, config, *, seed, checkpoint_path, progress) -> Candidate``."""

    def __call__(
        self, demonstration: TensorDictBase, config: AIRLConfig, **kwargs: Any
    ) -> Candidate: ...


class KLFn(Protocol):
    """``kl_fn(demonstration, policy, *, seed) -> float``: the candidate's KL, scored with the
    mixture search's protocol (``mix_repeats`` rollouts pooled)."""

    def __call__(
        self, demonstration: TensorDictBase, policy: nn.Module, **kwargs: Any
    ) -> float: ...
