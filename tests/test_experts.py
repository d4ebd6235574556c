"""Scripted style experts (``flair_envs.experts``): contract, stacking, actor, and behaviour.

The behaviour checks run the real simulators with the exploration noise on (what demonstrations
are drawn with), all styles of a family at once in one batched env, with the experts stacked and
``vmap``-ed: one env per style.
"""

from __future__ import annotations

import copy

import pytest
import torch
from flair_envs.experts import (
    CartpoleSwingupExpert,
    InvertedPendulumExpert,
    LunarLanderExpert,
    ScriptedExpert,
    cartpole_swingup_styles,
    expert_actor,
    inverted_pendulum_styles,
    lunar_lander_styles,
)
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torch.func import functional_call, stack_module_state

from torchrl_flair.envs import make_env

FAMILIES = {
    "InvertedPendulum": inverted_pendulum_styles,
    "LunarLanderContinuous": lunar_lander_styles,
    "dmc/cartpole-swingup": cartpole_swingup_styles,
}


def _observations(expert: ScriptedExpert, *shape: int) -> torch.Tensor:
    obs = torch.randn(*shape, expert.observation_dim)
    if isinstance(expert, LunarLanderExpert):  # leg contacts are 0/1 flags
        obs[..., 6:] = (obs[..., 6:] > 0.5).float()
    if isinstance(expert, CartpoleSwingupExpert):  # (cos, sin) on the unit circle
        obs[..., 1:3] = obs[..., 1:3] / obs[..., 1:3].norm(dim=-1, keepdim=True)
    return obs


def _stacked(experts: list[ScriptedExpert]):
    """``obs [M, d] -> (loc, scale) [M, a]``, expert m on row m, via ``from_modules`` + vmap."""
    params = TensorDict.from_modules(*experts)
    base = copy.deepcopy(experts[0])

    def call(p, obs):
        with p.to_module(base):
            return base(obs)

    return lambda obs: torch.vmap(call)(params, obs)


def _rollout(name: str, experts: list[ScriptedExpert], steps: int, seed: int = 0, **kw):
    """One env per expert, actions sampled from ``N(loc, scale)``."""
    env = make_env(name, num_envs=len(experts), seed=seed, **kw)
    forward = _stacked(experts)

    def policy(td):
        loc, scale = forward(td["observation"])
        td["action"] = loc + scale * torch.randn_like(loc)
        return td

    with torch.no_grad():
        td = env.rollout(steps, policy, break_when_any_done=False)
    env.close()
    return td


# -- contract ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(FAMILIES))
@pytest.mark.parametrize("batch", [(), (7,), (2, 3)])
def test_forward_shapes_bounds_and_purity(name, batch):
    for expert in FAMILIES[name]():
        assert expert.env_name == name
        assert not list(expert.parameters())  # styles are buffers
        obs = _observations(expert, *batch)
        obs_before = obs.clone()
        state_before = {k: v.clone() for k, v in expert.state_dict().items()}
        loc, scale = expert(obs)
        assert loc.shape == scale.shape == (*batch, expert.action_dim)
        assert loc.dtype == scale.dtype == torch.float32
        assert bool((loc >= expert.action_low).all() and (loc <= expert.action_high).all())
        torch.testing.assert_close(scale, expert.std.expand_as(scale))
        torch.testing.assert_close(obs, obs_before)  # inputs untouched
        for k, v in expert.state_dict().items():  # no hidden state
            torch.testing.assert_close(v, state_before[k])
        loc2, _ = expert(obs)
        torch.testing.assert_close(loc, loc2)


