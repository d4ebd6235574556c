"""A bank of M prototype policies of one architecture, evaluated in one batched forward."""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from typing import Any, Literal

import torch
from torch import Tensor, nn
from torch.func import functional_call

__all__ = ["PolicyBank"]

Backend = Literal["auto", "stacked", "vmap", "loop"]
_BACKENDS = ("auto", "stacked", "vmap", "loop")
_PREFIX = "stacked."


def _tensors(module: nn.Module) -> dict[str, Tensor]:
    """Parameters and buffers of ``module`` by their ``state_dict`` names."""
    return {
        **dict(module.named_parameters(remove_duplicate=False)),
        **dict(module.named_buffers(remove_duplicate=False)),
    }


def _config(module: nn.Module) -> dict[str, Any]:
    """Plain-Python configuration of every submodule (what ``vmap`` cannot stack)."""
    plain = (bool, int, float, str, tuple, type(None))
    return {
        name: {
            k: v
            for k, v in vars(sub).items()
            if not k.startswith("_") and k != "training" and isinstance(v, plain)
        }
        for name, sub in module.named_modules()
    }


def _signature(module: nn.Module) -> dict[str, tuple[torch.Size, torch.dtype]]:
    return {k: (v.shape, v.dtype) for k, v in _tensors(module).items()}


def _set_tensor(root: nn.Module, name: str, value: Tensor, *, parameter: bool) -> None:
    """Replaces parameter or buffer ``name`` (a dotted path) of ``root`` by ``value``."""
    owner_name, _, leaf = name.rpartition(".")
    owner = root.get_submodule(owner_name) if owner_name else root
    if parameter:
        owner._parameters[leaf] = value  # keeps registration order and hooks
    else:
        owner._buffers[leaf] = value


