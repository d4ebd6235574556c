"""The scripted-expert contract (:class:`ScriptedExpert`) and its TorchRL actor wrapper.

Every scripted expert is a Markov Gaussian policy written in plain torch ops: ``forward`` maps an
observation ``[..., d]`` to ``(loc, scale)``, each ``[..., a]``. ``loc`` is the controller's
action clipped to the env's action bounds; ``scale`` is a fixed exploration std. All style
parameters are registered buffers of fixed shapes, so experts of one class with different styles
stack with :meth:`tensordict.TensorDict.from_modules` or :func:`torch.func.stack_module_state` and
run under :func:`torch.vmap`. :func:`expert_actor` turns an expert into a
:class:`~torchrl.modules.ProbabilisticActor` for ``env.rollout`` and collectors.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import ClassVar

import torch
from tensordict.nn import InteractionType, TensorDictModule
from torch import Tensor, nn
from torchrl.data import TensorSpec
from torchrl.modules import IndependentNormal, ProbabilisticActor

__all__ = ["ScriptedExpert", "expert_actor"]

#: Default exploration std, as a fraction of the action half-range ``(high - low) / 2``.
DEFAULT_STD_FRACTION = 0.1


def _as_vector(value: float | Sequence[float] | Tensor, size: int, name: str) -> Tensor:
    t = torch.as_tensor(value, dtype=torch.float32).detach().clone().reshape(-1)
    if t.numel() == 1:
        t = t.expand(size).clone()
    if t.shape != (size,):
        raise ValueError(f"{name} must be a scalar or have {size} entries, got shape {t.shape}")
    return t


class ScriptedExpert(nn.Module, abc.ABC):
    """Base class of the scripted style experts: a Markov Gaussian policy in torch ops.

    Subclasses implement :meth:`mean` (the controller, a function of the observation only, with
    no Python branching on tensor values) and register their style parameters as float32
    buffers with :meth:`_register_style`. :meth:`forward` clips the mean to the action bounds and
    returns it with the fixed std.

    Args:
        action_low: lower action bound (scalar or ``[a]``).
        action_high: upper action bound (scalar or ``[a]``).
        std: exploration std (scalar or ``[a]``); ``None`` gives
            ``0.1 * (action_high - action_low) / 2``.
        name: a human-readable style name (not stacked; for plots and messages).

    Attributes:
        env_name: the :func:`torchrl_flair.envs.make_env` name this expert is written for.
        observation_dim: observation size ``d`` it reads.
        action_dim: action size ``a`` it writes.
        style_keys: names of the style buffers (see :meth:`style`).

    Examples:
        >>> import torch
        >>> from flair_envs.experts import InvertedPendulumExpert
        >>> expert = InvertedPendulumExpert(x0=0.3)
        >>> loc, scale = expert(torch.zeros(5, 4))
        >>> loc.shape, scale.shape, float(scale[0, 0])
        (torch.Size([5, 1]), torch.Size([5, 1]), 0.30000001192092896)
    """

    env_name: ClassVar[str]
    observation_dim: ClassVar[int]
    action_dim: ClassVar[int]
    style_keys: ClassVar[tuple[str, ...]] = ()

    action_low: Tensor
    action_high: Tensor
    std: Tensor

    def __init__(
        self,
        *,
        action_low: float | Sequence[float] | Tensor,
        action_high: float | Sequence[float] | Tensor,
        std: float | Sequence[float] | Tensor | None = None,
        name: str = "",
    ) -> None:
        super().__init__()
        a = self.action_dim
        low = _as_vector(action_low, a, "action_low")
        high = _as_vector(action_high, a, "action_high")
        if not bool((high > low).all()):
            raise ValueError("action_high must be above action_low")
        if std is None:
            std_t = DEFAULT_STD_FRACTION * (high - low) / 2
        else:
            std_t = _as_vector(std, a, "std")
        if not bool((std_t > 0).all()):
            raise ValueError(f"std must be positive, got {std_t.tolist()}")
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        self.register_buffer("std", std_t)
        # private: a stacking bank compares public plain attributes, and styles differ in name
        self._style_name = str(name)

    @property
    def name(self) -> str:
        """The style name given at construction (not a buffer: it is not stacked)."""
        return self._style_name

    def _register_style(self, **values: float | Sequence[float] | Tensor) -> None:
        """Registers each style parameter as a float32 buffer (shape kept as given)."""
        for key, value in values.items():
            self.register_buffer(key, torch.as_tensor(value, dtype=torch.float32).detach().clone())

    @abc.abstractmethod
    def mean(self, observation: Tensor) -> Tensor:
        """The controller's (unclipped) action ``[..., a]`` for ``observation [..., d]``."""

    def forward(self, observation: Tensor) -> tuple[Tensor, Tensor]:
        """Returns ``(loc, scale)``: the clipped controller action and the fixed std.

        Args:
            observation: ``[..., d]`` float tensor.

        Returns:
            ``loc`` and ``scale``, both ``[..., a]``.
        """
        if observation.shape[-1] != self.observation_dim:
            raise ValueError(
                f"{type(self).__name__} reads observations of size {self.observation_dim}, "
                f"got shape {tuple(observation.shape)}"
            )
        loc = torch.maximum(self.mean(observation), self.action_low)
        loc = torch.minimum(loc, self.action_high)
        return loc, self.std * torch.ones_like(loc)

    def style(self) -> dict[str, float | list[float]]:
        """The style parameters as plain Python numbers (for logs and docs)."""
        return {k: getattr(self, k).tolist() for k in self.style_keys}

    def extra_repr(self) -> str:
        parts = [f"name={self.name!r}"] if self.name else []
        for k, v in self.style().items():
            v = [round(x, 3) for x in v] if isinstance(v, list) else round(v, 3)
            parts.append(f"{k}={v}")
        return ", ".join(parts)


