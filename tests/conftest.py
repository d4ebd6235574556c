"""Shared test set-up: one torch thread (small-MLP work is much slower with two), quiet logs,
and the fixtures several test modules use (InvertedPendulum demonstrations, a tiny AIRL
config)."""

import os

os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed_everything():
    torch.manual_seed(0)
    yield


def _ip_demo(*, num_envs: int, repeats: int, horizon: int):
    """One InvertedPendulum demonstration ``[repeats, horizon]`` of expert style 1 of 2."""
    from flair_envs.experts import expert_actor, inverted_pendulum_styles

    from torchrl_flair.data import DemonstrationSet
    from torchrl_flair.envs import make_env

    env = make_env("InvertedPendulum", num_envs=num_envs, seed=1)
    actor = expert_actor(inverted_pendulum_styles(2)[1])
    return DemonstrationSet.record(env, [actor], repeats=repeats, horizon=horizon)[0]


@pytest.fixture(scope="module")
def demo():
    """The AIRL tests' demonstration: ``[3, 40]``, recorded after ``torch.manual_seed(0)``."""
    torch.manual_seed(0)
    return _ip_demo(num_envs=3, repeats=3, horizon=40)


@pytest.fixture(scope="module")
def short_demo():
    """A ``[2, 20]`` demonstration for the device / custom-env tests (not reseeded)."""
    return _ip_demo(num_envs=2, repeats=2, horizon=20)


@pytest.fixture
def tiny_config():
    """A factory of AIRL configs that train in seconds: ``tiny_config(**overrides)``."""
    from torchrl_flair.training import AIRLConfig, PPOConfig

    def make(**kw):
        base = dict(
            iterations=2,
            eval_every=1,
            eval_episodes=2,
            checkpoint_every=1,
            disc_steps=2,
            fusion_capacity=500,
            ppo=PPOConfig(num_envs=2, epochs=2, minibatch_size=40),
        )
        base.update(kw)
        return AIRLConfig(**base)

    return make


def leaf_keys(node: dict, prefix: str = "") -> list[str]:
    """The dotted leaf keys of a recipe config mapping (``hydra`` and ``defaults`` left out):
    what a recipe's ``--help`` must describe."""
    keys = []
    for key, value in node.items():
        if key in ("hydra", "defaults"):
            continue
        if isinstance(value, dict):
            keys += leaf_keys(value, f"{prefix}{key}.")
        else:
            keys.append(f"{prefix}{key}")
    return keys
