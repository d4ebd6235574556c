"""make_env: registry, specs (unbatched and batched), protocols, auto-reset, seeding."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_flair.envs import UnknownEnvError, list_envs, make_env

REQUIRED = {
    "InvertedPendulum": (4, 1, 1000),
    "LunarLanderContinuous": (8, 2, 500),
    "BipedalWalker": (24, 4, 1000),
    "dmc/cartpole-balance": (5, 1, 1000),
    "dmc/cartpole-swingup": (5, 1, 1000),
    "dmc/point_mass-easy": (4, 2, 1000),
}


def test_list_envs_has_required_names():
    assert set(REQUIRED) <= set(list_envs())


@pytest.mark.parametrize("name", sorted(REQUIRED))
@pytest.mark.parametrize("num_envs", [1, 4])
def test_check_env_specs(name, num_envs):
    env = make_env(name, num_envs=num_envs, seed=0)
    try:
        check_env_specs(env, seed=0)
        obs_dim, act_dim, horizon = REQUIRED[name]
        bs = () if num_envs == 1 else (num_envs,)
        assert tuple(env.batch_size) == bs
        assert env.observation_spec["observation"].shape == (*bs, obs_dim)
        assert env.observation_spec["observation"].dtype == torch.float32
        assert env.action_spec.shape == (*bs, act_dim)
        assert env.horizon == horizon
    finally:
        env.close()


def test_unknown_env_lists_known_names():
    with pytest.raises(UnknownEnvError) as err:
        make_env("InvertedPendulm")
    msg = str(err.value)
    assert "InvertedPendulm" in msg and "Did you mean 'InvertedPendulum'" in msg
    for name in REQUIRED:
        assert name in msg


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_envs"):
        make_env("InvertedPendulum", num_envs=0)
    with pytest.raises(ValueError, match="protocol"):
        make_env("InvertedPendulum", protocol="standard")
    with pytest.raises(ValueError, match="protocol"):
        make_env("LunarLanderContinuous", protocol="nope")
    with pytest.raises(TypeError):
        make_env("InvertedPendulum", bogus_option=1)


def test_any_dmc_suite_task():
    env = make_env("dmc/reacher-easy", seed=0)
    check_env_specs(env)


def test_inverted_pendulum_reference_protocol():
    """1000 steps, no early done even when the pole falls, reward = -|pole angle|."""
    env = make_env("InvertedPendulum", num_envs=2, seed=0)
    # full force to one side: the pole falls, and the episode still runs 1000 steps
    td = env.rollout(
        1000, lambda td: td.set("action", torch.full((2, 1), 3.0)), break_when_any_done=False
    )
    assert td.shape == (2, 1000)
    done = td["next", "done"].squeeze(-1)
    assert not done[:, :-1].any() and done[:, -1].all()
    assert not td["next", "terminated"].any()
    assert td["next", "truncated"][:, -1].all()
    angle = td["next", "observation"][..., 1]
    assert angle.abs().max() > 0.5  # it really fell
    torch.testing.assert_close(td["next", "reward"].squeeze(-1), -angle.abs())
    # reset noise U(+-0.01) as the reference
    first = td["observation"][:, 0]
    assert first.abs().max() <= 0.01 + 1e-6


def test_inverted_pendulum_matches_gymnasium_reference_env():
    """The batched raw-MjData sim steps exactly like the gymnasium reference env."""
    import flair_envs  # noqa: F401

    genv = gym.make("flair_envs/InvertedPendulumRef-v0")
    obs0, _ = genv.reset(seed=1)
    env = make_env("InvertedPendulum", seed=0)
    td = env.reset()
    # put the batched sim in the gymnasium env's initial state
    d = env.sim.datas[0]
    d.qpos[:] = obs0[:2]
    d.qvel[:] = obs0[2:]
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-3, 3, size=1).astype(np.float32)
        o, r, term, trunc, _ = genv.step(a)
        td["action"] = torch.as_tensor(a)
        out = env.step(td)["next"]
        np.testing.assert_allclose(out["observation"].numpy(), o, rtol=1e-5, atol=1e-6)
        assert out["reward"].item() == pytest.approx(r, abs=1e-6)
        assert not term and not trunc
        td = out.clone()
    genv.close()


@pytest.mark.parametrize("name", ["LunarLanderContinuous", "BipedalWalker"])
def test_box2d_protocols(name):
    """standard stops at termination; reference steps exactly T and ignores it."""
    horizon = 200
    std = make_env(name, seed=0, horizon=horizon)
    td = std.rollout(horizon, break_when_any_done=True)  # random actions crash quickly
    assert td["next", "terminated"].any() and td.shape[0] < horizon
    ref = make_env(name, seed=0, horizon=horizon, protocol="reference")
    td = ref.rollout(horizon, break_when_any_done=False)
    assert td.shape[0] == horizon
    assert not td["next", "terminated"].any()
    assert not td["next", "done"][:-1].any() and td["next", "done"][-1].all()


def test_batched_auto_reset_is_per_env():
    """Envs that end are reset alone; others keep going; step counters restart."""
    env = make_env("LunarLanderContinuous", num_envs=8, seed=0, horizon=60)
    td = env.rollout(150, break_when_any_done=False)
    assert td.shape == (8, 150)
    done = td["next", "done"].squeeze(-1)
    steps = td["next", "step_count"].squeeze(-1)
    assert done.any()
    # after a done, the next step's observation is a fresh reset state (step_count restarts)
    b, t = (done[:, :-1]).nonzero()[0].tolist()
    assert td["step_count"][b, t + 1].item() == 0
    assert steps[b, t + 1].item() == 1
    # an env never runs past the horizon
    assert steps.max().item() <= 60


@pytest.mark.parametrize(
    "name", ["InvertedPendulum", "LunarLanderContinuous", "dmc/cartpole-swingup"]
)
def test_seeding_is_reproducible(name):
    def run(seed):
        env = make_env(name, num_envs=3, seed=seed)
        torch.manual_seed(0)
        return env.rollout(30, break_when_any_done=False)["next", "observation"]

    a, b, c = run(5), run(5), run(6)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_env_i_does_not_depend_on_batch_size():
    small = make_env("InvertedPendulum", num_envs=2, seed=3).reset()["observation"]
    big = make_env("InvertedPendulum", num_envs=5, seed=3).reset()["observation"]
    assert torch.equal(small, big[:2])


def test_actions_are_clipped():
    env = make_env("InvertedPendulum", num_envs=2, seed=0)
    td = env.reset()
    for d in env.sim.datas:  # same state in both envs
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
    td["action"] = torch.tensor([[100.0], [3.0]])
    out = env.step(td)["next", "observation"]
    assert torch.allclose(out[0], out[1])
