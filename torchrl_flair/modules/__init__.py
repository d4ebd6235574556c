"""Modules: prototype policies, the stacked policy bank, MixturePolicy and likelihoods."""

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

__all__ = [
    "LOG_PROB_FLOOR",
    "REFERENCE_FIXED_SCALE",
    "WEIGHTS_ATOL",
    "DemoLogLikelihood",
    "GaussianMLPPrototype",
    "MixturePolicy",
    "MixtureWeightsPrimer",
    "PolicyBank",
    "check_mixture_weights",
    "mixture_log_likelihood",
    "mixture_log_prob",
    "moment_matched_log_likelihood",
    "moment_matched_log_prob",
]
