"""Mixture weights from a demonstration's *actions*: the maximum-likelihood fit of the action rule.

The mixture search (:func:`~torchrl_flair.mixture.optimize_mixture`) scores candidate weights by the
k-NN KL between the demonstration's states and rollouts — FLAIR's criterion, which needs env
episodes and, with several similar prototypes, leaves some weight directions nearly invisible
(``benchmarks/RESULTS.md``, "Identifiability"). A demonstration also holds the actions that were
taken. Under the reference's action rule (``docs/original_implementation.md`` §Mixture action) every
prototype samples ``a_m ~ N(μ_m(s), diag σ_m(s)²)`` independently and the mixture acts
``a = Σ_m w_m a_m``, so given the state the action is exactly Gaussian,

    a | s  ~  N( Σ_m w_m μ_m(s),  diag Σ_m w_m² σ_m(s)² ),

and the weights can be fitted by maximising this likelihood over the simplex — no rollouts at
all. :func:`action_sum_log_prob` is that density; :func:`fit_mixture_weights` maximises it
(Adam on softmax logits, from the uniform mixture, deterministic).

It is exact for demonstrations made by a mixture of the bank's prototypes with that rule (the
recovery checks); for other demonstrators it is a projection — the best action-space
explanation — and a cheap first candidate for the KL search (``strategy="likelihood"``), not a
replacement for the KL, which is what FLAIR's accept-or-train-a-new-prototype test uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDictBase
from torch import Tensor

from torchrl_flair.modules.likelihood import _gaussian_log_prob

if TYPE_CHECKING:
    from torchrl_flair.modules import PolicyBank

__all__ = ["ActionFit", "action_sum_log_prob", "fit_mixture_weights"]


def action_sum_log_prob(actions: Tensor, loc: Tensor, scale: Tensor, weights: Tensor) -> Tensor:
    """``log N(a; Σ_m w_m μ_m, diag Σ_m w_m² σ_m²)``, summed over action dims.

    Args:
        actions: ``[..., a]``.
        loc: prototype means ``[..., M, a]``.
        scale: prototype standard deviations ``[..., M, a]`` (> 0).
        weights: ``[..., M]`` (broadcast against the leading dims of ``actions``).

    Returns:
        ``[...]`` log densities.

    Examples:
        >>> import torch
        >>> from torchrl_flair.mixture import action_sum_log_prob
        >>> loc = torch.tensor([[[0.0], [2.0]]])       # 1 step, M = 2, a = 1
        >>> scale = torch.tensor([[[3.0], [4.0]]])
        >>> w = torch.tensor([0.5, 0.5])               # mean 1, variance 0.25 (9 + 16) = 2.5²
        >>> lp = action_sum_log_prob(torch.tensor([[1.0]]), loc, scale, w)
        >>> torch.allclose(lp, torch.distributions.Normal(1.0, 2.5).log_prob(torch.tensor(1.0)))
        True
    """
    w = weights.unsqueeze(-1)  # [..., M, 1]
    mean = (w * loc).sum(-2)
    std = (w.square() * scale.square()).sum(-2).sqrt()
    return _gaussian_log_prob(actions, mean, std)


@dataclass
class ActionFit:
    """What :func:`fit_mixture_weights` returns.

    Attributes:
        weights: ``[M]`` fitted weights (on the simplex).
        log_likelihood: mean per-step log-likelihood of the demo's actions at ``weights``.
        uniform_log_likelihood: the same at the uniform mixture (the fit's start), for scale.
        steps: optimiser steps taken.
    """

    weights: Tensor
    log_likelihood: float
    uniform_log_likelihood: float
    steps: int


def _demo_pairs(demonstration: TensorDictBase) -> tuple[Tensor, Tensor]:
    if not isinstance(demonstration, TensorDictBase):
        raise TypeError(
            "demonstration must be a TensorDict [R, T] with 'observation' and 'action', got "
            f"{type(demonstration).__name__} (for a DemonstrationSet, pass demos[i])"
        )
    for key in ("observation", "action"):
        if key not in demonstration.keys():
            raise KeyError(f"the demonstration has no {key!r} entry (the action fit needs both)")
    obs, act = demonstration.get("observation"), demonstration.get("action")
    if obs.shape[:-1] != act.shape[:-1] or obs.ndim < 2:
        raise ValueError(
            f"observation {tuple(obs.shape)} and action {tuple(act.shape)} must share their "
            "leading dims [..., n, ·]"
        )
    obs, act = obs.reshape(-1, obs.shape[-1]).float(), act.reshape(-1, act.shape[-1]).float()
    if not (bool(torch.isfinite(obs).all()) and bool(torch.isfinite(act).all())):
        raise ValueError("demonstration observations or actions contain NaN or inf")
    return obs, act


def _bank_on_demo(
    demonstration: TensorDictBase, bank: PolicyBank
) -> tuple[Tensor, Tensor, Tensor, Tensor, float]:
    """``(obs, act, loc, scale, uniform mean log-likelihood)``: the demonstration's checked
    pairs, the bank evaluated on its states (no grad) and the action rule's mean per-step
    log-likelihood at the uniform mixture (the fits' start)."""
    obs, act = _demo_pairs(demonstration)
    with torch.no_grad():
        loc, scale = bank(obs)
    if loc.shape[-1] != act.shape[-1]:
        raise ValueError(
            f"the demonstration's actions have size {act.shape[-1]} but the bank's prototypes "
            f"act in {loc.shape[-1]} dims"
        )
    m = loc.shape[-2]
    with torch.no_grad():
        start = float(action_sum_log_prob(act, loc, scale, torch.full((m,), 1.0 / m)).mean())
    return obs, act, loc, scale, start


def fit_mixture_weights(
    demonstration: TensorDictBase,
    bank: PolicyBank,
    *,
    steps: int = 1500,
    lr: float = 0.05,
) -> ActionFit:
    """Maximum-likelihood mixture weights for a demonstration's actions under the action rule.

    The prototypes are evaluated once on the demonstration's states; the weights
    ``softmax(z)`` start uniform (``z = 0``) and Adam maximises the mean of
    :func:`action_sum_log_prob` over all steps for ``steps`` iterations. Deterministic (no
    randomness). With ``M = 1`` the result is ``[1.0]`` without optimising.

    Args:
        demonstration: TensorDict ``[R, T]`` (or ``[T]``) with ``observation`` and ``action``.
        bank: a :class:`~torchrl_flair.modules.PolicyBank` (``bank(obs) -> (loc, scale)`` of
            shape ``[n, M, a]``).

    Keyword Args:
        steps: Adam iterations.
        lr: Adam learning rate on the logits.

    Returns:
        :class:`ActionFit`.

    Raises:
        TypeError / KeyError / ValueError: not a TensorDict, missing keys, mismatched shapes,
            NaN or inf, an action size that differs from the bank's, bad ``steps`` or ``lr``.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from flair_envs.experts import inverted_pendulum_styles
        >>> from torchrl_flair.data import DemonstrationSet
        >>> from torchrl_flair.envs import make_env
        >>> from torchrl_flair.mixture import fit_mixture_weights
        >>> from torchrl_flair.modules import MixturePolicy, MixtureWeightsPrimer, PolicyBank
        >>> left, right, wide_sway = (inverted_pendulum_styles(5)[i] for i in (2, 1, 4))
        >>> bank = PolicyBank([left, right, wide_sway])
        >>> w = torch.tensor([0.2, 0.5, 0.3])
        >>> env = TransformedEnv(make_env("InvertedPendulum", num_envs=2, seed=0, horizon=500),
        ...                      MixtureWeightsPrimer(w))
        >>> demo = DemonstrationSet.record(env, [MixturePolicy(bank)], repeats=2, horizon=500)[0]
        >>> fit = fit_mixture_weights(demo, bank)
        >>> bool((fit.weights - w).abs().sum() < 0.15)
        True
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an int >= 1, got {steps!r}")
    if not (isinstance(lr, (int, float)) and math.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be a finite number > 0, got {lr!r}")
    _, act, loc, scale, start = _bank_on_demo(demonstration, bank)
    m = loc.shape[-2]
    if m == 1:
        return ActionFit(torch.ones(1), start, start, 0)
    logits = torch.zeros(m, requires_grad=True)
    optim = torch.optim.Adam([logits], lr=lr)
    for _ in range(steps):
        loss = -action_sum_log_prob(act, loc, scale, logits.softmax(-1)).mean()
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
    with torch.no_grad():
        weights = logits.softmax(-1)
        weights = weights / weights.sum()
        final = float(action_sum_log_prob(act, loc, scale, weights).mean())
    return ActionFit(weights.detach(), final, start, steps)
