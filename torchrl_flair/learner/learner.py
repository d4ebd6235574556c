"""FLAIR: Algorithm 1 of Chen et al. (CoRL 2022) over a stream of demonstrations.

For each new demonstration τ_i (``docs/concepts/learner.md``):

1. the first one trains a strategy with AIRL (there is nothing to mix);
2. later ones are first explained by a **mixture** of the strategies the learner has: with the
   action fit, the weights that best explain the demonstration's actions seed the search; the
   KL search (:func:`~torchrl_flair.mixture.optimize_mixture`) stops as soon as a mixture's KL
   is below ε;
3. if the best mixture's KL is at most ε, the demonstration is that mixture; otherwise an AIRL
   **candidate** strategy is trained on it and scored with the search's own protocol (the same
   number of pooled rollouts); it becomes a new strategy only if its KL is below the mixture's;
4. after a new strategy, once there are ``start_msrd`` strategies, **MSRD + BCD** fine-tune all
   policies, strategy rewards and the shared task reward on every demonstration seen so far.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
import warnings
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor

from torchrl_flair.data.validation import validate_demonstration
from torchrl_flair.envs.resolve import EnvSpec, resolve_env
from torchrl_flair.learner.config import FLAIRConfig
from torchrl_flair.learner.decision import PHASES, Decision
from torchrl_flair.learner.msrd_phase import _MSRDPhase
from torchrl_flair.learner.phases import AIRLFn, Candidate, KLFn, SearchFn
from torchrl_flair.learner.pieces import (
    STREAM_AIRL,
    STREAM_EVAL,
    STREAM_MSRD,
    STREAM_SCORE,
    _Pieces,
)
from torchrl_flair.learner.progress import _Progress
from torchrl_flair.learner.state import (
    CHECKPOINT_KIND,
    STATE_FORMAT,
    check_state,
    pack_demo,
    stream_differences,
    unpack_demo,
)
from torchrl_flair.modules.normalization import InputStandardizer
from torchrl_flair.modules.policy_bank import PolicyBank
from torchrl_flair.modules.prototypes import GaussianMLPPrototype
from torchrl_flair.modules.rewards import MultiStrategyReward
from torchrl_flair.training.airl import config_differences, demo_kl_floor, fingerprint
from torchrl_flair.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

__all__ = ["FLAIR"]

_LOG = logging.getLogger("torchrl_flair.flair")

#: file name of the learner's checkpoint inside ``run_dir``
CHECKPOINT_NAME = "checkpoint.pt"


class FLAIR(_Pieces, _Progress, _MSRDPhase):
    """The FLAIR learner: strategies, their rewards and a task reward from a demonstration stream.

    Args:
        env_name: a :func:`~torchrl_flair.envs.make_env` name, a TorchRL env (where one env
            is enough) or an env factory ``callable(num_envs=..., seed=..., horizon=...) ->
            EnvBase`` (:func:`~torchrl_flair.envs.resolve_env`); a run on an unregistered env is
            resumed with ``FLAIR.load(..., env=...)``.
        config: :class:`~torchrl_flair.learner.FLAIRConfig` (default ``FLAIRConfig()``).

    Keyword Args:
        seed: seeds every piece (each demonstration's search, AIRL and scoring get seeds derived
            from it and the demonstration's index, so the same stream gives the same run).
        run_dir: a folder for the checkpoint (``run_dir/checkpoint.pt``, written after every
            demonstration) and the AIRL candidate's own checkpoint (``run_dir/airl_<i>.pt``
            while it trains). A folder that already holds a checkpoint is refused: resume it
            with :meth:`load`.
        progress: show the pieces' progress bars.
        device: where the networks, buffers and losses live (envs step on the CPU).
        search_fn: replaces the mixture search (:class:`~torchrl_flair.learner.phases.SearchFn`).
        airl_fn: replaces the AIRL candidate training
            (:class:`~torchrl_flair.learner.phases.AIRLFn`).
        kl_fn: replaces the candidate's scoring (:class:`~torchrl_flair.learner.phases.KLFn`).

    Attributes:
        decisions: one :class:`~torchrl_flair.learner.Decision` per demonstration seen.
        policies: the :class:`~torchrl_flair.modules.PolicyBank` of the accepted strategies.
        rewards: the :class:`~torchrl_flair.modules.MultiStrategyReward` (task head + one head per
            strategy; it reads raw states). Before the first MSRD phase the task head is
            untrained (MSRD is what learns it) and the strategy heads are the AIRL rewards.

    Examples:
        >>> from torchrl_flair.datasets import load_dataset
        >>> from torchrl_flair.learner import FLAIR, FLAIRConfig
        >>> from torchrl_flair.mixture import MixtureSearchConfig
        >>> from torchrl_flair.training import AIRLConfig, PPOConfig
        >>> demos = [d[:, :30] for d in load_dataset("ip_stream")[:2]]
        >>> ppo = PPOConfig(num_envs=2, epochs=1, minibatch_size=60)
        >>> cfg = FLAIRConfig(
        ...     epsilon=1.0,
        ...     airl=AIRLConfig(iterations=1, eval_every=1, eval_episodes=2, ppo=ppo),
        ...     search=MixtureSearchConfig(max_episodes=3, mix_repeats=3, num_envs=3))
        >>> learner = FLAIR("InvertedPendulum", cfg, progress=False)
        >>> [learner.observe(d).kind for d in demos][0], len(learner.decisions)
        ('new_strategy', 2)
        >>> learner.mixture_weights.shape[0], len(learner.policies) >= 1
        (2, True)
    """

    def __init__(
        self,
        env_name: EnvSpec,
        config: FLAIRConfig | None = None,
        *,
        seed: int = 0,
        run_dir: str | os.PathLike | None = None,
        progress: bool = True,
        device: str | torch.device = "cpu",
        search_fn: SearchFn | None = None,
        airl_fn: AIRLFn | None = None,
        kl_fn: KLFn | None = None,
    ) -> None:
        if config is None:
            config = FLAIRConfig()
        if not isinstance(config, FLAIRConfig):
            raise TypeError(f"config must be a FLAIRConfig, got {type(config).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise TypeError(f"seed must be an int, got {seed!r}")
        self.config = config
        self.env_name = env_name
        self.env_source = resolve_env(env_name)
        self.device = torch.device(device)
        self.seed = int(seed)
        self.progress = bool(progress)
        self.run_dir = None if run_dir is None else Path(run_dir)
        if self.run_dir is not None and (self.run_dir / CHECKPOINT_NAME).exists():
            raise CheckpointError(
                f"{self.run_dir / CHECKPOINT_NAME} exists: resume it with "
                f"FLAIR.load({str(self.run_dir / CHECKPOINT_NAME)!r}, run_dir=...) or choose "
                "another run_dir (a new run never overwrites a checkpoint)"
            )
        self._search_fn = search_fn or self._search
        self._airl_fn = airl_fn or self._train_airl
        self._kl_fn = kl_fn or self.score_policy
        self.obs_dim, self.act_dim = self.env_source.dims()
        torch.manual_seed(self.seed)
        self.policies = PolicyBank(template=self._template()).requires_grad_(False)
        self.rewards = MultiStrategyReward(self.obs_dim, num_cells=config.msrd.reward_hidden)
        self.decisions: list[Decision] = []
        self._rows: list[Tensor] = []  # float32 weight row per demo (over M at the time)
        self._fingerprints: list[str] = []
        self._demos: list[TensorDictBase] = []
        self._strategy_demos: list[int] = []  # demo index of each strategy
        self._values: list[dict[str, Tensor] | None] = []  # AIRL value nets, per strategy
        self._msrd = None  # the MSRDTrainer, once the phase first ran
        self._msrd_synced = 0  # demonstrations already added to it
        self._progress: dict[str, Any] | None = None  # an interrupted demonstration's progress
        self._fingerprint = ""  # of the demonstration being observed

    # ------------------------------------------------------------------------------ views
    @property
    def num_strategies(self) -> int:
        """The number of accepted strategies M."""
        return len(self.policies)

    @property
    def num_demonstrations(self) -> int:
        """The number of demonstrations observed."""
        return len(self.decisions)

    @property
    def mixture_weights(self) -> Tensor:
        """``[N_demos, M]`` float32: one row per demonstration (a one-hot ``e_m`` for one that
        created strategy m), padded with zeros for the strategies created after it."""
        out = torch.zeros(len(self._rows), self.num_strategies)
        for j, row in enumerate(self._rows):
            out[j, : row.numel()] = row
        return out

    @property
    def fingerprints(self) -> list[str]:
        """SHA-256 (:func:`~torchrl_flair.training.fingerprint`) of every observed demonstration."""
        return list(self._fingerprints)

    def task_reward(self, observation: Tensor) -> Tensor:
        """``R_task(s)`` for raw states ``[..., d]`` → ``[..., 1]`` (no gradient)."""
        with torch.no_grad():
            return self.rewards.task_reward(observation)

    def strategy_reward(self, m: int):
        """``R_m``: a callable raw states ``[..., d]`` → ``[..., 1]`` (no gradient)."""
        if isinstance(m, bool) or not isinstance(m, int) or not 0 <= m < self.num_strategies:
            raise IndexError(f"strategy {m!r} out of range: the learner has "
                             f"{self.num_strategies} strategies")  # fmt: skip

        def reward(observation: Tensor) -> Tensor:
            with torch.no_grad():
                return self.rewards.strategy_rewards(observation, m)

        return reward

    def __repr__(self) -> str:
        kinds = "".join("N" if d.kind == "new_strategy" else "m" for d in self.decisions)
        return (
            f"FLAIR(env={self.env_name!r}, demonstrations={self.num_demonstrations}, "
            f"strategies={self.num_strategies}, decisions={kinds!r})"
        )

    # ------------------------------------------------------------------------------ pieces
    def _template(self) -> GaussianMLPPrototype:
        cfg = self.config.airl
        return GaussianMLPPrototype(
            self.obs_dim, self.act_dim, hidden=cfg.policy_hidden, init_log_std=cfg.init_log_std
        )

    # ------------------------------------------------------------------------------ the loop
    def _check_demo(self, demonstration: TensorDictBase, index: int) -> TensorDictBase:
        validate_demonstration(
            demonstration,
            source=f"FLAIR demonstration {index}",
            obs_dim=self.obs_dim,
            action_dim=self.act_dim,
        )
        if demonstration.batch_size[-1] == 1:
            warnings.warn(
                f"FLAIR demonstration {index} has one step per trajectory: its only states are "
                "initial states, which no action changes, so the state-only AIRL reward and the "
                "state KLs of the decisions cannot see the policy. Give the env an outcome step "
                "(as torchrl_flair.studies.wam_user_study does for the stroke env).",
                UserWarning,
                stacklevel=3,
            )
        return demonstration.clone()

    def observe(self, demonstration: TensorDictBase) -> Decision:
        """Runs Algorithm 1 on the next demonstration of the stream and returns the decision.

        Args:
            demonstration: TensorDict ``[R, T]`` (see :mod:`torchrl_flair.data`).

        Returns:
            The :class:`~torchrl_flair.learner.Decision` (also appended to :attr:`decisions`).
            With ``run_dir`` the whole learner is checkpointed before this returns.

        Raises:
            DemonstrationFormatError: a demonstration of the wrong format or dims.
        """
        cfg = self.config
        index = self.num_demonstrations
        demo = self._check_demo(demonstration, index)
        self._fingerprint = fingerprint(demo)
        self._check_progress(index)
        start = time.perf_counter()
        episodes = dict.fromkeys(PHASES, 0)
        steps = dict.fromkeys(PHASES, 0)
        metrics: dict[str, Any] = {}
        # the floor holds one trajectory out: it needs R >= 2 and >= k states in that one
        held_out = demo.batch_size[0] > 1 and demo.batch_size[-1] >= cfg.search.k
        floor = demo_kl_floor(demo) if held_out else None
        mixture_kl: float | None = None
        weights: Tensor | None = None
        if self.num_strategies > 0:
            mixture_kl, weights, episodes["search"], steps["search"] = self._mixture_phase(
                demo, index, metrics, floor
            )
            torch.manual_seed(self._seed_for(index, STREAM_AIRL))  # independent of the search
        meets = mixture_kl is not None and mixture_kl <= cfg.epsilon
        candidate, new_kl = None, None
        if mixture_kl is None or not meets or cfg.train_candidate == "always":
            candidate = self._airl_fn(
                demo,
                dataclasses.replace(cfg.airl, checkpoint_every=cfg.checkpoint_every),
                seed=self._seed_for(index, STREAM_AIRL),
                checkpoint_path=self._airl_checkpoint(index),
                progress=self.progress,
            )
            new_kl = float(self._kl_fn(demo, candidate.policy,
                                       seed=self._seed_for(index, STREAM_SCORE)))  # fmt: skip
            episodes["airl"] = int(candidate.episodes) + cfg.search.mix_repeats
            steps["airl"] = int(candidate.env_steps) + cfg.search.mix_repeats * self._horizon(demo)
        accept = mixture_kl is None or (not meets and _less(new_kl, mixture_kl))
        if accept:
            m = self._add_strategy(demo, index, candidate)
            row = torch.zeros(self.num_strategies)
            row[m] = 1.0
        else:
            m, row = None, weights
        self._record_demo(demo, row)
        if self._msrd_due(accept):
            torch.manual_seed(self._seed_for(index, STREAM_MSRD))  # what came before is irrelevant
            episodes["msrd"], steps["msrd"] = self._run_msrd()
        if cfg.eval_episodes > 0:
            metrics.update(self._evaluate(demo, index))
        decision = Decision(
            index=index,
            kind="new_strategy" if accept else "mixture",
            strategy=m,
            weights=row.tolist(),
            mixture_kl=mixture_kl,
            new_strategy_kl=new_kl,
            epsilon=cfg.epsilon,
            kl_floor=floor,
            episodes=episodes,
            env_steps=steps,
            seconds=time.perf_counter() - start,
            metrics=metrics,
        )
        self.decisions.append(decision)
        _LOG.info(
            "demonstration %d: %s (mixture KL %s, new-strategy KL %s, ε %.3g, floor %s), "
            "M = %d, %d episodes, %.1f s",
            index, decision.kind if m is None else f"new strategy {m}", _fmt(mixture_kl),
            _fmt(new_kl), cfg.epsilon, _fmt(floor), self.num_strategies,
            decision.total_episodes, decision.seconds,
        )  # fmt: skip
        if self.run_dir is not None:
            self.save(self.run_dir / CHECKPOINT_NAME)
            self._remove_airl_checkpoint(index)
            self._clear_progress()
        return decision

    def _mixture_phase(
        self, demo: TensorDictBase, index: int, metrics: dict[str, Any], floor: float | None
    ) -> tuple[float, Tensor, int, int]:
        """Action fit and KL search (continued from ``run_dir/progress.pt`` when a run stopped
        during it); returns ``(KL, weights [M], episodes, env steps)``."""
        search_cfg, fit = self._search_config(demo, index, floor)
        if fit is not None:
            metrics["action_fit_weights"] = [float(w) for w in fit.weights]
            metrics["action_fit_log_likelihood"] = fit.log_likelihood
        saved = self._progress or {}
        if "search_done" in saved:
            done = saved["search_done"]
            weights = torch.tensor(done["weights"], dtype=torch.float32)
            return float(done["kl"]), weights, int(done["episodes"]), int(done["env_steps"])
        kwargs: dict[str, Any] = {"progress": self.progress}
        if self.run_dir is not None:
            kwargs["callback"] = self._search_callback(index)
            if saved.get("search") is not None:
                kwargs["history"] = saved["search"]
        result = self._search_fn(demo, self.policies, search_cfg, **kwargs)
        weights = torch.as_tensor(result.weights, dtype=torch.float32).reshape(-1)
        if weights.numel() != self.num_strategies:
            raise RuntimeError(
                f"the mixture search returned {weights.numel()} weights for "
                f"{self.num_strategies} strategies"
            )
        weights = weights / weights.sum()
        out = (float(result.kl), weights, int(result.episodes), int(result.env_steps))
        if self.run_dir is not None:
            done = {"kl": out[0], "weights": weights.tolist(), "episodes": out[2],
                    "env_steps": out[3]}  # fmt: skip
            self._write_progress(index, search_done=done)
        return out

    def run(self, demonstrations: Any) -> list[Decision]:
        """Observes a whole stream, skipping the demonstrations already observed (a resumed
        run); the skipped ones must be the very demonstrations the run observed.

        Args:
            demonstrations: an iterable of TensorDicts ``[R, T]`` (e.g. a
                :class:`~torchrl_flair.data.DemonstrationSet`), in stream order.

        Returns:
            The decisions of the demonstrations observed by this call.

        Raises:
            CheckpointError: the stream's first demonstrations differ from the observed ones.
        """
        demos = list(demonstrations)
        self.check_stream(demos[: self.num_demonstrations])
        return [self.observe(d) for d in demos[self.num_demonstrations :]]

    def check_stream(self, demonstrations: Any) -> None:
        """Raises :class:`CheckpointError` naming every demonstration that differs from the one
        observed at its position (``demonstrations`` is a prefix of the stream)."""
        given = [fingerprint(d) for d in demonstrations]
        problems = stream_differences(self._fingerprints[: len(given)], given)
        if problems:
            raise CheckpointError("refusing to continue this run: " + "; ".join(problems))

    # ------------------------------------------------------------------------------ steps
    def _add_strategy(self, demo: TensorDictBase, index: int, candidate: Candidate) -> int:
        m = self.policies.add(candidate.policy)
        norm = InputStandardizer(self.obs_dim)
        norm.load_state_dict(candidate.reward.input_norm.state_dict())
        if self.rewards.add_strategy(norm) != m:  # pragma: no cover - kept in step
            raise RuntimeError("the reward heads and the policy bank are out of step")
        self.rewards.set_strategy(m, candidate.reward)
        if m == 0 and self.config.msrd.normalize_reward_inputs:  # as MSRDTrainer does
            self.rewards.task_norm.fit(demo["observation"], clip=10.0)
        value = candidate.value
        self._values.append(
            None
            if value is None
            else {k: v.detach().clone() for k, v in value.state_dict().items()}
        )
        self._strategy_demos.append(index)
        return m

    def _record_demo(self, demo: TensorDictBase, row: Tensor) -> None:
        self._rows.append(row.detach().to(torch.float32).clone())
        self._fingerprints.append(fingerprint(demo))
        self._demos.append(demo)

    def _evaluate(self, demo: TensorDictBase, index: int) -> dict[str, float]:
        """The per-demonstration metrics of the learner after its decision (the last row)."""
        from torchrl_flair.metrics import evaluate

        table = evaluate(
            self.policies,
            self.mixture_weights[-1:],
            [demo],
            self.env_name,
            episodes=self.config.eval_episodes,
            seed=self._seed_for(index, STREAM_EVAL),
            pooled_kl=True,
        )
        return {
            "return": float(table["return"][0]),
            "kl": float(table["kl"][0]),
            "kl_pooled": float(table["kl_pooled"][0]),
            "log_likelihood": float(table["log_likelihood"][0]),
        }

    # ------------------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """The whole learner as plain data (see :mod:`torchrl_flair.learner.state`)."""
        return {
            "format": STATE_FORMAT,
            # a registry name, or None and the description of a factory / instance (load: env=)
            "env_name": self.env_name if self.env_source.registered else None,
            "env": self.env_source.describe(),
            "seed": self.seed,
            "config": self.config.to_dict(),
            "decisions": [d.to_dict() for d in self.decisions],
            "rows": [r.clone() for r in self._rows],
            "fingerprints": list(self._fingerprints),
            "demos": [pack_demo(d) for d in self._demos],
            "strategy_demos": list(self._strategy_demos),
            "bank": self.policies.state_dict() if self.num_strategies else None,
            "rewards": self.rewards.state_dict(),
            "values": list(self._values),
            "msrd": None if self._msrd is None else self._msrd.state_dict(),
            "msrd_synced": self._msrd_synced,
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores :meth:`state_dict` into a fresh learner of the same env and config."""
        if self.num_demonstrations:
            raise RuntimeError("load_state_dict needs a fresh learner (no demonstration seen)")
        state = check_state(state, "state")
        self.decisions = [Decision.from_dict(d) for d in state["decisions"]]
        self._rows = [torch.as_tensor(r, dtype=torch.float32).clone() for r in state["rows"]]
        self._fingerprints = list(state["fingerprints"])
        self._demos = [unpack_demo(d) for d in state["demos"]]
        self._strategy_demos = [int(j) for j in state["strategy_demos"]]
        if state["bank"] is not None:
            bank = PolicyBank.from_state_dict(self._template(), state["bank"])
            self.policies = bank.requires_grad_(False)
        self.rewards.load_state_dict(state["rewards"])
        self._values = list(state["values"])
        self._msrd = None
        if state["msrd"] is not None:
            self._msrd = self._new_msrd_trainer()
            self._msrd.load_state_dict(state["msrd"])
        self._msrd_synced = int(state["msrd_synced"])
        if len(self._strategy_demos) != self.num_strategies:
            raise CheckpointError(
                f"learner state: {self.num_strategies} policies but "
                f"{len(self._strategy_demos)} strategy demonstrations"
            )
        torch.set_rng_state(state["torch_rng"])  # last: the MSRD trainer restores its own

    def save(self, path: str | os.PathLike) -> Path:
        """Writes the whole learner atomically (the previous file becomes ``<path>.prev``)."""
        return save_checkpoint(self.state_dict(), path, kind=CHECKPOINT_KIND)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        config: FLAIRConfig | None = None,
        *,
        demonstrations: Any = None,
        env_name: str | None = None,
        env: EnvSpec | None = None,
        seed: int | None = None,
        **kwargs: Any,
    ) -> FLAIR:
        """Rebuilds a learner from a checkpoint; observing the rest of the stream continues the
        run exactly as if it had not stopped.

        Args:
            path: the checkpoint (e.g. ``run_dir/checkpoint.pt``).
            config: the config of this call (``None``: the stored one); any difference from the
                stored config is refused with the fields named.

        Keyword Args:
            demonstrations: the stream (or its first part); checked against the stored
                fingerprints (:meth:`check_stream`).
            env_name: checked against the stored env when given.
            env: the env to resume on: required when the run was made on an env factory or
                instance (the checkpoint holds only its description).
            seed: checked against the stored seed when given.
            **kwargs: ``run_dir``, ``progress``, ``device``, ``search_fn``, ``airl_fn``,
                ``kl_fn``.

        Raises:
            CheckpointError: a missing, corrupt or foreign file, or a mismatch of config, env,
                seed or demonstrations (every difference is named).
        """
        state = check_state(load_checkpoint(path, kind=CHECKPOINT_KIND), path)
        stored = FLAIRConfig.from_dict(state["config"])
        problems = []
        stored_env = state.get("env") or {"registered": True, "name": state["env_name"]}
        if env is None and not stored_env["registered"]:
            raise CheckpointError(
                f"{path}: this run was made on an unregistered env "
                f"({stored_env.get('description')}); pass it again: FLAIR.load(..., env=...)"
            )
        if env_name is not None and env_name != state["env_name"]:
            problems.append(f"env: stored {state['env_name']!r}, given {env_name!r}")
        if seed is not None and int(seed) != int(state["seed"]):
            problems.append(f"seed: stored {state['seed']}, given {seed}")
        if config is not None:
            diffs = config_differences(stored.to_dict(), config.to_dict())
            problems += [f"config {n}: stored {a!r}, given {b!r}" for n, a, b in diffs]
        if demonstrations is not None:
            demos = list(demonstrations)[: len(state["fingerprints"])]
            given = [fingerprint(d) for d in demos]
            problems += stream_differences(state["fingerprints"][: len(given)], given)
        if problems:
            raise CheckpointError(f"{path}: refusing to resume: " + "; ".join(problems))
        run_dir = kwargs.pop("run_dir", None)
        spec = env if env is not None else state["env_name"]
        learner = cls(spec, stored, seed=int(state["seed"]), **kwargs)
        learner.load_state_dict(state)
        learner.run_dir = None if run_dir is None else Path(run_dir)
        learner._load_progress()
        return learner

    def close(self) -> None:
        """Shuts the MSRD trainer's envs down."""
        if self._msrd is not None:
            self._msrd.close()


def _less(a: float | None, b: float | None) -> bool:
    """``a < b`` for KLs: a NaN ``a`` never wins, a NaN ``b`` counts as ``inf``."""
    if a is None or b is None or math.isnan(a):
        return False
    return math.isnan(b) or a < b


def _fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:.4g}"
