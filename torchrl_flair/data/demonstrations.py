"""Demonstrations: :class:`DemonstrationSet` and its pickle-free on-disk format.

On disk a set is one folder::

    my_set/
      meta.json             format name and version, env, horizon, per-demo fields and info
      tensors.safetensors   every tensor, named "<demo index>/<field>" (e.g. "0/next.observation")

``meta.json`` (format version 1)::

    {"format": "torchrl_flair.demonstrations", "version": 1,
     "env": "InvertedPendulum" | null, "horizon": 1000 | null, "metadata": {...},
     "demos": [{"batch_size": [R, T], "info": {...},
                "fields": {"observation": {"dtype": "float32", "shape": [R, T, d],
                                           "broadcast": false}, ...}}, ...]}

A field with ``"broadcast": true`` is stored once (its per-step value is constant, e.g.
``strategy`` or ``mixture_weights`` of a demo) with the shape after the ``[R, T]`` dims, and is
expanded back to ``[R, T, ...]`` on load. The tensors file is `safetensors
<https://huggingface.co/docs/safetensors>`_: no code runs when it is read.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from torchrl_flair.data.validation import (
    GROUND_TRUTH_KEYS,
    TRANSITION_KEYS,
    DemonstrationFormatError,
    env_dims,
    key_name,
    validate_demonstration,
)

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "DemonstrationSet", "record_demonstration"]

FORMAT_NAME = "torchrl_flair.demonstrations"
FORMAT_VERSION = 1
META_FILE = "meta.json"
TENSOR_FILE = "tensors.safetensors"

_DTYPES = {
    "float16": torch.float16,
    "bfloat16": torch.bfloat16,
    "float32": torch.float32,
    "float64": torch.float64,
    "int8": torch.int8,
    "int16": torch.int16,
    "int32": torch.int32,
    "int64": torch.int64,
    "uint8": torch.uint8,
    "bool": torch.bool,
}
_DTYPE_NAMES = {v: k for k, v in _DTYPES.items()}
_KEEP_KEYS = (*TRANSITION_KEYS, *GROUND_TRUTH_KEYS)


def _parse_key(name: str) -> str | tuple[str, ...]:
    parts = tuple(name.split("."))
    return parts[0] if len(parts) == 1 else parts


def _jsonable(obj: Any, where: str) -> Any:
    try:
        json.dumps(obj, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise TypeError(
            f"{where} must be JSON-serialisable (plain types, finite floats): {err}"
        ) from None
    return obj


class DemonstrationSet(Sequence[TensorDictBase]):
    """An ordered list of demonstrations plus metadata.

    Each demonstration is a TensorDict of batch size ``[R, T]`` (R trajectories of T steps, as
    one demonstrator gave them) with ``observation``, ``action``, ``("next", "observation")``,
    ``("next", "done")`` and optional ``("next", "reward")``, ``strategy`` and
    ``mixture_weights`` (see :func:`~torchrl_flair.data.validation.validate_demonstration`).
    Every demonstration is validated when it is added, and again when a set is loaded.

    Args:
        demos: initial demonstrations.
        env_name: registry name of the env they come from (checked against dims on load).
        horizon: the episode length T they were recorded with.
        metadata: JSON-serialisable description of the set (how it was made, provenance).
        info: one JSON-serialisable dict per demonstration (e.g. the expert's style).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_flair.data import DemonstrationSet
        >>> demo = TensorDict({
        ...     "observation": torch.zeros(3, 5, 4), "action": torch.zeros(3, 5, 1),
        ...     "next": {"observation": torch.zeros(3, 5, 4),
        ...              "done": torch.zeros(3, 5, 1, dtype=torch.bool)}}, batch_size=[3, 5])
        >>> demos = DemonstrationSet([demo], env_name="InvertedPendulum", horizon=5)
        >>> len(demos), demos[0].shape, demos.obs_dim
        (1, torch.Size([3, 5]), 4)
    """

    def __init__(
        self,
        demos: Sequence[TensorDictBase] = (),
        *,
        env_name: str | None = None,
        horizon: int | None = None,
        metadata: dict[str, Any] | None = None,
        info: Sequence[dict[str, Any]] | None = None,
    ) -> None:
        self.env_name = env_name
        self.horizon = None if horizon is None else int(horizon)
        self.metadata: dict[str, Any] = _jsonable(dict(metadata or {}), "metadata")
        self._demos: list[TensorDictBase] = []
        self.info: list[dict[str, Any]] = []
        if info is not None and len(info) != len(demos):
            raise ValueError(f"got {len(info)} info dicts for {len(demos)} demonstrations")
        for i, demo in enumerate(demos):
            self.append(demo, info=None if info is None else info[i])

    # -- sequence protocol -------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._demos)

    def __getitem__(self, index):  # type: ignore[override]
        if isinstance(index, slice):
            return DemonstrationSet(
                self._demos[index],
                env_name=self.env_name,
                horizon=self.horizon,
                metadata=self.metadata,
                info=self.info[index],
            )
        return self._demos[index]

    def __iter__(self) -> Iterator[TensorDictBase]:
        return iter(self._demos)

    def __repr__(self) -> str:
        shapes = sorted({tuple(d.batch_size) for d in self._demos})
        return (
            f"DemonstrationSet(n={len(self)}, env={self.env_name!r}, horizon={self.horizon}, "
            f"batch_sizes={shapes})"
        )

    # -- properties --------------------------------------------------------------------------
    @property
    def obs_dim(self) -> int | None:
        return int(self._demos[0]["observation"].shape[-1]) if self._demos else None

    @property
    def action_dim(self) -> int | None:
        return int(self._demos[0]["action"].shape[-1]) if self._demos else None

    def append(self, demo: TensorDictBase, *, info: dict[str, Any] | None = None) -> int:
        """Validates ``demo`` and appends it; returns its index. Nothing changes on error."""
        source = f"demonstration {len(self)}"
        validate_demonstration(
            demo, source=source, obs_dim=self.obs_dim, action_dim=self.action_dim
        )
        if self.horizon is not None and demo.batch_size[1] != self.horizon:
            raise DemonstrationFormatError(
                f"{source}: has T={demo.batch_size[1]} steps but the set's horizon is "
                f"{self.horizon}"
            )
        info = _jsonable(dict(info or {}), f"{source} info")
        self._demos.append(demo)
        self.info.append(info)
        return len(self._demos) - 1

    def states(self, index: int) -> torch.Tensor:
        """The visited states of demonstration ``index`` as ``[R·T, d]`` (what KL compares)."""
        obs = self._demos[index]["observation"]
        return obs.reshape(-1, obs.shape[-1])

    def returns(self, index: int) -> torch.Tensor:
        """Per-trajectory sums of ``("next", "reward")`` of demonstration ``index``: ``[R]``."""
        demo = self._demos[index]
        if ("next", "reward") not in demo.keys(include_nested=True):
            raise KeyError(f"demonstration {index} has no ('next', 'reward')")
        return demo["next", "reward"].sum(dim=(-2, -1))

    def equals(self, other: DemonstrationSet) -> bool:
        """Exact equality of every tensor, the metadata and the per-demo info."""
        if len(self) != len(other) or (self.env_name, self.horizon, self.metadata, self.info) != (
            other.env_name,
            other.horizon,
            other.metadata,
            other.info,
        ):
            return False
        for a, b in zip(self, other, strict=True):
            ka = set(a.keys(True, True))
            if ka != set(b.keys(True, True)) or a.batch_size != b.batch_size:
                return False
            for k in ka:
                if a[k].dtype != b[k].dtype or not torch.equal(a[k], b[k]):
                    return False
        return True

    # -- persistence -------------------------------------------------------------------------
    def save(self, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
        """Writes the set to the folder ``path`` atomically (a temp folder, then a rename).

        Args:
            path: target folder; must not exist unless ``overwrite``.
            overwrite: replace an existing set at ``path``.

        Returns:
            The folder written.
        """
        from safetensors.torch import save_file

        path = Path(path)
        if path.exists() and not overwrite:
            raise FileExistsError(f"{path} exists (pass overwrite=True to replace it)")
        tensors: dict[str, torch.Tensor] = {}
        demos_meta = []
        for i, demo in enumerate(self._demos):
            fields = {}
            for key in sorted(demo.keys(True, True), key=key_name):
                value = demo.get(key)
                if value.dtype not in _DTYPE_NAMES:
                    raise TypeError(
                        f"demonstration {i}: field {key_name(key)!r} has "
                        f"unsupported dtype {value.dtype}"
                    )
                broadcast = key in GROUND_TRUTH_KEYS and _is_constant(value, demo.batch_dims)
                stored = value.reshape(-1, *value.shape[2:])[0] if broadcast else value
                tensors[f"{i}/{key_name(key)}"] = stored.detach().cpu().contiguous()
                fields[key_name(key)] = {
                    "dtype": _DTYPE_NAMES[value.dtype],
                    "shape": list(stored.shape),
                    "broadcast": broadcast,
                }
            demos_meta.append(
                {"batch_size": list(demo.batch_size), "info": self.info[i], "fields": fields}
            )
        meta = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "env": self.env_name,
            "horizon": self.horizon,
            "metadata": self.metadata,
            "demos": demos_meta,
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        try:
            save_file(tensors, str(tmp / TENSOR_FILE), metadata={"format": FORMAT_NAME})
            (tmp / META_FILE).write_text(json.dumps(meta, indent=1, allow_nan=False))
            if path.exists():
                old = path.with_name(f".{path.name}.old")
                shutil.rmtree(old, ignore_errors=True)
                path.rename(old)
                tmp.rename(path)
                shutil.rmtree(old, ignore_errors=True)
            else:
                tmp.rename(path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, *, env: Any = None) -> DemonstrationSet:
        """Reads and validates a set written by :meth:`save`.

        Args:
            path: the set's folder.
            env: optional env (a TorchRL env or a registry name) whose observation and action
                dims every demonstration must match. If ``None`` and the set names a
                registered env, nothing is built: only the dims stored in the set are checked
                for consistency.

        Raises:
            DemonstrationFormatError: for anything malformed; the message names the file, the
                field and what was expected.
            FileNotFoundError: if ``path`` does not exist.
        """
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no demonstration set at {path}")
        meta_path, tensor_path = path / META_FILE, path / TENSOR_FILE
        for f in (meta_path, tensor_path):
            if not f.is_file():
                raise DemonstrationFormatError(
                    f"{path}: not a demonstration set ({f.name} missing)"
                )
        try:
            meta = json.loads(meta_path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise DemonstrationFormatError(f"{meta_path}: not valid JSON ({err})") from None
        _check_meta(meta, meta_path)
        try:
            tensors = load_file(str(tensor_path))
        except (SafetensorError, OSError, ValueError, RuntimeError) as err:
            raise DemonstrationFormatError(
                f"{tensor_path}: unreadable or corrupt safetensors file ({err})"
            ) from None
        obs_dim = act_dim = None
        if env is not None:
            obs_dim, act_dim = env_dims(env)
        expected = set()
        demos = []
        for i, dmeta in enumerate(meta["demos"]):
            source = f"{tensor_path} demonstration {i}"
            batch_size = dmeta["batch_size"]
            values = {}
            for name, fmeta in dmeta["fields"].items():
                tname = f"{i}/{name}"
                expected.add(tname)
                if tname not in tensors:
                    raise DemonstrationFormatError(f"{source}: field {name!r} missing")
                value = tensors[tname]
                dtype = _DTYPES.get(fmeta.get("dtype"))
                if value.dtype != dtype:
                    raise DemonstrationFormatError(
                        f"{source}: field {name!r} has dtype {value.dtype}, "
                        f"meta.json says {fmeta.get('dtype')}"
                    )
                if list(value.shape) != fmeta.get("shape"):
                    raise DemonstrationFormatError(
                        f"{source}: field {name!r} has shape {list(value.shape)}, "
                        f"meta.json says {fmeta.get('shape')}"
                    )
                if fmeta.get("broadcast"):
                    value = value.expand(*batch_size, *value.shape).clone()
                values[_parse_key(name)] = value
            try:
                demo = TensorDict(batch_size=batch_size)
                for key, value in values.items():
                    demo.set(key, value)
            except RuntimeError as err:
                raise DemonstrationFormatError(f"{source}: shapes disagree ({err})") from None
            validate_demonstration(demo, source=source, obs_dim=obs_dim, action_dim=act_dim)
            demos.append(demo)
        extra = sorted(set(tensors) - expected)
        if extra:
            raise DemonstrationFormatError(
                f"{tensor_path}: tensors not described in meta.json: {extra[:5]}"
            )
        try:
            return cls(
                demos,
                env_name=meta["env"],
                horizon=meta["horizon"],
                metadata=meta["metadata"],
                info=[d["info"] for d in meta["demos"]],
            )
        except DemonstrationFormatError as err:
            raise DemonstrationFormatError(f"{path}: {err}") from None

    # -- recording ---------------------------------------------------------------------------
    @classmethod
    def record(
        cls,
        env: Any,
        policies: Callable | Sequence[Callable],
        *,
        repeats: int = 3,
        horizon: int | None = None,
        ground_truth: Sequence[dict[str, Any]] | None = None,
        info: Sequence[dict[str, Any]] | None = None,
        metadata: dict[str, Any] | None = None,
        env_name: str | None = None,
    ) -> DemonstrationSet:
        """Rolls out each policy ``repeats`` times into one demonstration each.

        Args:
            env: a TorchRL env (e.g. from :func:`~torchrl_flair.envs.make_env`); batched envs
                roll several trajectories at once.
            policies: one policy (a TensorDict module reading ``observation`` and writing
                ``action``) or a list, one per demonstration.
            repeats: trajectories per demonstration (R).
            horizon: steps per trajectory (T); defaults to ``env.horizon``.
            ground_truth: per demonstration, tensors to attach as constants, e.g.
                ``{"strategy": 3}`` or ``{"mixture_weights": torch.tensor([0.2, 0.8])}``.
            info: per demonstration JSON-serialisable info.
            metadata: the set's metadata.
            env_name: defaults to ``env.name`` when the env has one.

        Examples:
            >>> from torchrl_flair.envs import make_env
            >>> from torchrl_flair.data import DemonstrationSet
            >>> env = make_env("InvertedPendulum", num_envs=3, seed=0)
            >>> demos = DemonstrationSet.record(env, [None, None], repeats=3, horizon=20)
            >>> len(demos), demos[1].shape
            (2, torch.Size([3, 20]))
        """
        if not isinstance(policies, Sequence):
            policies = [policies]
        horizon = int(horizon if horizon is not None else getattr(env, "horizon", 0))
        if horizon < 1:
            raise ValueError("horizon must be given for an env without a .horizon")
        out = cls(
            env_name=env_name or getattr(env, "name", None) or None,
            horizon=horizon,
            metadata=metadata,
        )
        for i, policy in enumerate(policies):
            demo = record_demonstration(env, policy, repeats=repeats, horizon=horizon)
            for key, value in (ground_truth[i] if ground_truth else {}).items():
                value = torch.as_tensor(value)
                demo.set(key, value.expand(*demo.batch_size, *value.shape).clone())
            out.append(demo, info=info[i] if info else None)
        return out


def _is_constant(value: torch.Tensor, batch_dims: int) -> bool:
    flat = value.reshape(-1, *value.shape[batch_dims:])
    return bool((flat == flat[:1]).all())


def _check_meta(meta: Any, where: Path) -> None:
    def bad(msg: str) -> DemonstrationFormatError:
        return DemonstrationFormatError(f"{where}: {msg}")

    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise bad(f"not a {FORMAT_NAME} file (field 'format')")
    version = meta.get("version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise bad("field 'version' must be an int")
    if version > FORMAT_VERSION:
        raise bad(
            f"format version {version} is newer than this torchrl_flair reads "
            f"({FORMAT_VERSION}); upgrade torchrl_flair"
        )
    if version < 1:
        raise bad(f"unknown format version {version}")
    for field, types in (
        ("env", (str, type(None))),
        ("horizon", (int, type(None))),
        ("metadata", dict),
        ("demos", list),
    ):
        if field not in meta or not isinstance(meta[field], types):
            raise bad(f"field {field!r} missing or of the wrong type")
    for i, d in enumerate(meta["demos"]):
        if not isinstance(d, dict):
            raise bad(f"demos[{i}] must be an object")
        bs = d.get("batch_size")
        if (
            not isinstance(bs, list)
            or len(bs) != 2
            or not all(isinstance(x, int) and x >= 1 for x in bs)
        ):
            raise bad(f"demos[{i}].batch_size must be [R, T] with R, T >= 1")
        if not isinstance(d.get("info", {}), dict) or not isinstance(d.get("fields"), dict):
            raise bad(f"demos[{i}] needs objects 'info' and 'fields'")
        d.setdefault("info", {})
        for name, f in d["fields"].items():
            if (
                not isinstance(f, dict)
                or f.get("dtype") not in _DTYPES
                or not isinstance(f.get("shape"), list)
            ):
                raise bad(f"demos[{i}].fields[{name!r}] needs a known 'dtype' and a 'shape'")
            n = math.prod(f["shape"]) if f["shape"] else 1
            if n < 0:
                raise bad(f"demos[{i}].fields[{name!r}] has a negative shape")


@torch.no_grad()
def record_demonstration(
    env: Any, policy: Callable | None, *, repeats: int = 3, horizon: int
) -> TensorDictBase:
    """Rolls ``policy`` for ``repeats`` trajectories of ``horizon`` steps -> TensorDict ``[R, T]``.

    The env is reset before every batch of trajectories; an episode that ends early is reset
    in place (``("next", "done")`` marks it), so every trajectory has exactly T steps, and the
    last step is marked done (and truncated, when the env has that key). With a
    batched env of batch size ``[N]``, ``ceil(R / N)`` rollouts are made and the first R
    trajectories kept. ``policy=None`` takes uniformly random actions. Only the demonstration
    keys are kept (``observation``, ``action``, next observation/done/terminated/truncated,
    reward).
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    if env.batch_dims > 1:
        raise ValueError(f"env batch size must be [] or [N], got {list(env.batch_size)}")
    chunks = []
    with set_exploration_type(ExplorationType.RANDOM):
        while sum(c.shape[0] for c in chunks) < repeats:
            td = env.rollout(horizon, policy, break_when_any_done=False, auto_reset=True)
            chunks.append(td if env.batch_dims == 1 else td.unsqueeze(0))
    td = torch.cat(chunks, 0)[:repeats]
    keys = [k for k in _KEEP_KEYS if k in td.keys(True, True)]
    td = td.select(*keys).clone()
    # The recording ends here: mark the cut as a truncation so trajectory ends are explicit.
    td["next", "done"][:, -1] = True
    if ("next", "truncated") in td.keys(True, True):
        td["next", "truncated"][:, -1] = True
    return td
