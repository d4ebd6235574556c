"""DIAYN pieces (discriminator, reward, config) and a tiny smoke run of the trainer and recipe."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from torchrl_flair.data import DemonstrationSet
from torchrl_flair.diayn import (
    DIAYNConfig,
    DIAYNTrainer,
    SkillDiscriminator,
    diayn_reward,
    make_skill_actor,
    skill_rollout,
)

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(
    n_skills=3,
    total_frames=800,
    num_envs=2,
    frames_per_batch=100,
    train_horizon=50,
    init_random_frames=200,
    batch_size=64,
    hidden=[32],
    disc_hidden=[32],
    utd=0.5,
    eval_every=0,
    eval_horizon=30,
    checkpoint_every=400,
)


def test_reward_bounds():
    n = 5
    onehot = torch.eye(n)
    assert torch.allclose(diayn_reward(torch.zeros(n, n), onehot), torch.zeros(n, 1))
    confident = diayn_reward(100 * onehot, onehot)
    assert torch.allclose(confident, torch.full((n, 1), math.log(n)), atol=1e-4)
    assert bool((diayn_reward(-100 * onehot, onehot) < 0).all())


def test_discriminator_normalises_and_checks():
    disc = SkillDiscriminator(2, 3, hidden=(8,), obs_loc=[1.0, 2.0], obs_scale=[2.0, 4.0])
    ref = disc.net(torch.tensor([[0.5, 0.25]]))
    torch.testing.assert_close(disc(torch.tensor([[2.0, 3.0]])), ref)
    with pytest.raises(ValueError, match="n_skills"):
        SkillDiscriminator(2, 1)
    with pytest.raises(ValueError, match="scale > 0"):
        SkillDiscriminator(2, 3, obs_scale=[1.0, 0.0])


def test_discriminator_input_dims_select_coordinates():
    disc = SkillDiscriminator(4, 3, hidden=(8,), obs_scale=[1.0, 2.0, 1.0, 1.0], input_dims=[1, 3])
    obs = torch.tensor([[5.0, 4.0, -7.0, 1.0]])
    torch.testing.assert_close(disc(obs), disc.net(torch.tensor([[2.0, 1.0]])))
    assert "input_dims" not in disc.state_dict()  # from the config; old checkpoints load
    for bad in ([], [0, 0], [4], [-1]):
        with pytest.raises(ValueError, match="input_dims must be distinct indices"):
            SkillDiscriminator(4, 3, input_dims=bad)


def test_config_checks():
    with pytest.raises(ValueError, match="unknown DIAYN config keys"):
        DIAYNConfig.from_dict({"n_skill": 3})
    with pytest.raises(ValueError, match="total_frames"):
        DIAYNConfig.from_dict({"total_frames": 0})
    for path in sorted((ROOT / "recipes/config/diayn").glob("*.yaml")):  # every shipped config
        yaml = OmegaConf.load(path)
        DIAYNConfig.from_dict(OmegaConf.to_container(yaml.diayn, resolve=True))


def _random_batch(n: int = 128, seed: int = 1) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    skill = torch.eye(3)[torch.arange(n) % 3]
    return TensorDict(
        {
            "observation": torch.randn(n, 4, generator=g),
            "skill": skill,
            "action": torch.rand(n, 1, generator=g) * 2 - 1,
            ("next", "observation"): torch.randn(n, 4, generator=g),
            ("next", "skill"): skill,
            ("next", "reward"): torch.randn(n, 1, generator=g),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "step_count"): (torch.arange(n)[:, None] // 3) % 4,
        },
        batch_size=[n],
    )


def _rewards_seen(cfg: DIAYNConfig, updates: int = 1) -> tuple[DIAYNTrainer, list[TensorDict]]:
    """Runs ``updates`` SAC updates on a fixed buffer, returns the batches SAC was given."""
    trainer = DIAYNTrainer("InvertedPendulum", cfg, seed=0, progress=False)
    trainer.buffer.extend(_random_batch())
    seen: list[TensorDict] = []
    loss = trainer.loss
    trainer.loss = lambda b: (seen.append(b.clone()), loss(b))[1]
    torch.manual_seed(5)
    for _ in range(updates):
        trainer._update()
    trainer.loss = loss
    return trainer, seen


def test_obs_penalty_subtracts_weighted_l1_of_next_observation():
    """The stillness penalty changes the SAC reward by exactly -w * sum |s'[dims]|."""
    rewards = {}
    for w in (0.0, 0.7):
        cfg = DIAYNConfig.from_dict(dict(TINY, obs_penalty_dims=[1, 3], obs_penalty_weight=w))
        rewards[w] = _rewards_seen(cfg)[1][0]
    off, on = rewards[0.0], rewards[0.7]
    assert torch.equal(off["next", "observation"], on["next", "observation"])  # same batch
    expected = off["next", "reward"] - 0.7 * on["next", "observation"][:, [1, 3]].abs().sum(
        -1, keepdim=True
    )
    torch.testing.assert_close(on["next", "reward"], expected)
    with pytest.raises(ValueError, match="obs_penalty_dims must be"):
        DIAYNTrainer(
            "InvertedPendulum",
            DIAYNConfig.from_dict(dict(TINY, obs_penalty_dims=[4], obs_penalty_weight=1.0)),
            progress=False,
        )
    with pytest.raises(ValueError, match="needs obs_penalty_dims"):
        DIAYNConfig.from_dict(dict(TINY, obs_penalty_weight=1.0))
    with pytest.raises(ValueError, match="obs_penalty_weight must be finite"):
        DIAYNConfig.from_dict(dict(TINY, obs_penalty_dims=[0], obs_penalty_weight=math.nan))


