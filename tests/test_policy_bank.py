"""Prototype contract, ``GaussianMLPPrototype`` and ``PolicyBank``."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from torchrl_flair.modules.policy_bank import PolicyBank
from torchrl_flair.modules.prototypes import GaussianMLPPrototype

BACKENDS = ("auto", "stacked", "vmap", "loop")


class LinearGainPrototype(nn.Module):
    """A scripted-expert-like prototype: buffers only, no ``forward_stacked`` (vmap path)."""

    def __init__(self, obs_dim: int, act_dim: int, seed: int) -> None:
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.register_buffer("gain", torch.randn(act_dim, obs_dim, generator=g))
        self.register_buffer("log_std", torch.randn(act_dim, generator=g) * 0.1)
        self.limit = 2.0

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = torch.tanh(observation @ self.gain.T) * self.limit
        return loc, self.log_std.exp().expand_as(loc)


def _loop(prototypes, obs):
    outs = [p(obs) for p in prototypes]
    return torch.stack([o[0] for o in outs], -2), torch.stack([o[1] for o in outs], -2)


def _randomise(module: nn.Module) -> nn.Module:
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn_like(p) * 0.3)
    return module


def _protos(m=4, obs_dim=5, act_dim=2, hidden=(32, 32)):
    return [_randomise(GaussianMLPPrototype(obs_dim, act_dim, hidden)) for _ in range(m)]


# ---------------------------------------------------------------------- the prototype
class TestGaussianMLPPrototype:
    def test_shapes_and_initial_std(self):
        policy = GaussianMLPPrototype(4, 3)
        loc, scale = policy(torch.randn(2, 7, 4))
        assert loc.shape == scale.shape == (2, 7, 3)
        torch.testing.assert_close(scale, torch.ones(2, 7, 3))
        assert [type(m) for m in policy.mean_net] == [nn.Linear, nn.Tanh] * 2 + [nn.Linear]
        assert all(torch.all(m.bias == 0) for m in policy.mean_net if isinstance(m, nn.Linear))

    def test_min_std_floor_and_linear(self):
        policy = GaussianMLPPrototype(4, 1, hidden=(), init_log_std=-50.0)
        assert len(policy.mean_net) == 1
        _, scale = policy(torch.zeros(4))
        torch.testing.assert_close(scale, torch.full((1,), 1e-6))

    def test_gradients_reach_log_std(self):
        policy = GaussianMLPPrototype(4, 2)
        loc, scale = policy(torch.randn(3, 4))
        (loc.sum() + scale.sum()).backward()
        assert policy.log_std.grad is not None and policy.mean_net[0].weight.grad is not None

    @pytest.mark.parametrize(
        "kwargs",
        [
            {"obs_dim": 0, "act_dim": 1},
            {"obs_dim": 2, "act_dim": 1, "hidden": (0,)},
            {"obs_dim": 2, "act_dim": 1, "min_std": 0.0},
            {"obs_dim": 2, "act_dim": 1, "init_log_std": math.nan},
        ],
    )
    def test_bad_arguments(self, kwargs):
        with pytest.raises(ValueError):
            GaussianMLPPrototype(**kwargs)


# ---------------------------------------------------------------------- forward
class TestBankForward:
    @pytest.mark.parametrize("backend", BACKENDS)
    @pytest.mark.parametrize("batch", [(), (1,), (9,), (2, 3, 4)])
    def test_matches_per_policy_loop(self, backend, batch):
        protos = _protos()
        bank = PolicyBank(protos, backend=backend)
        obs = torch.randn(*batch, 5)
        loc, scale = bank(obs)
        ref_loc, ref_scale = _loop(protos, obs)
        assert loc.shape == scale.shape == (*batch, 4, 2)
        torch.testing.assert_close(loc, ref_loc, atol=1e-6, rtol=0)
        torch.testing.assert_close(scale, ref_scale, atol=1e-6, rtol=0)

    @pytest.mark.parametrize("hidden", [(), (8,), (16, 8, 4)])
    def test_other_depths(self, hidden):
        protos = _protos(m=3, hidden=hidden)
        obs = torch.randn(11, 5)
        for backend in ("stacked", "vmap"):
            loc, _ = PolicyBank(protos, backend=backend)(obs)
            torch.testing.assert_close(loc, _loop(protos, obs)[0], atol=1e-6, rtol=0)

    @pytest.mark.parametrize("backend", ["auto", "vmap", "loop"])
    def test_generic_prototype_uses_vmap(self, backend):
        protos = [LinearGainPrototype(3, 2, seed) for seed in range(5)]
        bank = PolicyBank(protos, backend=backend)
        obs = torch.randn(6, 3)
        loc, scale = bank(obs)
        ref_loc, ref_scale = _loop(protos, obs)
        torch.testing.assert_close(loc, ref_loc, atol=1e-6, rtol=0)
        torch.testing.assert_close(scale, ref_scale, atol=1e-6, rtol=0)

    def test_stacked_backend_needs_forward_stacked(self):
        with pytest.raises(ValueError, match="forward_stacked"):
            PolicyBank([LinearGainPrototype(3, 2, 0)], backend="stacked")

    def test_gradients_flow_to_stacked_parameters(self):
        bank = PolicyBank(_protos(m=3))
        loc, scale = bank(torch.randn(4, 5))
        (loc[:, 1].sum() + scale.sum()).backward()
        grad = bank.stacked.mean_net[0].weight.grad
        assert grad.shape == (3, 32, 5)
        assert grad[1].abs().sum() > 0 and grad[0].abs().sum() == 0

    def test_functional_swap(self):
        # TorchRL losses and collectors swap parameters in with functional_call / to_module
        from tensordict import TensorDict
        from torch.func import functional_call

        bank = PolicyBank(_protos(m=3))
        obs = torch.randn(4, 5)
        zeros = {k: torch.zeros_like(v) for k, v in bank.state_dict().items()}
        assert functional_call(bank, zeros, (obs,))[0].abs().sum() == 0
        params = TensorDict.from_module(bank)
        with params.apply(torch.zeros_like).to_module(bank):
            assert bank(obs)[0].abs().sum() == 0
        assert bank(obs)[0].abs().sum() > 0

    def test_module_dtype_conversion(self):
        protos = _protos(m=2)
        bank = PolicyBank(protos).double()
        obs = torch.randn(3, 5, dtype=torch.float64)
        torch.testing.assert_close(bank(obs)[0], _loop([p.double() for p in protos], obs)[0])

    def test_float64(self):
        protos = [p.double() for p in _protos(m=2)]
        obs = torch.randn(3, 5, dtype=torch.float64)
        loc, _ = PolicyBank(protos)(obs)
        assert loc.dtype == torch.float64
        torch.testing.assert_close(loc, _loop(protos, obs)[0])


# ---------------------------------------------------------------------- editing
class TestBankEditing:
    def test_add_grows_without_touching_others(self):
        protos = _protos(m=2)
        bank = PolicyBank(protos)
        obs = torch.randn(7, 5)
        before = bank(obs)[0].clone()
        new = _randomise(GaussianMLPPrototype(5, 2))
        assert bank.add(new) == 2 and len(bank) == bank.num_prototypes == 3
        loc, _ = bank(obs)
        torch.testing.assert_close(loc[:, :2], before, atol=0, rtol=0)
        torch.testing.assert_close(loc[:, 2], new(obs)[0], atol=1e-6, rtol=0)

    def test_bank_copies_prototypes(self):
        protos = _protos(m=2)
        bank = PolicyBank(protos)
        obs = torch.randn(3, 5)
        before = bank(obs)[0].clone()
        _randomise(protos[0])
        torch.testing.assert_close(bank(obs)[0], before, atol=0, rtol=0)

    @pytest.mark.parametrize(
        "other",
        [
            lambda: GaussianMLPPrototype(5, 2, hidden=(16, 16)),
            lambda: GaussianMLPPrototype(6, 2),
            lambda: GaussianMLPPrototype(5, 2, min_std=1e-3),
            lambda: GaussianMLPPrototype(5, 2).double(),
            lambda: LinearGainPrototype(5, 2, 0),
        ],
        ids=["hidden", "obs_dim", "config", "dtype", "class"],
    )
    def test_add_incompatible_raises(self, other):
        bank = PolicyBank(_protos(m=1))
        with pytest.raises(ValueError):
            bank.add(other())
        assert len(bank) == 1

    def test_prototype_is_a_copy_and_set_prototype_writes_back(self):
        bank = PolicyBank(_protos(m=3))
        params_before = [id(p) for p in bank.parameters()]
        obs = torch.randn(10, 5)
        copy = bank.prototype(1)
        assert isinstance(copy, GaussianMLPPrototype)
        torch.testing.assert_close(copy(obs)[0], bank(obs)[0][:, 1], atol=1e-6, rtol=0)
        # train the copy a little: the bank does not change until written back
        optim = torch.optim.SGD(copy.parameters(), lr=0.1)
        before = bank(obs)[0].detach().clone()
        for _ in range(3):
            optim.zero_grad()
            loc, scale = copy(obs)
            (loc.square().sum() + scale.sum()).backward()
            optim.step()
        torch.testing.assert_close(bank(obs)[0], before, atol=0, rtol=0)
        bank.set_prototype(1, copy)
        loc, scale = bank(obs)
        torch.testing.assert_close(loc[:, 1], copy(obs)[0], atol=1e-6, rtol=0)
        torch.testing.assert_close(scale[:, 1], copy(obs)[1], atol=1e-6, rtol=0)
        torch.testing.assert_close(loc[:, [0, 2]], before[:, [0, 2]], atol=0, rtol=0)
        assert [id(p) for p in bank.parameters()] == params_before

    def test_prototype_copy_of_generic_class(self):
        protos = [LinearGainPrototype(3, 2, seed) for seed in range(3)]
        bank = PolicyBank(protos)
        copy = bank.prototype(-1)
        assert torch.equal(copy.gain, protos[2].gain) and copy.gain is not bank.stacked.gain
        copy.gain.zero_()
        assert bank.stacked.gain[2].abs().sum() > 0

    def test_bad_index(self):
        bank = PolicyBank(_protos(m=2))
        for m in (2, -3, 1.0, True):
            with pytest.raises(IndexError):
                bank.prototype(m)

    def test_empty_bank_from_template(self):
        bank = PolicyBank(template=GaussianMLPPrototype(5, 2))
        assert len(bank) == 0
        with pytest.raises(ValueError, match="empty"):
            bank(torch.randn(5))
        proto = _randomise(GaussianMLPPrototype(5, 2))
        assert bank.add(proto) == 0
        torch.testing.assert_close(bank(torch.ones(5))[0][0], proto(torch.ones(5))[0])

    def test_constructor_errors(self):
        with pytest.raises(ValueError, match="at least one"):
            PolicyBank([])
        with pytest.raises(ValueError, match="backend"):
            PolicyBank(_protos(m=1), backend="bmm")
        with pytest.raises(TypeError):
            PolicyBank([object()])
        with pytest.raises(ValueError, match="classes|holds"):
            PolicyBank([GaussianMLPPrototype(3, 2), LinearGainPrototype(3, 2, 0)])


# ---------------------------------------------------------------------- state dict
class TestBankStateDict:
    def test_round_trip_same_size(self):
        bank = PolicyBank(_protos(m=3))
        other = PolicyBank(_protos(m=3))
        other.load_state_dict(bank.state_dict())
        obs = torch.randn(4, 5)
        for a, b in zip(bank(obs), other(obs)):
            torch.testing.assert_close(a, b, atol=0, rtol=0)

    def test_keys_are_stacked(self):
        sd = PolicyBank(_protos(m=3)).state_dict()
        assert set(sd) == {
            "stacked.log_std",
            *(f"stacked.mean_net.{i}.{n}" for i in (0, 2, 4) for n in ("weight", "bias")),
        }
        assert sd["stacked.mean_net.0.weight"].shape == (3, 32, 5)

    def test_from_state_dict_rebuilds_size(self):
        bank = PolicyBank(_protos(m=5))
        restored = PolicyBank.from_state_dict(GaussianMLPPrototype(5, 2), bank.state_dict())
        assert len(restored) == 5
        obs = torch.randn(4, 5)
        torch.testing.assert_close(restored(obs)[0], bank(obs)[0], atol=0, rtol=0)
        # and it can keep growing
        restored.add(GaussianMLPPrototype(5, 2))
        assert len(restored) == 6

    def test_from_state_dict_generic(self):
        bank = PolicyBank([LinearGainPrototype(3, 2, s) for s in range(4)])
        restored = PolicyBank.from_state_dict(LinearGainPrototype(3, 2, 9), bank.state_dict())
        obs = torch.randn(2, 3)
        torch.testing.assert_close(restored(obs)[0], bank(obs)[0], atol=0, rtol=0)

    def test_from_state_dict_keeps_non_persistent_buffers(self):
        class WithOffset(LinearGainPrototype):
            def __init__(self, seed: int) -> None:
                super().__init__(3, 2, seed)
                self.register_buffer("offset", torch.full((2,), 0.5), persistent=False)

            def forward(self, observation):
                loc, scale = super().forward(observation)
                return loc + self.offset, scale

        bank = PolicyBank([WithOffset(s) for s in range(3)])
        assert "stacked.offset" not in bank.state_dict()
        restored = PolicyBank.from_state_dict(WithOffset(7), bank.state_dict())
        obs = torch.randn(2, 3)
        torch.testing.assert_close(restored(obs)[0], bank(obs)[0], atol=0, rtol=0)

    def test_wrong_size_and_bad_state_dict(self):
        small = PolicyBank(_protos(m=2))
        with pytest.raises(RuntimeError, match="size mismatch"):
            small.load_state_dict(PolicyBank(_protos(m=3)).state_dict())
        with pytest.raises(ValueError, match="consistent"):
            PolicyBank.from_state_dict(GaussianMLPPrototype(5, 2), {})
        with pytest.raises(RuntimeError):
            PolicyBank.from_state_dict(
                GaussianMLPPrototype(5, 2, hidden=(8,)), PolicyBank(_protos(m=2)).state_dict()
            )
