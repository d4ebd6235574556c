"""Configuration of the AIRL trainer (plain dataclasses; hydra configs map onto them)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from torchrl_flair.training.generator import PPOConfig

__all__ = ["AIRLConfig"]


@dataclass
class AIRLConfig:
    """Hyper-parameters of :class:`~torchrl_flair.training.AIRLTrainer`.

    Reference values (``FLAIR_REFERENCE.md`` §2.2, §2.4) are noted; where we differ, the reason
    is in ``docs/concepts/airl_training.md``.

    Attributes:
        iterations: generator iterations (one batch of ``ppo.num_envs`` episodes each).
        train_horizon: episode length for training rollouts (``None``: the env's T). Shorter
            episodes give more starts per batch; evaluation always uses the demo's T with the
            reference protocol.
        disc_steps: discriminator minibatch steps per iteration (reference 10).
        disc_batch: expert and policy transitions per discriminator step, each (reference 32).
        disc_lr: Adam learning rate of reward and value nets (reference 1e-3).
        l2_strategy: output-L2 coefficient on the reward, summed over the batch (reference 0.01).
        gamma_d: discriminator discount γ_d (reference 1.0).
        terminal_next_value: how V(s') is taken at a path's last step (reference "zero_obs").
        reward_hidden: reward / value MLP widths (reference 2×32 ReLU).
        policy_hidden: policy MLP widths (reference 2×32 tanh).
        init_log_std: the policy's initial log std (garage: 0.0).
        fusion_capacity: transitions kept from past policy batches (FIFO).
        fusion_fraction: share of each policy minibatch drawn from past batches.
        eval_every: evaluate (KL to the demo, env return) every this many iterations.
        eval_episodes: rollouts per evaluation (reference 10).
        checkpoint_every: write a checkpoint every this many iterations (and at the end).
        normalize_reward_inputs: feed the reward and value nets the demo-standardised state
            ``clip((s − μ_demo) / σ_demo, ±10)`` instead of the raw state (the reference fed raw
            states). On IP the pole angle varies ~100× less than the cart terms, and raw inputs
            leave the reward nearly blind to it.
        keep_best: return the policy and reward of the evaluation with the lowest KL (AIRL's
            adversarial game does not converge monotonically; the demo is at hand, so model
            selection by the same KL FLAIR uses is free). ``False`` returns the last ones.
        select_by: the evaluation figure ``keep_best`` minimises. ``"kl"``: KL(demo ‖ policy)
            on raw states (the reference's metric, always reported). ``"kl_standardized"``: the
            same estimator on demo-standardised states ``(s − μ_demo) / σ_demo`` (also always
            reported, as ``kl_standardized``). Chebyshev k-NN on raw IP states is dominated by
            the velocity terms and barely sees a pole that is held steadier than the demo's;
            after standardisation every coordinate counts, so this choice keeps snapshots whose
            spread matches the demonstrator's.
        policy_ema: decay of an exponential moving average of the policy's parameters, updated
            after every generator update (``0``: off). When on, evaluations, ``keep_best`` and
            the returned policy use the averaged policy; PPO keeps training the live one. The
            adversarial game keeps the live policy wandering between evaluations; averaging
            its iterates (as for GAN generators, Yazıcı et al. 2019) keeps the centre of that
            wander. ``0.9`` averages over ~10 iterations.
        bc_coeff: weight of a behaviour-cloning term added to every PPO minibatch loss: the
            mean negative log-likelihood of ``bc_batch`` demonstration actions under the policy
            (``0``: off, pure AIRL as the reference). The demo's actions are at hand and tell
            the policy its gains and its action noise directly, which a state-only reward
            conveys only through the states (GAIL + BC, Jena et al. 2020).
        bc_batch: demonstration transitions per behaviour-cloning term.
        ppo: the generator's :class:`~torchrl_flair.training.PPOConfig`.
    """

    iterations: int = 100
    train_horizon: int | None = None
    disc_steps: int = 10
    disc_batch: int = 32
    disc_lr: float = 1e-3
    l2_strategy: float = 0.01
    gamma_d: float = 1.0
    terminal_next_value: str = "zero_obs"
    reward_hidden: tuple[int, ...] = (32, 32)
    policy_hidden: tuple[int, ...] = (32, 32)
    init_log_std: float = 0.0
    fusion_capacity: int = 100_000
    fusion_fraction: float = 0.5
    eval_every: int = 10
    eval_episodes: int = 3
    checkpoint_every: int = 10
    normalize_reward_inputs: bool = True
    keep_best: bool = True
    select_by: str = "kl"
    policy_ema: float = 0.0
    bc_coeff: float = 0.0
    bc_batch: int = 256
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        if isinstance(self.ppo, dict):
            self.ppo = PPOConfig(**self.ppo)
        for name in (
            "iterations",
            "disc_steps",
            "disc_batch",
            "fusion_capacity",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
            "bc_batch",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"AIRLConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.train_horizon is not None and int(self.train_horizon) < 1:
            raise ValueError(f"AIRLConfig.train_horizon must be >= 1, got {self.train_horizon}")
        if not 0.0 <= self.fusion_fraction < 1.0:
            raise ValueError(f"fusion_fraction must be in [0, 1), got {self.fusion_fraction}")
        if self.select_by not in ("kl", "kl_standardized"):
            raise ValueError(f"select_by must be 'kl' or 'kl_standardized', got {self.select_by!r}")
        if not (math.isfinite(self.bc_coeff) and self.bc_coeff >= 0):
            raise ValueError(f"bc_coeff must be finite and >= 0, got {self.bc_coeff}")
        if not 0.0 <= self.policy_ema < 1.0:
            raise ValueError(f"policy_ema must be in [0, 1), got {self.policy_ema}")
        if not self.disc_lr > 0:
            raise ValueError(f"disc_lr must be > 0, got {self.disc_lr}")
        self.reward_hidden = tuple(int(h) for h in self.reward_hidden)
        self.policy_hidden = tuple(int(h) for h in self.policy_hidden)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AIRLConfig:
        """Builds a config from a (hydra/JSON) mapping; unknown keys raise a clear error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown AIRLConfig keys {unknown}; known: {sorted(known)}")
        data = dict(data)
        if "ppo" in data and isinstance(data["ppo"], dict):
            ppo_known = {f.name for f in fields(PPOConfig)}
            bad = sorted(set(data["ppo"]) - ppo_known)
            if bad:
                raise ValueError(f"unknown PPOConfig keys {bad}; known: {sorted(ppo_known)}")
            data["ppo"] = PPOConfig(**data["ppo"])
        return cls(**data)
