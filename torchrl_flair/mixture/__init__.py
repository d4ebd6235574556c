"""The mixture search: explain a demonstration as a mixture of the prototypes FLAIR already has.

:func:`optimize_mixture` tries candidate weights in batched rounds and keeps the one whose
rollouts are closest (k-NN KL) to the demonstration; :class:`MixtureResult` is its outcome and
checkpoint; :class:`MixtureSearchConfig` holds its settings; strategies
(:class:`ReferenceStrategy`, :class:`GaussianProcessStrategy`, :class:`DirichletCEMStrategy`)
pick the candidates; :class:`BatchedMixtureRollout` is the
default, replaceable rollout factory; :class:`KLProcessPool` shares a round's KL estimates with
worker processes; :func:`fit_mixture_weights` fits the weights to the demonstration's actions
instead (no rollouts) and :func:`joint_mixture_fit` refines copies of the prototypes with them.
"""

from torchrl_flair.mixture.action_fit import ActionFit, action_sum_log_prob, fit_mixture_weights
from torchrl_flair.mixture.config import MixtureSearchConfig
from torchrl_flair.mixture.joint_fit import JointFit, JointFitConfig, joint_mixture_fit
from torchrl_flair.mixture.kl_pool import KLProcessPool
from torchrl_flair.mixture.result import RESULT_FORMAT, MixtureCandidate, MixtureResult
from torchrl_flair.mixture.search import BatchedMixtureRollout, MixtureRollout, optimize_mixture
from torchrl_flair.mixture.strategies import (
    STRATEGIES,
    DirichletCEMStrategy,
    GaussianProcessStrategy,
    LikelihoodStrategy,
    ReferenceStrategy,
    SearchStrategy,
    make_strategy,
    round_generator,
)

__all__ = [
    "RESULT_FORMAT",
    "STRATEGIES",
    "ActionFit",
    "BatchedMixtureRollout",
    "DirichletCEMStrategy",
    "GaussianProcessStrategy",
    "JointFit",
    "JointFitConfig",
    "KLProcessPool",
    "LikelihoodStrategy",
    "MixtureCandidate",
    "MixtureResult",
    "MixtureRollout",
    "MixtureSearchConfig",
    "ReferenceStrategy",
    "SearchStrategy",
    "action_sum_log_prob",
    "fit_mixture_weights",
    "joint_mixture_fit",
    "make_strategy",
    "optimize_mixture",
    "round_generator",
]
