"""Mixture weights from actions with the prototypes refined too: the *joint* action fit.

:func:`~torchrl_flair.mixture.fit_mixture_weights` evaluates the prototypes as they are on the
new demonstration's states. A mixture's states lie *between* its prototypes' own state
distributions (a mixture of a left- and a right-leaning balancer balances near the middle),
where each learned prototype extrapolates from data it never saw: on ``ip_stream`` the learned
means there are off by 0.1–0.25 against action noise of 0.3, and the action fit hands the error
to whichever weights explain it best (mixture-weight L1 up to 0.37 against the truth;
``benchmarks/RESULTS.md``, "Joint action fit").

:func:`joint_mixture_fit` fits the weights *and* a copy of the prototypes together by maximum
likelihood over every demonstration the learner has evidence from:

* each prototype's own demonstration (its **anchor**): ``log N(a; μ_m(s), σ_m²)``, which keeps
  every prototype what it was learned to be where it was learned;
* each earlier mixture demonstration with its own weights (initialised at the learner's row):
  the action rule's density :func:`~torchrl_flair.mixture.action_sum_log_prob`;
* the new demonstration, with weights from uniform.

The mixture demonstrations are what teaches the copies how the prototypes act between their own
state distributions, and sharing one set of copies across them is what removes the ambiguity a
single demonstration leaves (a prototype bent to fit one mixture must still fit the others).
It is an EM-like refinement of the reference's action rule, not part of the paper; the copies
are discarded (the learner's policies are never changed), only the new weights are returned,
and the KL search still decides from there with the real prototypes' rollouts.

Cost: ``steps`` Adam steps on minibatches of ``batch`` states per demonstration, over the M
anchors and at most ``max_mixtures`` earlier mixture demonstrations (the most recent), each
minibatch through all M prototypes: it grows with the number of strategies (about M² per step)
but not with the number of demonstrations seen. The log-likelihood it reports is under the
refined copies (not comparable with :func:`~torchrl_flair.mixture.fit_mixture_weights`'). For
the first mixture demonstration there are no earlier mixtures and only the anchors constrain
the copies; on ``ip_stream`` that case was still within L1 0.1 of the truth.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import torch
from tensordict import TensorDictBase
from torch import Tensor

from torchrl_flair.mixture.action_fit import _bank_on_demo, _demo_pairs, action_sum_log_prob
from torchrl_flair.modules.likelihood import _gaussian_log_prob

if TYPE_CHECKING:
    from torchrl_flair.modules import PolicyBank

__all__ = ["JointFit", "JointFitConfig", "joint_mixture_fit"]

_MASKED = -1e9  # logit of a strategy a mixture demonstration could not use (it came later)


@dataclass
class JointFitConfig:
    """Hyper-parameters of :func:`joint_mixture_fit`.

    Attributes:
        steps: Adam steps.
        lr: learning rate of the prototype copies' parameters.
        weight_lr: learning rate of the weight logits.
        anchor: weight of the anchors' log-likelihood against the mixtures' (1: equal).
        batch: states drawn per demonstration per step (``0``: all of them every step).
        max_mixtures: earlier mixture demonstrations used at most (the most recent ones).

    Examples:
        >>> from torchrl_flair.mixture import JointFitConfig
        >>> JointFitConfig(steps=10).steps
        10
        >>> JointFitConfig(batch=-1)
        Traceback (most recent call last):
        ...
        ValueError: JointFitConfig.batch must be an int >= 0, got -1
    """

    steps: int = 1500
    lr: float = 3e-4
    weight_lr: float = 0.05
    anchor: float = 1.0
    batch: int = 1024
    max_mixtures: int = 10

    def __post_init__(self) -> None:
        for name, minimum in (("steps", 1), ("batch", 0), ("max_mixtures", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(
                    f"JointFitConfig.{name} must be an int >= {minimum}, got {value!r}"
                )
        for name in ("lr", "weight_lr", "anchor"):
            value = getattr(self, name)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and value > 0):
                raise ValueError(
                    f"JointFitConfig.{name} must be a finite number > 0, got {value!r}"
                )

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready mapping."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> JointFitConfig:
        """Builds a config from a mapping; unknown keys raise a clear error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown JointFitConfig keys {unknown}; known: {sorted(known)}")
        return cls(**dict(data))


@dataclass
class JointFit:
    """What :func:`joint_mixture_fit` returns.

    Attributes:
        weights: ``[M]`` the new demonstration's weights (on the simplex).
        mixture_weights: the earlier mixture demonstrations' re-estimated weights, ``[M]``
            each (zero on the strategies they could not use), in the order given.
        log_likelihood: mean per-step log-likelihood of the new demonstration's actions at
            ``weights`` under the refined copies.
        uniform_log_likelihood: the same at the uniform mixture under the prototypes as given.
        steps: optimiser steps taken.
    """

    weights: Tensor
    mixture_weights: list[Tensor]
    log_likelihood: float
    uniform_log_likelihood: float
    steps: int


def _index(n: int, batch: int, generator: torch.Generator) -> Tensor | None:
    if batch == 0 or batch >= n:
        return None
    return torch.randint(n, (batch,), generator=generator)