@pytest.mark.parametrize("name", list(FAMILIES))
def test_stacked_vmap_equals_loop(name):
    experts = FAMILIES[name]()
    obs = _observations(experts[0], len(experts), 5)  # [M, 5, d]
    loop_loc = torch.stack([e(o)[0] for e, o in zip(experts, obs)])
    loop_scale = torch.stack([e(o)[1] for e, o in zip(experts, obs)])
    loc, scale = _stacked(experts)(obs)
    torch.testing.assert_close(loc, loop_loc)
    torch.testing.assert_close(scale, loop_scale)
    # the torch.func route
    params, buffers = stack_module_state(experts)
    base = copy.deepcopy(experts[0]).to("meta")
    loc_f, scale_f = torch.vmap(lambda p, b, o: functional_call(base, (p, b), (o,)))(
        params, buffers, obs
    )
    torch.testing.assert_close(loc_f, loop_loc)
    torch.testing.assert_close(scale_f, loop_scale)
    # vmap over the observation batch of one expert equals its batched call
    torch.testing.assert_close(torch.vmap(experts[0])(obs[0])[0], experts[0](obs[0])[0])


@pytest.mark.parametrize("name", list(FAMILIES))
def test_styles_share_configuration(name):
    """What a stacking bank compares (public plain attributes, buffer shapes) is equal."""
    experts = FAMILIES[name]()
    plain = (bool, int, float, str, tuple, type(None))

    def config(m):
        return {k: v for k, v in vars(m).items() if not k.startswith("_") and isinstance(v, plain)}

    def shapes(m):
        return {k: (v.shape, v.dtype) for k, v in m.state_dict().items()}

    assert len({e.name for e in experts}) == len(experts)
    for e in experts[1:]:
        assert config(e) == config(experts[0])
        assert shapes(e) == shapes(experts[0])
    styles = [tuple(torch.cat([b.reshape(-1) for b in e.buffers()]).tolist()) for e in experts]
    assert len(set(styles)) == len(experts)


def test_factories_are_seeded():
    for factory, table in (
        (inverted_pendulum_styles, 10),
        (lunar_lander_styles, 10),
        (cartpole_swingup_styles, 6),
    ):
        a, b, c = factory(table + 3, seed=1), factory(table + 3, seed=1), factory(table + 3, 2)
        assert [e.style() for e in a] == [e.style() for e in b]
        assert [e.style() for e in a[:table]] == [e.style() for e in c[:table]]
        assert [e.style() for e in a[table:]] != [e.style() for e in c[table:]]
        assert len(factory(2)) == 2


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="gains"):
        InvertedPendulumExpert(gains="wobbly")
    with pytest.raises(ValueError, match="descend"):
        LunarLanderExpert(y_turn=0.5, y_cross=0.6)
    with pytest.raises(ValueError, match="pad"):
        LunarLanderExpert(x_land=0.3)
    with pytest.raises(ValueError, match="std"):
        CartpoleSwingupExpert(std=0.0)
    with pytest.raises(ValueError, match="observations of size 4"):
        InvertedPendulumExpert()(torch.zeros(3, 5))


# -- actor ------------------------------------------------------------------------------------
def test_actor_samples_scores_and_is_seedable():
    expert = InvertedPendulumExpert(x0=0.2, std=0.5)
    actor = expert_actor(expert)
    obs = torch.randn(64, 4)
    loc, scale = expert(obs)

    def act(seed):
        torch.manual_seed(seed)
        return actor(TensorDict({"observation": obs}, [64]))

    td = act(3)
    torch.testing.assert_close(act(3)["action"], td["action"])
    assert not torch.allclose(act(4)["action"], td["action"])
    assert not torch.allclose(td["action"], loc)
    expected = torch.distributions.Normal(loc, scale).log_prob(td["action"]).sum(-1)
    torch.testing.assert_close(td["action_log_prob"], expected)
    z = (td["action"] - loc) / scale  # the noise really has the expert's std
    assert abs(float(z.std()) - 1.0) < 0.3
    with set_interaction_type(InteractionType.DETERMINISTIC):
        torch.testing.assert_close(actor(TensorDict({"observation": obs}, [64]))["action"], loc)
    det = expert_actor(expert, deterministic_by_default=True)
    torch.testing.assert_close(det(TensorDict({"observation": obs}, [64]))["action"], loc)
    with set_interaction_type(InteractionType.RANDOM):
        assert not torch.allclose(det(TensorDict({"observation": obs}, [64]))["action"], loc)


