"""Modules: reward nets, the AIRL discriminator, prototype policies, the policy bank,
MixturePolicy and likelihoods."""

from torchrl_flair.modules.discriminator import AIRLDiscriminator
from torchrl_flair.modules.likelihood import (
    LOG_PROB_FLOOR,
    REFERENCE_FIXED_SCALE,
    DemoLogLikelihood,
    mixture_log_likelihood,
    mixture_log_prob,
    moment_matched_log_likelihood,
    moment_matched_log_prob,
)
from torchrl_flair.modules.mixture_policy import (
    WEIGHTS_ATOL,
    MixturePolicy,
    MixtureWeightsPrimer,
    check_mixture_weights,
)
from torchrl_flair.modules.policy_bank import PolicyBank
from torchrl_flair.modules.prototypes import GaussianMLPPrototype
from torchrl_flair.modules.rewards import HeadBank, MultiStrategyReward, StateRewardNet

__all__ = [
    "LOG_PROB_FLOOR",
    "REFERENCE_FIXED_SCALE",
    "WEIGHTS_ATOL",
    "AIRLDiscriminator",
    "DemoLogLikelihood",
    "GaussianMLPPrototype",
    "HeadBank",
    "MixturePolicy",
    "MixtureWeightsPrimer",
    "MultiStrategyReward",
    "PolicyBank",
    "StateRewardNet",
    "check_mixture_weights",
    "mixture_log_likelihood",
    "mixture_log_prob",
    "moment_matched_log_likelihood",
    "moment_matched_log_prob",
]
