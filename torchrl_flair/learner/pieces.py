"""The learner's default pieces: the mixture search, the AIRL candidate and its scoring.

:class:`~torchrl_flair.learner.FLAIR` calls them through ``search_fn``, ``airl_fn`` and ``kl_fn``
(:mod:`torchrl_flair.learner.phases`); these are the implementations it uses when none is given.
Each demonstration's pieces draw their seeds from :meth:`_Pieces._seed_for` with one stream
number per piece, so a piece's randomness does not depend on what ran before it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torch import nn

from torchrl_flair.learner.phases import Candidate
from torchrl_flair.mixture.joint_fit import JointFit
from torchrl_flair.mixture.strategies import (
    GaussianProcessStrategy,
    LikelihoodStrategy,
    make_strategy,
)
from torchrl_flair.modules.policy_bank import PolicyBank
from torchrl_flair.training.config import AIRLConfig

# seed streams of the per-demonstration pieces
STREAM_AIRL, STREAM_SEARCH, STREAM_SCORE, STREAM_MSRD, STREAM_EVAL, STREAM_FIT = 1, 2, 3, 4, 5, 6


class _Pieces:
    """Mixin of :class:`~torchrl_flair.learner.FLAIR`: seeds and the default pieces."""

    def _seed_for(self, index: int, stream: int) -> int:
        return (self.seed * 1_000_003 + index * 7_919 + stream * 104_729) % (2**31 - 1)

    def _search(self, demonstration, bank, config, *, history=None, callback=None, progress=True):
        from torchrl_flair.mixture.search import optimize_mixture

        return optimize_mixture(
            demonstration,
            bank,
            self.env_name,
            config,
            history=history,
            callback=callback,
            progress=progress,
        )

    def _train_airl(
        self,
        demonstration: TensorDictBase,
        config: AIRLConfig,
        *,
        seed: int,
        checkpoint_path: Path | None = None,
        progress: bool = True,
    ) -> Candidate:
        from torchrl_flair.training.airl import AIRLTrainer

        env = {"env_name": self.env_name} if self.env_source.registered else {"env": self.env_name}
        if checkpoint_path is not None and checkpoint_path.is_file():
            trainer = AIRLTrainer.load(
                checkpoint_path,
                demonstration,
                config,
                seed=seed,
                progress=progress,
                device=self.device,
                **env,
            )
        else:
            trainer = AIRLTrainer(
                demonstration,
                self.env_name,
                config,
                seed=seed,
                checkpoint_path=checkpoint_path,
                progress=progress,
                device=self.device,
            )
        result = trainer.train()
        return Candidate(
            policy=result.policy,
            reward=result.reward,
            value=trainer.discriminator.value,
            episodes=trainer.iteration * config.ppo.num_envs,
            env_steps=result.env_steps,
            best=result.best,
        )

    def _horizon(self, demonstration: TensorDictBase) -> int:
        cfg = self.config.search
        return int(cfg.horizon if cfg.horizon is not None else demonstration.batch_size[-1])

    def score_policy(
        self, demonstration: TensorDictBase, policy: nn.Module, *, seed: int = 0
    ) -> float:
        """The KL of ``policy`` to ``demonstration`` by the learner's candidate protocol.

        ``search.mix_repeats`` rollouts of T steps pooled, with the search's rollout and
        estimator (:class:`~torchrl_flair.mixture.BatchedMixtureRollout`,
        :func:`~torchrl_flair.divergence.demo_rollout_kl`, the search's k): the number the
        learner compares with the mixture's KL when it decides, so a policy trained outside the
        learner (a baseline, an AIRL run on the same demonstration) can be scored exactly as the
        learner's own candidates are.

        Args:
            demonstration: TensorDict ``[R, T]`` with ``observation``.
            policy: a prototype of the learner's bank class (``obs -> (loc, scale)``).

        Keyword Args:
            seed: seeds the rollouts (same seed, same KL). The learner scores the candidate of
                demonstration i with ``self._seed_for(i, STREAM_SCORE)``; pass that seed to
                reproduce its number exactly.

        Returns:
            The KL estimate (nats).
        """
        from torchrl_flair.divergence import demo_rollout_kl
        from torchrl_flair.mixture.search import BatchedMixtureRollout

        cfg = self.config.search
        bank = PolicyBank([policy])
        rollout = BatchedMixtureRollout(
            self.env_name,
            bank,
            horizon=self._horizon(demonstration),
            protocol=cfg.protocol,
            device=cfg.device,
        )
        try:
            states = rollout(torch.ones(cfg.mix_repeats, 1), seed=seed).cpu()
        finally:
            rollout.close()
        mask = demonstration.get(("collector", "mask"), None)
        kl = demo_rollout_kl(demonstration["observation"], states, k=cfg.k, mask=mask)
        return float(kl)

    def _search_config(
        self, demonstration: TensorDictBase, index: int, floor: float | None = None
    ) -> tuple:
        """This demonstration's search config (seed, early stop, strategy seeded by the action
        fit) and the action fit's record (or ``None``)."""
        cfg = self.config
        stop = cfg.epsilon
        if cfg.search_stop_floor is not None and floor is not None and floor > 0:
            stop = min(stop, cfg.search_stop_floor * floor)
        search = dataclasses.replace(
            cfg.search, epsilon=stop, seed=self._seed_for(index, STREAM_SEARCH)
        )
        fit = None
        if cfg.use_action_fit and self.num_strategies >= 2 and "action" in demonstration.keys():
            from torchrl_flair.mixture.action_fit import fit_mixture_weights

            if cfg.action_fit == "joint":
                fit = self._joint_fit(demonstration, index)
            else:
                fit = fit_mixture_weights(demonstration, self.policies, steps=cfg.action_fit_steps)
            then = search.strategy
            if isinstance(then, str) and then == LikelihoodStrategy.name:
                then = GaussianProcessStrategy()
            search = dataclasses.replace(
                search, strategy=LikelihoodStrategy(fit.weights, then=make_strategy(then))
            )
        return search, fit

    def _joint_fit(self, demonstration: TensorDictBase, index: int) -> JointFit:
        """:func:`~torchrl_flair.mixture.joint_mixture_fit` on every demonstration so far: each
        strategy's own demonstration as its anchor, the mixture ones with their rows."""
        from torchrl_flair.mixture.joint_fit import joint_mixture_fit

        own = set(self._strategy_demos)
        mixtures = [(d, self._rows[j]) for j, d in enumerate(self._demos) if j not in own
                    and "action" in d.keys()]  # fmt: skip
        return joint_mixture_fit(
            demonstration,
            self.policies,
            [self._demos[j] for j in self._strategy_demos],
            mixtures,
            config=self.config.joint_fit,
            seed=self._seed_for(index, STREAM_FIT),
        )