def test_consistency_penalty_uses_moving_average_per_skill(tmp_path):
    """reward -= w * sum |s'[dims] - mu_z|, mu_z an EMA of skill z's replayed next states."""
    base = dict(TINY, consistency_dims=[0, 2], consistency_ema=0.25)
    _, off = _rewards_seen(DIAYNConfig.from_dict(dict(base, consistency_weight=0.0)), 2)
    trainer, on = _rewards_seen(DIAYNConfig.from_dict(dict(base, consistency_weight=0.5)), 2)
    mu = torch.full((3, 2), math.nan)
    for b_off, b_on in zip(off, on, strict=True):
        assert torch.equal(b_off["next", "observation"], b_on["next", "observation"])
        s = b_on["next", "observation"][:, [0, 2]]
        k = b_on["skill"].argmax(-1)
        for z in range(3):
            if bool((k == z).any()):
                m = s[k == z].mean(0)
                mu[z] = m if bool(torch.isnan(mu[z]).any()) else mu[z] + 0.25 * (m - mu[z])
        expected = b_off["next", "reward"] - 0.5 * (s - mu[k]).abs().sum(-1, keepdim=True)
        torch.testing.assert_close(b_on["next", "reward"], expected)
    torch.testing.assert_close(trainer.centroid, mu)
    ckpt = trainer.save(tmp_path / "ck.pt")
    torch.testing.assert_close(DIAYNTrainer.load(ckpt, progress=False).centroid, mu)
    with pytest.raises(ValueError, match="consistency_ema must be in"):
        DIAYNConfig.from_dict(dict(base, consistency_ema=0.0))
    with pytest.raises(ValueError, match="needs consistency_dims"):
        DIAYNConfig.from_dict(dict(TINY, consistency_weight=1.0))
    with pytest.raises(ValueError, match="consistency_dims must be"):
        DIAYNTrainer(
            "InvertedPendulum",
            DIAYNConfig.from_dict(dict(base, consistency_dims=[0, 7])),
            progress=False,
        )


def test_consistency_by_time_keeps_one_average_per_skill_and_step():
    base = dict(TINY, train_horizon=3, consistency_dims=[1], consistency_ema=1.0)
    cfg = DIAYNConfig.from_dict(dict(base, consistency_weight=2.0, consistency_by_time=True))
    trainer, on = _rewards_seen(cfg)
    _, off = _rewards_seen(DIAYNConfig.from_dict(dict(base, consistency_weight=0.0)))
    b = on[0]
    s, k, t = b["next", "observation"][:, 1], b["skill"].argmax(-1), b["next", "step_count"][:, 0]
    mu = torch.full((3, 4), math.nan)  # rate 1: the batch mean of each (skill, step) cell
    for z in range(3):
        for step in range(4):
            if bool(((k == z) & (t == step)).any()):
                mu[z, step] = s[(k == z) & (t == step)].mean()
    torch.testing.assert_close(trainer.centroid[:, 0], mu.reshape(-1))
    expected = off[0]["next", "reward"] - 2.0 * (s - mu[k, t]).abs()[:, None]
    torch.testing.assert_close(b["next", "reward"], expected)