class PolicyBank(nn.Module):
    """M prototype policies of one architecture, stacked and evaluated in one forward.

    Every parameter and buffer of the prototypes is stored once, stacked along a new leading dim M,
    inside ``bank.stacked`` (a copy of the first prototype whose tensors carry that extra dim; do
    not call it directly). ``forward`` evaluates all M prototypes on the same observations at once,
    with no Python loop over prototypes:

    * ``backend="stacked"``: the prototype class's own ``forward_stacked`` (batched matrix
      products for :class:`~torchrl_flair.modules.prototypes.GaussianMLPPrototype`);
    * ``backend="vmap"``: :func:`torch.vmap` of :func:`torch.func.functional_call` over the
      stacked tensors, for any prototype that follows the contract of
      :mod:`torchrl_flair.modules.prototypes`;
    * ``backend="loop"``: a Python loop over the M prototypes (a reference for tests and
      benchmarks, not for rollouts);
    * ``backend="auto"`` (default): ``"stacked"`` when the class defines ``forward_stacked``,
      otherwise ``"vmap"``.

    :meth:`add` appends a prototype without changing the others' values, but it replaces the
    stacked ``nn.Parameter`` objects (their leading dim grows), so an optimiser built on
    ``bank.parameters()`` must be rebuilt after it. The usual way to train one prototype is
    ``p = bank.prototype(m)`` (a standalone **copy**), train ``p``, then
    ``bank.set_prototype(m, p)``, which copies its values in place.

    Args:
        prototypes: the initial prototypes (copied; the bank never shares storage with them).
            May be empty if ``template`` is given.

    Keyword Args:
        template: a prototype that fixes the architecture when ``prototypes`` is empty (its values
            are not used). Defaults to the first prototype.
        backend: how to evaluate the M prototypes, see above. Default ``"auto"``.

    Raises:
        ValueError: no prototype and no template, prototypes of different classes, parameter or
            buffer shapes or dtypes, or configuration, or an unknown backend.

    Examples:
        >>> import torch
        >>> from torchrl_flair.modules.policy_bank import PolicyBank
        >>> from torchrl_flair.modules.prototypes import GaussianMLPPrototype
        >>> bank = PolicyBank([GaussianMLPPrototype(4, 1) for _ in range(3)])
        >>> loc, scale = bank(torch.randn(8, 4))
        >>> loc.shape, scale.shape
        (torch.Size([8, 3, 1]), torch.Size([8, 3, 1]))
        >>> bank.add(GaussianMLPPrototype(4, 1))
        3
        >>> policy = bank.prototype(0)  # a standalone copy: train it, then write it back
        >>> bank.set_prototype(0, policy)
        >>> restored = PolicyBank.from_state_dict(GaussianMLPPrototype(4, 1), bank.state_dict())
        >>> len(restored)
        4
    """

    def __init__(
        self,
        prototypes: Iterable[nn.Module] = (),
        *,
        template: nn.Module | None = None,
        backend: Backend = "auto",
    ) -> None:
        super().__init__()
        prototypes = list(prototypes)
        for p in prototypes:
            if not isinstance(p, nn.Module):
                raise TypeError(f"prototypes must be torch.nn.Module, got {type(p).__name__}")
        if template is None:
            if not prototypes:
                raise ValueError("PolicyBank needs at least one prototype or a template")
            template = prototypes[0]
        if not isinstance(template, nn.Module):
            raise TypeError(f"template must be a torch.nn.Module, got {type(template).__name__}")
        if backend not in _BACKENDS:
            raise ValueError(f"backend must be one of {_BACKENDS}, got {backend!r}")
        if backend == "stacked" and not hasattr(template, "forward_stacked"):
            raise ValueError(
                f"backend='stacked' needs {type(template).__name__}.forward_stacked; use 'vmap'"
            )
        self.backend: str = backend
        self._class = type(template)
        self._signature = _signature(template)
        self._config = _config(template)
        if not self._signature:
            raise ValueError("a prototype needs at least one parameter or buffer to be stacked")
        self._param_names = [n for n, _ in template.named_parameters(remove_duplicate=False)]
        self._buffer_names = [n for n, _ in template.named_buffers(remove_duplicate=False)]
        memo = {id(t): t for t in _tensors(template).values()}  # do not copy the values
        stacked = copy.deepcopy(template, memo)
        for name, t in _tensors(template).items():
            empty = t.detach().new_empty((0, *t.shape))
            is_param = name in self._param_names
            value = nn.Parameter(empty, requires_grad=t.requires_grad) if is_param else empty
            _set_tensor(stacked, name, value, parameter=is_param)
        self.stacked = stacked
        # (name, owner submodule, leaf name, is_param): the owners never change, only the tensors
        # they hold, so stacked_tensors() needs no module traversal (it runs at every step).
        self._slots = [
            (name, *self._owner(name), name in self._param_names) for name in self._signature
        ]
        for p in prototypes:
            self.add(p)

    def _owner(self, name: str) -> tuple[nn.Module, str]:
        owner_name, _, leaf = name.rpartition(".")
        return (self.stacked.get_submodule(owner_name) if owner_name else self.stacked), leaf

    # ------------------------------------------------------------------ structure
    def __len__(self) -> int:
        return self.num_prototypes

    @property
    def num_prototypes(self) -> int:
        """M, the number of prototypes in the bank."""
        _, owner, leaf, is_param = self._slots[0]
        return (owner._parameters if is_param else owner._buffers)[leaf].shape[0]

    def stacked_tensors(self) -> dict[str, Tensor]:
        """The stacked parameters and buffers, ``{name: Tensor[M, *shape]}`` (no copies)."""
        return {
            name: (owner._parameters if is_param else owner._buffers)[leaf]
            for name, owner, leaf, is_param in self._slots
        }

    def check_compatible(self, prototype: nn.Module) -> None:
        """Raises ``ValueError`` unless ``prototype`` can live in this bank.

        Args:
            prototype: a candidate prototype.

        Raises:
            ValueError: another class, other parameter/buffer names, shapes or dtypes, or other
                plain-Python configuration (e.g. another ``hidden`` or ``min_std``).
        """
        if type(prototype) is not self._class:
            raise ValueError(
                f"the bank holds {self._class.__name__} prototypes, got {type(prototype).__name__}"
            )
        sig = _signature(prototype)
        if sig != self._signature:
            diff = sorted(set(sig.items()) ^ set(self._signature.items()), key=str)
            raise ValueError(f"prototype tensors differ from the bank's: {diff}")
        if _config(prototype) != self._config:
            raise ValueError(
                f"prototype configuration differs from the bank's: got {_config(prototype)}, "
                f"expected {self._config}"
            )

    # ------------------------------------------------------------------ editing
    @torch.no_grad()
    def add(self, prototype: nn.Module) -> int:
        """Appends a copy of ``prototype``; the values of the others are unchanged.

        Args:
            prototype: a prototype compatible with the bank (see :meth:`check_compatible`).

        Returns:
            The new prototype's index m (the old M).
        """
        self.check_compatible(prototype)
        index = self.num_prototypes
        new = _tensors(prototype)
        for name, old in self.stacked_tensors().items():
            value = torch.cat([old, new[name].detach().to(old).unsqueeze(0)], 0)
            is_param = name in self._param_names
            if is_param:
                value = nn.Parameter(value, requires_grad=old.requires_grad)
            _set_tensor(self.stacked, name, value, parameter=is_param)
        return index

    def _index(self, m: int) -> int:
        num = self.num_prototypes
        if not isinstance(m, int) or isinstance(m, bool) or not -num <= m < num:
            raise IndexError(f"prototype index {m!r} out of range for a bank of {num}")
        return m % num

    def prototype(self, m: int) -> nn.Module:
        """A standalone **copy** of prototype m (own parameters, same device, dtype and mode).

        Editing the copy does not change the bank; write it back with :meth:`set_prototype`.

        Args:
            m: the prototype index (negative counts from the end).

        Returns:
            A module of the prototypes' class.
        """
        m = self._index(m)
        stacked = self.stacked_tensors()
        memo = {id(t): t for t in stacked.values()}
        module = copy.deepcopy(self.stacked, memo)
        for name, t in stacked.items():
            is_param = name in self._param_names
            value = t[m].detach().clone()
            if is_param:
                value = nn.Parameter(value, requires_grad=t.requires_grad)
            _set_tensor(module, name, value, parameter=is_param)
        return module

    @torch.no_grad()
    def set_prototype(self, m: int, prototype: nn.Module) -> None:
        """Copies the parameters and buffers of ``prototype`` into slot m, in place.

        The bank's ``nn.Parameter`` objects are kept, so optimisers on the bank stay valid.

        Args:
            m: the prototype index.
            prototype: a compatible prototype (e.g. ``bank.prototype(m)`` after training).
        """
        m = self._index(m)
        self.check_compatible(prototype)
        new = _tensors(prototype)
        for name, t in self.stacked_tensors().items():
            t[m].copy_(new[name])

    @classmethod
    def from_state_dict(
        cls,
        template: nn.Module,
        state_dict: Mapping[str, Tensor],
        *,
        backend: Backend = "auto",
        strict: bool = True,
    ) -> PolicyBank:
        """Rebuilds a bank with the right M from :meth:`state_dict` output.

        Args:
            template: any prototype of the bank's architecture (its values are not used).
            state_dict: a bank's ``state_dict()`` (keys ``"stacked.<name>"``, values ``[M, ...]``).

        Keyword Args:
            backend: see :class:`PolicyBank`.
            strict: passed to :meth:`~torch.nn.Module.load_state_dict`.

        Returns:
            A bank holding the M prototypes of ``state_dict``.

        Raises:
            ValueError: no stacked tensors in ``state_dict`` or inconsistent leading dims.
        """
        sizes = {v.shape[0] for k, v in state_dict.items() if k.startswith(_PREFIX) and v.ndim}
        if len(sizes) != 1:
            raise ValueError(
                f"state_dict has no consistent '{_PREFIX}*' tensors (leading dims {sorted(sizes)})"
            )
        # M copies of the template, then the saved values: non-persistent buffers (absent from
        # state dicts) keep the template's values rather than uninitialised memory
        bank = cls([template] * sizes.pop(), template=template, backend=backend)
        bank.load_state_dict(state_dict, strict=strict)
        return bank

    # ------------------------------------------------------------------ evaluation
    def forward(self, observation: Tensor) -> tuple[Tensor, Tensor]:
        """Evaluates all M prototypes on ``observation``.

        Args:
            observation: ``[..., d]``.

        Returns:
            ``(loc, scale)``, each ``[..., M, a]``: prototype m's Gaussian is
            ``N(loc[..., m, :], diag(scale[..., m, :]²))``. ``scale`` may be an expanded view.

        Raises:
            ValueError: the bank is empty.
        """
        if self.num_prototypes == 0:
            raise ValueError("the PolicyBank is empty: add a prototype first")
        backend = self.backend
        if backend == "auto":
            backend = "stacked" if hasattr(self.stacked, "forward_stacked") else "vmap"
        if backend == "stacked":
            return self.stacked.forward_stacked(observation)
        tensors = self.stacked_tensors()
        if backend == "vmap":

            def one(params: dict[str, Tensor], obs: Tensor) -> tuple[Tensor, Tensor]:
                return functional_call(self.stacked, params, (obs,))

            loc, scale = torch.vmap(one, in_dims=(0, None))(tensors, observation)
            return loc.movedim(0, -2), scale.movedim(0, -2)
        outs = [
            functional_call(self.stacked, {k: v[m] for k, v in tensors.items()}, (observation,))
            for m in range(self.num_prototypes)
        ]
        return torch.stack([o[0] for o in outs], -2), torch.stack([o[1] for o in outs], -2)

    def extra_repr(self) -> str:
        return f"num_prototypes={self.num_prototypes}, backend={self.backend!r}"