def test_actor_rollout_is_reproducible():
    actor = expert_actor(LunarLanderExpert(x_turn=0.3))

    def run():
        torch.manual_seed(0)
        env = make_env("LunarLanderContinuous", seed=5)
        with torch.no_grad():
            return env.rollout(40, actor, break_when_any_done=False)

    a, b = run(), run()
    assert a.shape == (40,)
    torch.testing.assert_close(a["action"], b["action"])
    torch.testing.assert_close(a["next", "observation"], b["next", "observation"])


# -- behaviour --------------------------------------------------------------------------------
def test_inverted_pendulum_styles_balance_and_differ():
    experts = inverted_pendulum_styles()
    td = _rollout("InvertedPendulum", experts, 1000)
    obs = td["next", "observation"]  # [10, 1000, 4]
    assert not bool(td["next", "done"][:, :-1].any())
    angle = obs[..., 1].abs()
    assert float(angle.max()) < 0.3, angle.max(1).values  # measured <= 0.15
    assert float(angle.mean()) < 0.05
    assert float(obs[..., 0].abs().max()) < 0.95  # never runs into the rail's end
    x = obs[:, 200:, 0]  # after the move to the set-point
    feats = torch.stack([x.mean(1), x.std(1)], 1)  # where the cart sits, how much it sways
    dist = torch.cdist(feats, feats) + 10 * torch.eye(len(experts))
    assert float(dist.min()) > 0.08, feats  # measured 0.13-0.15 over seeds 0-2


def _episode_returns(td):
    done = td["next", "done"].squeeze(-1)
    before_first_done = (done.cumsum(-1) - done.long()) == 0
    return (td["next", "reward"].squeeze(-1) * before_first_done).sum(-1), before_first_done


def test_lunar_lander_styles_land_and_differ():
    experts = lunar_lander_styles()
    td = _rollout("LunarLanderContinuous", experts, 500)
    ret, alive = _episode_returns(td)
    # measured over 1600 sampled episodes (160 env seeds): 1599 rest on the pad (return >= 131);
    # right-hook once overshot its turn after a strong upward push and left the screen
    assert int((ret > 100).sum()) >= 9, ret
    obs = td["next", "observation"]
    end = alive.sum(1) - 1  # the step the episode ended (at rest)
    rest = obs[torch.arange(len(experts)), end]
    x_land = torch.stack([e.x_land for e in experts])
    landed = ret > 100
    assert float((rest[landed, 0] - x_land[landed]).abs().max()) < 0.15  # measured <= 0.1
    # each style flies its own path: x where it first descends through y = 1.2, ..., 0.4
    levels = torch.tensor([1.2, 1.0, 0.8, 0.6, 0.4])
    below = (obs[..., 1:2] < levels) & alive[..., None]  # [10, T, 5]
    first = below.float().argmax(1)  # [10, 5]
    x_at = torch.gather(obs[..., 0], 1, first)
    dist = torch.cdist(x_at[landed], x_at[landed], p=float("inf"))
    dist = dist + 10 * torch.eye(int(landed.sum()))
    assert float(dist.min()) > 0.05, x_at  # measured >= 0.095 over 30 env seeds


def test_cartpole_styles_swing_up_and_differ():
    experts = cartpole_swingup_styles()
    td = _rollout("dmc/cartpole-swingup", experts, 450)
    obs = td["next", "observation"]  # [6, 450, 5]
    assert bool((obs[:, -50:, 1] > 0.95).all()), obs[:, -50:, 1].min(1).values
    first_swing = torch.sign(obs[:, :60, 0].mean(1))
    direction = torch.stack([e.direction for e in experts])
    torch.testing.assert_close(first_swing, direction)
    names = [e.name for e in experts]
    settled = [i for i, n in enumerate(names) if "gentle" not in n]  # the gentle ones are late
    balance_x = obs[settled, -50:, 0].mean(1)
    position = torch.stack([experts[i].position for i in settled])
    assert float((balance_x - position).abs().max()) < 0.1, balance_x
    up = (obs[..., 1] > 0.95).float().argmax(1)  # first upright step
    assert up[names.index("right-gentle")] > up[names.index("right-fast")] + 50
