"""The joint action fit: weights with refined prototype copies (torchrl_flair.mixture.joint_fit)."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_flair.mixture import JointFitConfig, fit_mixture_weights, joint_mixture_fit
from torchrl_flair.modules import PolicyBank

STD = 0.3


class BumpPrototype(nn.Module):
    """``μ(s) = level + bump · exp(-s² / 0.1)``: the bump acts only near s = 0, between the
    anchors' states (|s| >= 1), as a learned prototype's extrapolation error would."""

    def __init__(self, level: float, bump: float = 0.0) -> None:
        super().__init__()
        self.level = nn.Parameter(torch.tensor([level]))
        self.bump = nn.Parameter(torch.tensor([bump]))
        self.log_std = nn.Parameter(torch.tensor([math.log(STD)]))

    def forward(self, obs):
        loc = self.level + self.bump * torch.exp(-obs.square() / 0.1)
        return loc, self.log_std.exp().expand_as(loc)


def demo(states, mean_fn, std, gen):
    obs = states.reshape(1, -1, 1)
    act = mean_fn(obs) + std * torch.randn(obs.shape, generator=gen)
    return TensorDict({"observation": obs, "action": act}, batch_size=[1, obs.shape[1]])


def mixture_demo(w, gen, n=3000):
    """Actions by the action rule ``Σ w_m a_m`` of the *true* prototypes (levels +1, -1)."""
    s = torch.rand(n, generator=gen) - 0.5  # between the anchors
    mean = lambda o: w[0] * 1.0 + w[1] * (-1.0) + 0 * o  # noqa: E731
    return demo(s, mean, STD * math.sqrt(w[0] ** 2 + w[1] ** 2), gen)


@pytest.fixture
def setup():
    gen = torch.Generator().manual_seed(0)
    anchors = [
        demo(-1.0 - torch.rand(2000, generator=gen), lambda o: 1.0 + 0 * o, STD, gen),
        demo(1.0 + torch.rand(2000, generator=gen), lambda o: -1.0 + 0 * o, STD, gen),
    ]
    # the learned prototypes: right where they were learned, off by up to 1 in between
    bank = PolicyBank([BumpPrototype(1.0, 0.0), BumpPrototype(-1.0, 1.0)])
    earlier = [(mixture_demo([0.8, 0.2], gen), torch.tensor([0.5, 0.5]))]
    return bank, anchors, earlier, mixture_demo([0.3, 0.7], gen)


CFG = JointFitConfig(steps=800, lr=0.02, batch=512)


def test_joint_fit_corrects_the_extrapolation_the_weights_fit_cannot(setup):
    bank, anchors, earlier, new = setup
    truth = torch.tensor([0.3, 0.7])
    plain = fit_mixture_weights(new, bank, steps=500).weights
    fit = joint_mixture_fit(new, bank, anchors, earlier, config=CFG)
    assert (plain - truth).abs().sum() > 0.3  # the bump misleads the weights-only fit
    assert (fit.weights - truth).abs().sum() < 0.1
    assert (fit.mixture_weights[0] - torch.tensor([0.8, 0.2])).abs().sum() < 0.1
    assert fit.log_likelihood > fit.uniform_log_likelihood and fit.steps == CFG.steps


def test_the_bank_is_untouched_and_the_fit_is_deterministic(setup):
    bank, anchors, earlier, new = setup
    before = {k: v.clone() for k, v in bank.state_dict().items()}
    grads = [p.requires_grad for p in bank.parameters()]
    a = joint_mixture_fit(new, bank, anchors, earlier, config=CFG, seed=4)
    b = joint_mixture_fit(new, bank, anchors, earlier, config=CFG, seed=4)
    assert all(torch.equal(before[k], v) for k, v in bank.state_dict().items())
    assert [p.requires_grad for p in bank.parameters()] == grads
    assert torch.equal(a.weights, b.weights)
    assert math.isclose(float(a.weights.sum()), 1.0, abs_tol=1e-6)


def test_an_earlier_mixture_keeps_zero_weight_on_later_strategies(setup):
    bank, anchors, _, new = setup
    three = PolicyBank([*(bank.prototype(m) for m in range(2)), BumpPrototype(0.0)])
    gen = torch.Generator().manual_seed(1)
    anchors3 = [*anchors, demo(torch.rand(500, generator=gen) * 5, lambda o: 0 * o, STD, gen)]
    earlier = [(mixture_demo([0.8, 0.2], gen), torch.tensor([0.5, 0.5]))]  # from M = 2
    fit = joint_mixture_fit(new, three, anchors3, earlier, config=JointFitConfig(steps=20))
    assert fit.weights.shape == (3,) and float(fit.mixture_weights[0][2]) == 0.0


def test_max_mixtures_keeps_the_most_recent(setup):
    bank, anchors, earlier, new = setup
    fit = joint_mixture_fit(new, bank, anchors, earlier * 3,
                            config=JointFitConfig(steps=5, max_mixtures=2))  # fmt: skip
    assert len(fit.mixture_weights) == 2
    none = joint_mixture_fit(
        new, bank, anchors, earlier, config=JointFitConfig(steps=5, max_mixtures=0)
    )
    assert none.mixture_weights == []


def test_one_prototype_needs_no_fit(setup):
    bank, anchors, _, new = setup
    one = PolicyBank([bank.prototype(0)])
    fit = joint_mixture_fit(new, one, anchors[:1])
    assert fit.weights.tolist() == [1.0] and fit.steps == 0


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda b, a, e, n: (n, b, a[:1], e), "one anchor demonstration per prototype"),
        (lambda b, a, e, n: (n, b, a, [(e[0][0], torch.tensor([0.9, 0.9]))]), "simplex"),
        (lambda b, a, e, n: (n, b, a, [(e[0][0], torch.ones(3) / 3)]), "<= 2 weights"),
        (lambda b, a, e, n: (n.set("action", n["action"] * float("nan")), b, a, e), "NaN"),
        (lambda b, a, e, n: (n.exclude("action"), b, a, e), "no 'action' entry"),
        (
            lambda b, a, e, n: (
                n,
                b,
                [a[0], a[1].set("action", a[1]["action"].expand(1, -1, 2))],
                e,
            ),
            "an anchor's actions have size 2",
        ),
    ],
)
def test_bad_inputs_are_refused(setup, change, match):
    args = change(*setup)
    with pytest.raises((ValueError, KeyError), match=match):
        joint_mixture_fit(*args, config=JointFitConfig(steps=2))


@pytest.mark.parametrize(
    "kw", [{"steps": 0}, {"lr": 0.0}, {"weight_lr": float("nan")}, {"batch": 1.5}, {"anchor": -1}]
)
def test_config_is_checked(kw):
    with pytest.raises(ValueError, match="JointFitConfig"):
        JointFitConfig(**kw)
    with pytest.raises(ValueError, match="unknown JointFitConfig keys"):
        JointFitConfig.from_dict({"stepz": 1})