def test_skill_rollout_keeps_skill():
    from torchrl_flair.envs import make_env

    spec = make_env("InvertedPendulum", num_envs=1, batched=True).action_spec_unbatched
    actor = make_skill_actor(4, 3, spec, hidden=(8,))
    td = skill_rollout("InvertedPendulum", actor, 3, repeats=2, horizon=10, seed=0)
    assert td.shape == (3, 2, 10)
    expected = torch.eye(3)[:, None, None].expand(3, 2, 10, 3)
    assert torch.equal(td["skill"], expected)
    assert torch.equal(td["next", "skill"], expected)
    assert float(td["action"].abs().max()) <= 3.0


def test_trainer_smoke_and_resume(tmp_path):
    cfg = DIAYNConfig.from_dict(dict(TINY))
    ckpt = tmp_path / "ck.pt"
    trainer = DIAYNTrainer(
        "InvertedPendulum",
        cfg,
        seed=0,
        progress=False,
        checkpoint_path=ckpt,
        log_dir=tmp_path / "tb",
    )
    out = trainer.train()
    assert out["frames"] == 800 and out["updates"] == 350  # utd 0.5 from the batch reaching 200
    train = [h for h in trainer.history if "train/r_z" in h]
    assert all(math.isfinite(h["train/r_z"]) and 0 <= h["train/disc_acc"] <= 1 for h in train)
    # the discriminator beats chance (r_z > 0) once skills act differently
    assert sum(h["train/r_z"] for h in train[-5:]) / 5 > 0
    assert any(tmp_path.joinpath("tb").rglob("events*"))
    ev = trainer.evaluate()
    assert 0 <= ev["disc_acc"] <= 1 and ev["return_max"] <= 0  # IP reward is -|angle|
    resumed = DIAYNTrainer.load(ckpt, progress=False)
    assert (resumed.frames, resumed.updates, len(resumed.buffer)) == (800, 350, 800)
    torch.testing.assert_close(resumed.disc.state_dict(), trainer.disc.state_dict())
    resumed.cfg.total_frames = 900
    assert resumed.train()["frames"] == 900


def test_recipe_smoke(tmp_path):
    sys.path.insert(0, str(ROOT / "recipes"))
    import diayn as recipe

    cfg = OmegaConf.load(ROOT / "recipes/config/diayn/inverted_pendulum.yaml")
    cfg.pop("hydra")
    cfg.out_dir, cfg.progress = str(tmp_path / "run"), False
    cfg.diayn = OmegaConf.merge(cfg.diayn, {**TINY, "total_frames": 600})
    cfg.demos.horizon = 40
    result = recipe.run(cfg)
    run = tmp_path / "run"
    for name in ("checkpoint.pt", "policy.safetensors", "policy.json", "result.json"):
        assert (run / name).is_file(), name
    demos = DemonstrationSet.load(run / "demos", env="InvertedPendulum")
    assert len(demos) == 3 and demos[2].batch_size == (3, 40)
    assert bool((demos[2]["strategy"] == 2).all())
    assert json.loads((run / "result.json").read_text())["frames"] == 600
    assert len(result["skills"]["confusion"]) == 3
    again = recipe.run(cfg)  # resumes: nothing left to train
    assert again["frames"] == 600
    assert demos.metadata["actions"] == "sampled"
    cfg.demos.deterministic = True  # mean actions: the same skill and start give the same demo
    cfg.demos.repeats = 2
    det = recipe.run(cfg)
    assert det["frames"] == 600
    mean_demos = DemonstrationSet.load(run / "demos", env="InvertedPendulum")
    assert mean_demos.metadata["actions"] == "mean"
    assert not torch.equal(mean_demos[0]["action"], demos[0]["action"][:2])
    for bad in (1, 4, "2", True):  # refused before any training
        cfg.demos.select = bad
        with pytest.raises(ValueError, match="demos.select must be null or an int"):
            recipe.run(cfg)
    cfg.demos.select = 2  # keep the 2 most separable of the 3 skills, chosen on other rollouts
    picked = recipe.run(cfg)
    chosen = picked["selection"]["skills"]
    assert len(chosen) == 2 and picked["selection"]["seed"] == cfg.demos.select_seed
    two = DemonstrationSet.load(run / "demos", env="InvertedPendulum")
    assert len(two) == 2 and two.metadata["skills"] == chosen
    assert [d["skill"] for d in two.info] == chosen
    assert bool((two[1]["strategy"] == 1).all())  # strategies renumbered 0..count-1
    assert torch.equal(two[1]["action"], mean_demos[chosen[1]]["action"])  # same seed, skill