def joint_mixture_fit(
    demonstration: TensorDictBase,
    bank: PolicyBank,
    anchors: Sequence[TensorDictBase],
    mixtures: Sequence[tuple[TensorDictBase, Tensor]] = (),
    *,
    config: JointFitConfig | None = None,
    seed: int = 0,
) -> JointFit:
    """Maximum-likelihood mixture weights with the prototypes refined on all the evidence.

    Args:
        demonstration: the new demonstration, TensorDict ``[R, T]`` with ``observation`` and
            ``action``.
        bank: the M prototypes (not modified: a copy is refined).
        anchors: prototype m's own demonstration at position m (``len(anchors) == M``).
        mixtures: earlier mixture demonstrations with their current weight rows ``[M_j]``
            (``M_j <= M``: the strategies there were when each arrived).

    Keyword Args:
        config: :class:`JointFitConfig` (default: its defaults).
        seed: seeds the minibatch draws (same inputs and seed, same result).

    Returns:
        :class:`JointFit`.

    Raises:
        TypeError / KeyError / ValueError: a demonstration without ``observation`` /
            ``action``, NaNs, an action size that differs from the bank's, a wrong number of
            anchors, a weight row longer than M or not on the simplex.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from flair_envs.experts import inverted_pendulum_styles
        >>> from torchrl_flair.data import DemonstrationSet
        >>> from torchrl_flair.envs import make_env
        >>> from torchrl_flair.mixture import JointFitConfig, joint_mixture_fit
        >>> from torchrl_flair.modules import MixturePolicy, MixtureWeightsPrimer, PolicyBank
        >>> left, right = (inverted_pendulum_styles(5)[i] for i in (2, 1))
        >>> bank = PolicyBank([left, right])
        >>> def record(w):  # 2 trajectories of the mixture w of the bank's prototypes
        ...     env = TransformedEnv(make_env("InvertedPendulum", num_envs=2, seed=0, horizon=300),
        ...                          MixtureWeightsPrimer(torch.tensor(w)))
        ...     policy = MixturePolicy(bank)
        ...     return DemonstrationSet.record(env, [policy], repeats=2, horizon=300)[0]
        >>> anchors = [record([1.0, 0.0]), record([0.0, 1.0])]  # each prototype's own
        >>> demo = record([0.3, 0.7])
        >>> fit = joint_mixture_fit(demo, bank, anchors, config=JointFitConfig(steps=300))
        >>> bool((fit.weights - torch.tensor([0.3, 0.7])).abs().sum() < 0.2)
        True
    """
    cfg = config if config is not None else JointFitConfig()
    if not isinstance(cfg, JointFitConfig):
        raise TypeError(f"config must be a JointFitConfig, got {type(cfg).__name__}")
    m = bank.num_prototypes
    if m == 0:
        raise ValueError("joint_mixture_fit needs a bank with at least one prototype")
    if len(anchors) != m:
        raise ValueError(f"joint_mixture_fit needs one anchor demonstration per prototype "
                         f"({m}), got {len(anchors)}")  # fmt: skip
    obs, act, _, _, start = _bank_on_demo(demonstration, bank)
    mixtures = list(mixtures)[len(mixtures) - cfg.max_mixtures :] if cfg.max_mixtures else []
    groups = [(o, a, torch.zeros(m)) for o, a in (_demo_pairs(d) for d, _ in mixtures)]
    anchor_pairs = [_demo_pairs(d) for d in anchors]
    for what, pairs in (("an anchor", anchor_pairs), ("an earlier mixture", groups)):
        for pair in pairs:
            if pair[1].shape[-1] != act.shape[-1]:
                raise ValueError(f"{what}'s actions have size {pair[1].shape[-1]}, the "
                                 f"prototypes' {act.shape[-1]}")  # fmt: skip
    for (_, row), (_, _, logits) in zip(mixtures, groups, strict=True):
        row = torch.as_tensor(row, dtype=torch.float32).reshape(-1)
        on_simplex = bool((row >= 0).all()) and math.isclose(float(row.sum()), 1.0, abs_tol=1e-3)
        if row.numel() > m or not on_simplex:
            raise ValueError(
                f"a mixture row must be <= {m} weights on the simplex, got {row.tolist()}"
            )
        logits[: row.numel()] = row.clamp(min=1e-3).log()
        logits[row.numel() :] = _MASKED
    groups.append((obs, act, torch.zeros(m)))
    if m == 1:
        return JointFit(torch.ones(1), [torch.ones(1) for _ in mixtures], start, start, 0)
    copy_bank = copy.deepcopy(bank)
    params = [p.requires_grad_(True) for p in copy_bank.parameters()]
    logits = [g[2].requires_grad_(True) for g in groups]
    optim = torch.optim.Adam(
        [{"params": params, "lr": cfg.lr}, {"params": logits, "lr": cfg.weight_lr}]
    )
    gen = torch.Generator().manual_seed(int(seed))
    for _ in range(cfg.steps):
        loss = torch.zeros(())
        for k, (o, a) in enumerate(anchor_pairs):
            idx = _index(o.shape[0], cfg.batch, gen)
            o_k, a_k = (o, a) if idx is None else (o[idx], a[idx])
            loc_k, scale_k = copy_bank(o_k)
            loss = loss - cfg.anchor * _gaussian_log_prob(a_k, loc_k[:, k], scale_k[:, k]).mean()
        for o, a, z in groups:
            idx = _index(o.shape[0], cfg.batch, gen)
            o_j, a_j = (o, a) if idx is None else (o[idx], a[idx])
            loc_j, scale_j = copy_bank(o_j)
            loss = loss - action_sum_log_prob(a_j, loc_j, scale_j, z.softmax(-1)).mean()
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
    with torch.no_grad():
        rows = [z.softmax(-1) for z in logits]
        rows = [r / r.sum() for r in rows]
        loc, scale = copy_bank(obs)
        final = float(action_sum_log_prob(act, loc, scale, rows[-1]).mean())
    return JointFit(rows[-1].detach(), [r.detach() for r in rows[:-1]], final, start, cfg.steps)
