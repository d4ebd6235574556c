"""Input checks shared by the FLAIR losses: clear ``KeyError`` / ``ValueError``, never ``assert``.

The per-tensor checks (:func:`require_key`, :func:`check_finite`, :func:`check_observation`) are
defined in :mod:`torchrl_flair.modules.rewards` (the modules need them and must not import
``objectives``) and re-exported here.
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key

from torchrl_flair.modules.rewards import check_finite, check_observation, require_key

__all__ = [
    "apply_mask",
    "check_finite",
    "check_observation",
    "check_reduction",
    "check_unit_interval",
    "nest_key",
    "require_key",
    "require_subtd",
]

REDUCTIONS = ("mean", "sum", "none")


def check_reduction(reduction: str | None) -> Literal["mean", "sum", "none"]:
    """Maps ``None`` to ``"mean"`` and rejects anything but ``"mean"``, ``"sum"``, ``"none"``."""
    reduction = "mean" if reduction is None else reduction
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS} or None, got {reduction!r}")
    return reduction  # type: ignore[return-value]


def require_subtd(td: TensorDictBase, key: NestedKey, what: str) -> TensorDictBase:
    """Returns the sub-tensordict ``td[key]``: ``KeyError`` if absent, ``ValueError`` if not one."""
    value = require_key(td, key, what)
    if not isinstance(value, TensorDictBase):
        raise ValueError(
            f"{what}: {key!r} must be a tensordict of transitions, got {type(value).__name__}"
        )
    return value


def apply_mask(td: TensorDictBase, mask_key: NestedKey | None, what: str) -> TensorDictBase:
    """Keeps the entries where the bool ``td[mask_key]`` is true (no-op if the key is absent).

    The result is flat (batch ``[n_valid]``), so padded positions (possibly NaN) are never read.
    """
    if mask_key is None:
        return td
    mask = td.get(mask_key, None)
    if mask is None:
        return td
    if mask.dtype != torch.bool:
        raise ValueError(f"{what}: mask {mask_key!r} must be bool, got {mask.dtype}")
    if mask.shape != td.batch_size:
        if mask.shape == (*td.batch_size, 1):
            mask = mask.squeeze(-1)
        else:
            raise ValueError(
                f"{what}: mask {mask_key!r} has shape {list(mask.shape)}, expected the batch "
                f"shape {list(td.batch_size)}"
            )
    return td.exclude(mask_key)[mask]


def check_unit_interval(value: torch.Tensor, key: NestedKey) -> None:
    """Raises :class:`ValueError` unless every entry is a finite number in ``[0, 1]``."""
    if not value.is_floating_point():
        raise ValueError(f"{key!r} must be a floating-point tensor, got {value.dtype}")
    check_finite(value, key)
    if value.numel() and (bool((value < 0).any()) or bool((value > 1).any())):
        raise ValueError(
            f"{key!r} must lie in [0, 1], got min {float(value.min())} and max {float(value.max())}"
        )


def nest_key(prefix: NestedKey, key: NestedKey) -> NestedKey:
    """``("expert",) + key`` as one flat nested key."""
    return unravel_key((prefix, key))
