"""The outcome of a mixture search: :class:`MixtureResult` and its :class:`MixtureCandidate`."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

__all__ = ["RESULT_FORMAT", "MixtureCandidate", "MixtureResult"]

#: ``format`` field of :meth:`MixtureResult.state_dict` (bumped on incompatible changes).
RESULT_FORMAT = "torchrl_flair.mixture_result/1"


@dataclass(frozen=True)
class MixtureCandidate:
    """One candidate weight vector tried by a search.

    Attributes:
        round: index of the round it was evaluated in (all candidates of a round share one
            batched rollout).
        weights: the weights ``(w_1, ..., w_M)``, as float32 values.
        kl: its estimated ``KL(demonstration states ‖ rollout states)``.
        episodes: episodes the search had spent when its round ended (this round included).
    """

    round: int
    weights: tuple[float, ...]
    kl: float
    episodes: int


def _kl_key(kl: float) -> float:
    return kl if not math.isnan(kl) else math.inf


@dataclass
class MixtureResult:
    """What :func:`~torchrl_flair.mixture.optimize_mixture` returns.

    The result is also the search's checkpoint: :meth:`state_dict` is plain JSON data, and
    passing it (or the result) as ``history=`` to ``optimize_mixture`` continues the search
    where it stopped, with the same outcome as an uninterrupted run of the same seed.

    Attributes:
        weights: the best weights found, ``[M]`` (``None`` before any candidate).
        kl: their KL estimate (``inf`` before any candidate).
        episodes: environment episodes spent (every candidate costs ``mix_repeats``).
        env_steps: environment steps spent (``episodes × horizon``).
        stopped_early: the search stopped because ``kl < epsilon`` (not for lack of budget).
        history: every candidate tried, in order.
        config: the search's settings (checked when a search is resumed).

    Examples:
        >>> from torchrl_flair.mixture import MixtureCandidate, MixtureResult
        >>> result = MixtureResult(config={"horizon": 10})
        >>> result.add_round([[1.0, 0.0], [0.5, 0.5]], [2.0, 0.5], episodes=6, env_steps=60)
        >>> result.weights, result.kl, result.episodes, result.rounds
        (tensor([0.5000, 0.5000]), 0.5, 6, 1)
        >>> MixtureResult.from_state_dict(result.state_dict()) == result
        True
    """

    weights: Tensor | None = None
    kl: float = math.inf
    episodes: int = 0
    env_steps: int = 0
    stopped_early: bool = False
    history: list[MixtureCandidate] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)

    # ---------------------------------------------------------------- building
    def add_round(
        self,
        weights: Tensor | Sequence[Sequence[float]],
        kl: Tensor | Sequence[float],
        *,
        episodes: int,
        env_steps: int,
    ) -> None:
        """Appends one evaluated round and updates the global best.

        Args:
            weights: ``[C, M]`` candidates of the round.
            kl: ``[C]`` their KL estimates (NaN counts as worse than anything).

        Keyword Args:
            episodes: episodes the round cost.
            env_steps: steps the round cost.
        """
        weights = torch.as_tensor(weights, dtype=torch.float32)
        kls = torch.as_tensor(kl, dtype=torch.float64).reshape(-1).tolist()
        if weights.ndim != 2 or weights.shape[0] != len(kls):
            raise ValueError(f"got weights {tuple(weights.shape)} for {len(kls)} KL values")
        round_index = self.rounds
        self.episodes += int(episodes)
        self.env_steps += int(env_steps)
        for w, k in zip(weights.tolist(), kls):
            self.history.append(
                MixtureCandidate(round_index, tuple(float(x) for x in w), float(k), self.episodes)
            )
        self._update_best()

    def _update_best(self) -> None:
        if not self.history:
            self.weights, self.kl = None, math.inf
            return
        # first minimum wins: ties keep the earlier candidate (as np.argmin in the reference)
        best = min(range(len(self.history)), key=lambda i: (_kl_key(self.history[i].kl), i))
        self.weights = torch.tensor(self.history[best].weights, dtype=torch.float32)
        self.kl = self.history[best].kl

    # ---------------------------------------------------------------- views
    @property
    def rounds(self) -> int:
        """Number of rounds evaluated."""
        return self.history[-1].round + 1 if self.history else 0

    @property
    def best_candidate(self) -> MixtureCandidate | None:
        """The history row of the best candidate."""
        if not self.history:
            return None
        return min(self.history, key=lambda c: _kl_key(c.kl))

    def best_so_far(self) -> tuple[list[int], list[float]]:
        """The best KL after every round: ``(episodes, kl)`` lists, one entry per round.

        Examples:
            >>> from torchrl_flair.mixture import MixtureResult
            >>> r = MixtureResult()
            >>> r.add_round([[1.0, 0.0]], [3.0], episodes=3, env_steps=30)
            >>> r.add_round([[0.0, 1.0]], [4.0], episodes=3, env_steps=30)
            >>> r.best_so_far()
            ([3, 6], [3.0, 3.0])
        """
        episodes: list[int] = []
        kls: list[float] = []
        best = math.inf
        for c in self.history:
            best = min(best, _kl_key(c.kl))
            if episodes and episodes[-1] == c.episodes:
                kls[-1] = best
            else:
                episodes.append(c.episodes)
                kls.append(best)
        return episodes, kls

    def episodes_to_reach(self, kl: float) -> int | None:
        """Episodes spent when the best KL first went ``<= kl`` (``None``: never)."""
        for episodes, best in zip(*self.best_so_far()):
            if best <= kl:
                return episodes
        return None

    def candidates(self) -> tuple[Tensor, Tensor]:
        """All candidates as tensors: weights ``[N, M]`` and KL ``[N]`` (float64)."""
        if not self.history:
            return torch.zeros(0, 0), torch.zeros(0, dtype=torch.float64)
        w = torch.tensor([c.weights for c in self.history], dtype=torch.float32)
        return w, torch.tensor([c.kl for c in self.history], dtype=torch.float64)

    # ---------------------------------------------------------------- serialisation
    def state_dict(self) -> dict[str, Any]:
        """Plain JSON data: the history, the counters and the config.

        Non-finite KL values are written as strings (``"inf"``, ``"nan"``) so the output is
        strict JSON.
        """
        return {
            "format": RESULT_FORMAT,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "stopped_early": self.stopped_early,
            "config": json.loads(json.dumps(self.config)),
            "history": [
                {**asdict(c), "weights": list(c.weights), "kl": _kl_out(c.kl)} for c in self.history
            ],
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> MixtureResult:
        """Rebuilds a result from :meth:`state_dict` output.

        Raises:
            ValueError: not a mixture-result state dict, or malformed rows.
        """
        if not isinstance(state, dict) or state.get("format") != RESULT_FORMAT:
            raise ValueError(
                f"not a mixture search state dict (expected format {RESULT_FORMAT!r}, got "
                f"{state.get('format') if isinstance(state, dict) else type(state).__name__!r})"
            )
        try:
            history = [
                MixtureCandidate(
                    int(row["round"]),
                    tuple(float(x) for x in row["weights"]),
                    float(row["kl"]),
                    int(row["episodes"]),
                )
                for row in state["history"]
            ]
            out = cls(
                episodes=int(state["episodes"]),
                env_steps=int(state["env_steps"]),
                stopped_early=bool(state["stopped_early"]),
                history=history,
                config=dict(state["config"]),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"malformed mixture search state dict: {err!r}") from None
        sizes = {len(c.weights) for c in history}
        if len(sizes) > 1:
            raise ValueError(f"history rows have different numbers of weights: {sorted(sizes)}")
        rounds = [c.round for c in history]
        if rounds != sorted(rounds) or (history and history[-1].episodes != out.episodes):
            raise ValueError("history rows are out of order or disagree with 'episodes'")
        out._update_best()
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Writes :meth:`state_dict` as JSON (atomically: a temporary file, then a rename)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.state_dict(), indent=1))
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> MixtureResult:
        """Reads a file written by :meth:`save`."""
        return cls.from_state_dict(json.loads(Path(path).read_text()))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MixtureResult):
            return NotImplemented
        return self.state_dict() == other.state_dict()

    def __repr__(self) -> str:
        w = None if self.weights is None else [round(x, 4) for x in self.weights.tolist()]
        return (
            f"MixtureResult(weights={w}, kl={self.kl:.4g}, episodes={self.episodes}, "
            f"env_steps={self.env_steps}, stopped_early={self.stopped_early}, "
            f"candidates={len(self.history)}, rounds={self.rounds})"
        )


def _kl_out(kl: float) -> float | str:
    return kl if math.isfinite(kl) else str(kl)