def expert_actor(
    expert: nn.Module,
    *,
    deterministic_by_default: bool = False,
    spec: TensorSpec | None = None,
    in_key: str = "observation",
    out_key: str = "action",
    return_log_prob: bool = True,
) -> ProbabilisticActor:
    """Wraps a ``(loc, scale)`` expert as a TorchRL actor reading ``observation``.

    The actor writes ``loc``, ``scale``, ``action`` and (by default) ``action_log_prob``, the
    log-density of the action under the independent normal ``N(loc, scale)`` (summed over action
    dims). Under :class:`~torchrl.envs.utils.ExplorationType` ``RANDOM`` it samples the action
    (from torch's global RNG, so ``torch.manual_seed`` makes it reproducible); under
    ``DETERMINISTIC`` it writes ``loc``. Outside any ``set_exploration_type`` context the default
    is ``RANDOM``, or ``DETERMINISTIC`` with ``deterministic_by_default=True``. Samples are not
    clipped (the env clips what it steps).

    Args:
        expert: a module mapping an observation to ``(loc, scale)``, e.g. a
            :class:`ScriptedExpert` (or any stacked bank following the same contract).
        deterministic_by_default: use the mean when no exploration type is set.
        spec: optional action spec attached to the actor.
        in_key: observation key.
        out_key: action key.
        return_log_prob: also write ``action_log_prob``.

    Returns:
        A :class:`~torchrl.modules.ProbabilisticActor`.

    Examples:
        >>> import torch
        >>> from torchrl_flair.envs import make_env
        >>> from flair_envs.experts import InvertedPendulumExpert, expert_actor
        >>> env = make_env("InvertedPendulum", seed=0)
        >>> actor = expert_actor(InvertedPendulumExpert(x0=0.2))
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> td = env.rollout(100, actor, break_when_any_done=False)
        >>> [k for k in ("action", "action_log_prob", "loc", "scale") if k in td.keys()]
        ['action', 'action_log_prob', 'loc', 'scale']
        >>> bool(td["observation"][:, 1].abs().max() < 0.2)
        True
    """
    module = TensorDictModule(expert, in_keys=[in_key], out_keys=["loc", "scale"])
    default = InteractionType.DETERMINISTIC if deterministic_by_default else InteractionType.RANDOM
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=[out_key],
        spec=spec,
        distribution_class=IndependentNormal,
        distribution_kwargs={"tanh_loc": False},
        return_log_prob=return_log_prob,
        default_interaction_type=default,
    )