def test_shipped_ip_diayn_policy_loads():
    from safetensors.torch import load_file

    from torchrl_flair.datasets import dataset_path, load_dataset
    from torchrl_flair.envs import make_env

    folder = dataset_path("ip_diayn")
    spec = make_env("InvertedPendulum", num_envs=1, batched=True).action_spec_unbatched
    actor = make_skill_actor(4, 10, spec, hidden=(64, 64))
    actor.load_state_dict(load_file(str(folder / "policy.safetensors")))
    td = skill_rollout("InvertedPendulum", actor, 10, repeats=1, horizon=50, seed=0)
    assert td.shape == (10, 1, 50)
    demos = load_dataset("ip_diayn")
    balancing = [d for d in demos.info if d["angle_abs_max"] < 0.3]
    assert len(balancing) >= 8  # measured: 8 of 10 skills balance for 1000 steps


def test_shipped_lunar_diayn_policy_reproduces_its_demos():
    """Sampled actions, but seeded: the shipped policy replays the set's first steps."""
    from safetensors.torch import load_file

    from torchrl_flair.datasets import dataset_path, load_dataset, provenance
    from torchrl_flair.envs import make_env

    demos = load_dataset("lunar_diayn")
    assert (demos.env_name, len(demos), demos.horizon) == ("LunarLanderContinuous", 10, 500)
    assert demos.metadata["actions"] == "sampled"
    prov = provenance("lunar_diayn")
    assert prov["env_steps"] == prov["training_frames"] + 10 * 3 * 500
    spec = make_env("LunarLanderContinuous", num_envs=1, batched=True).action_spec_unbatched
    actor = make_skill_actor(8, 10, spec, hidden=(64, 64))
    actor.load_state_dict(load_file(str(dataset_path("lunar_diayn") / "policy.safetensors")))
    td = skill_rollout("LunarLanderContinuous", actor, 10, repeats=3, horizon=60, seed=2000)
    for k, demo in enumerate(demos):
        assert bool((demo["strategy"] == k).all())
        torch.testing.assert_close(td[k]["observation"], demo["observation"][:, :60])


def test_shipped_cartpole_diayn_policy_reproduces_its_demos():
    """Sampled actions, but seeded: the shipped policy replays the set's first steps."""
    from safetensors.torch import load_file

    from torchrl_flair.datasets import dataset_path, load_dataset, provenance
    from torchrl_flair.envs import make_env

    demos = load_dataset("cartpole_diayn")
    assert (demos.env_name, len(demos), demos.horizon) == ("dmc/cartpole-swingup", 10, 1000)
    assert demos.metadata["actions"] == "sampled"
    assert provenance("cartpole_diayn")["heterogeneity"]["ratio"] >= 3
    spec = make_env("dmc/cartpole-swingup", num_envs=1, batched=True).action_spec_unbatched
    actor = make_skill_actor(5, 10, spec, hidden=(64, 64))
    actor.load_state_dict(load_file(str(dataset_path("cartpole_diayn") / "policy.safetensors")))
    td = skill_rollout("dmc/cartpole-swingup", actor, 10, repeats=3, horizon=40, seed=2000)
    for k, demo in enumerate(demos):
        torch.testing.assert_close(td[k]["observation"], demo["observation"][:, :40])
