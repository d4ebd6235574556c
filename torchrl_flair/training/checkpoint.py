"""Atomic checkpoint files: ``torch.save`` to a temp file, then ``os.replace``."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch

__all__ = ["CheckpointError", "load_checkpoint", "save_checkpoint"]

CHECKPOINT_FORMAT = "torchrl_flair.checkpoint"


class CheckpointError(RuntimeError):
    """A checkpoint file is missing, corrupt, or of another kind than expected."""


def save_checkpoint(state: dict[str, Any], path: str | os.PathLike, *, kind: str) -> Path:
    """Writes ``state`` atomically: a reader never sees a half-written file.

    Only tensors, numbers, strings, lists and dicts may appear in ``state`` so that
    :func:`load_checkpoint` can read it with ``torch.load(weights_only=True)``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": CHECKPOINT_FORMAT, "kind": kind, "state": state}
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | os.PathLike, *, kind: str) -> dict[str, Any]:
    """Reads a checkpoint written by :func:`save_checkpoint` (no pickled code is run)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated zip, garbage bytes, foreign pickle, ...
        raise CheckpointError(
            f"{path}: corrupt or unreadable checkpoint ({type(err).__name__}: {err})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a torchrl_flair checkpoint")
    if payload.get("kind") != kind:
        raise CheckpointError(f"{path}: a {payload.get('kind')!r} checkpoint, expected {kind!r}")
    return payload["state"]
