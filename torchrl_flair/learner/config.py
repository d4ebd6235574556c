"""Configuration of the FLAIR learner (a plain dataclass; hydra configs map onto it)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any

from torchrl_flair.mixture.config import MixtureSearchConfig
from torchrl_flair.mixture.joint_fit import JointFitConfig
from torchrl_flair.training.config import AIRLConfig, MSRDConfig

__all__ = ["ACTION_FITS", "MSRD_AFTER", "TRAIN_CANDIDATE", "FLAIRConfig"]

#: How the action fit explains a demonstration: the weights alone, or weights and prototypes.
ACTION_FITS = ("weights", "joint")

#: When the AIRL candidate is trained: only when the best mixture misses ε, or always.
TRAIN_CANDIDATE = ("when_needed", "always")
#: After which demonstrations the MSRD + BCD phase runs (once ``M >= start_msrd``).
MSRD_AFTER = ("new_strategy", "every_demonstration")


@dataclass
class FLAIRConfig:
    """Hyper-parameters of :class:`~torchrl_flair.learner.FLAIR` (Algorithm 1 of Chen et al.,
    CoRL 2022).

    Attributes:
        epsilon: the demonstration-modelling threshold ε on the KL: a demonstration whose best
            mixture has ``KL <= epsilon`` is explained by that mixture (the reference's
            ``new_strategy_threshold``: 1.0 on Inverted Pendulum and Lunar Lander, 8 on
            Bipedal Walker). The mixture search stops early below it; ``search.epsilon`` is
            set to this value.
        start_msrd: the MSRD + BCD phase runs only once there are at least this many
            strategies (reference 3).
        airl: the :class:`~torchrl_flair.training.AIRLConfig` of a candidate strategy
            (``iterations`` = the reference's ``airl_itrs``).
        msrd: the :class:`~torchrl_flair.training.MSRDConfig` of the fine-tuning phase; its
            ``epochs`` are run *each time* the phase runs (the reference's ``msrd_itrs``).
        search: the :class:`~torchrl_flair.mixture.MixtureSearchConfig` of the mixture search.
            Its ``mix_repeats`` also sets how many rollouts score a candidate strategy, so the
            two KLs the learner compares pool the same number of states.
        use_action_fit: with ``M >= 2`` strategies, fit the mixture weights to the
            demonstration's actions first (:func:`~torchrl_flair.mixture.fit_mixture_weights`,
            no episodes) and put that fit into the search's first round (the reference did
            not; it costs no rollouts and only adds a candidate).
        train_candidate: ``"when_needed"`` (default; Algorithm 1 and the reference): train the
            AIRL candidate only when the best mixture's KL is above ε. ``"always"``: train and
            score it for every demonstration after the first (the reference's ROC experiment,
            to study the threshold); the decision rule is unchanged, the candidate's KL is only
            recorded when the mixture already meets ε.
        msrd_after: ``"new_strategy"`` (default; the reference): the MSRD + BCD phase runs
            after a demonstration that created a strategy. ``"every_demonstration"``: after
            every demonstration (Algorithm 1's line 16 sits outside the if/else, so the paper's
            text also reads this way; it trains after mixture demonstrations too, which the
            paper's efficiency figures do not count).
        checkpoint_every: AIRL iterations (and search rounds) between the mid-demonstration
            checkpoints written into ``run_dir``.
        eval_episodes: rollouts per demonstration for the per-demonstration metrics recorded in
            each :class:`~torchrl_flair.learner.Decision` (``0``: off).
        action_fit_steps: Adam steps of the action fit (``action_fit="weights"``).
        action_fit: which action fit ``use_action_fit`` runs. ``"weights"`` (default):
            :func:`~torchrl_flair.mixture.fit_mixture_weights`, the weights under the
            prototypes as they are. ``"joint"``:
            :func:`~torchrl_flair.mixture.joint_mixture_fit`, the weights with copies of the
            prototypes refined on every demonstration so far (their own ones as anchors, the
            earlier mixtures with their rows) — it corrects the prototypes' extrapolation to
            the states between their own demonstrations (on ``ip_stream`` the worst mixture
            weight L1 0.37 → 0.15, ``benchmarks/RESULTS.md``) at 14–45 CPU s per demonstration
            (it grows with the strategies and the earlier mixtures, up to
            ``joint_fit.max_mixtures``), against ~1 s for ``"weights"``.
            The learner's policies are never changed by it.
        joint_fit: the :class:`~torchrl_flair.mixture.JointFitConfig` of the joint fit.
        search_stop_floor: ``None`` (default; Algorithm 1): the search stops as soon as a
            mixture's KL is below ε. A number c: it stops below ``min(ε, c × floor)`` instead,
            with the demonstration's own noise floor (one trajectory held out; ε when there is
            none or it is not positive), so a mixture that meets ε early but is still far
            from what the data allow is searched further within ``search.max_episodes``.
            The decision still compares the best KL with ε. (On ``ip_stream`` with the joint
            fit, one seed accepted a mixture at 3.3× its floor at the first round with
            ``None``.)

    Examples:
        >>> from torchrl_flair.learner import FLAIRConfig
        >>> cfg = FLAIRConfig(epsilon=2.0)
        >>> cfg.search.epsilon, FLAIRConfig.from_dict(cfg.to_dict()) == cfg
        (2.0, True)
        >>> FLAIRConfig.from_dict({"epsilom": 1.0})  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: unknown FLAIRConfig keys ['epsilom']; known: [...]
    """

    epsilon: float = 1.0
    start_msrd: int = 3
    airl: AIRLConfig = field(default_factory=AIRLConfig)
    msrd: MSRDConfig = field(default_factory=MSRDConfig)
    search: MixtureSearchConfig = field(default_factory=MixtureSearchConfig)
    use_action_fit: bool = True
    train_candidate: str = "when_needed"
    msrd_after: str = "new_strategy"
    checkpoint_every: int = 10
    eval_episodes: int = 0
    action_fit_steps: int = 1500
    action_fit: str = "weights"
    joint_fit: JointFitConfig = field(default_factory=JointFitConfig)
    search_stop_floor: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.airl, dict):
            self.airl = AIRLConfig.from_dict(self.airl)
        if isinstance(self.msrd, dict):
            self.msrd = MSRDConfig.from_dict(self.msrd)
        if isinstance(self.search, dict):
            self.search = MixtureSearchConfig.from_dict(self.search)
        if isinstance(self.joint_fit, dict):
            self.joint_fit = JointFitConfig.from_dict(self.joint_fit)
        for name, cls in (
            ("airl", AIRLConfig),
            ("msrd", MSRDConfig),
            ("search", MixtureSearchConfig),
            ("joint_fit", JointFitConfig),
        ):
            if not isinstance(getattr(self, name), cls):
                raise TypeError(
                    f"FLAIRConfig.{name} must be a {cls.__name__} or a mapping, got "
                    f"{type(getattr(self, name)).__name__}"
                )
        eps = self.epsilon
        if isinstance(eps, bool) or not isinstance(eps, int | float):
            raise ValueError(f"FLAIRConfig.epsilon must be a number, got {eps!r}")
        if not (math.isfinite(float(eps)) and float(eps) > 0):
            raise ValueError(f"FLAIRConfig.epsilon must be positive and finite, got {eps!r}")
        self.epsilon = float(eps)
        for name, minimum in (
            ("start_msrd", 1),
            ("checkpoint_every", 1),
            ("eval_episodes", 0),
            ("action_fit_steps", 1),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"FLAIRConfig.{name} must be an int >= {minimum}, got {value!r}")
        if not isinstance(self.use_action_fit, bool):
            raise ValueError(f"FLAIRConfig.use_action_fit must be a bool, got "
                             f"{self.use_action_fit!r}")  # fmt: skip
        if self.train_candidate not in TRAIN_CANDIDATE:
            raise ValueError(
                f"FLAIRConfig.train_candidate must be one of {TRAIN_CANDIDATE}, got "
                f"{self.train_candidate!r}"
            )
        c = self.search_stop_floor
        if c is not None and (isinstance(c, bool) or not isinstance(c, int | float)
                              or not math.isfinite(float(c)) or c <= 0):  # fmt: skip
            raise ValueError(
                f"FLAIRConfig.search_stop_floor must be None or a positive number, got {c!r}"
            )
        if self.action_fit not in ACTION_FITS:
            raise ValueError(
                f"FLAIRConfig.action_fit must be one of {ACTION_FITS}, got {self.action_fit!r}"
            )
        if self.msrd_after not in MSRD_AFTER:
            raise ValueError(
                f"FLAIRConfig.msrd_after must be one of {MSRD_AFTER}, got {self.msrd_after!r}"
            )
        # the AIRL candidate becomes an MSRD strategy: the networks must have one shape
        for name in ("policy_hidden", "reward_hidden", "init_log_std"):
            a, b = getattr(self.airl, name), getattr(self.msrd, name)
            if a != b:
                raise ValueError(
                    f"FLAIRConfig: airl.{name} ({a!r}) and msrd.{name} ({b!r}) must be equal: "
                    "an AIRL candidate becomes a strategy of the MSRD phase"
                )
        if self.search.epsilon != self.epsilon:
            self.search = dataclasses.replace(self.search, epsilon=self.epsilon)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready mapping (nested configs as mappings)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["airl"] = self.airl.to_dict()
        out["msrd"] = self.msrd.to_dict()
        out["search"] = self.search.to_dict()
        out["joint_fit"] = self.joint_fit.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FLAIRConfig:
        """Builds a config from a (hydra/JSON) mapping; unknown keys (at any level) raise a
        clear error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown FLAIRConfig keys {unknown}; known: {sorted(known)}")
        return cls(**dict(data))
