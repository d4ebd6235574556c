"""Shipped demonstration sets, their heterogeneity, and ``recipes/make_demos.py``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from torchrl_flair.data import DemonstrationSet
from torchrl_flair.datasets import (
    dataset_path,
    heterogeneity,
    list_datasets,
    load_dataset,
    provenance,
)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
import make_demos  # noqa: E402

EXPECTED = {  # name -> (env, demos, R, T, ground truth)
    "ip_experts": ("InvertedPendulum", 10, 3, 1000, "strategy"),
    "lunar_experts": ("LunarLanderContinuous", 10, 3, 500, "strategy"),
    "ip_mix": ("InvertedPendulum", 100, 1, 1000, "mixture_weights"),
    "ip_test_trajectories": ("InvertedPendulum", 100, 1, 1000, "strategy"),
    "lunar_test_trajectories": ("LunarLanderContinuous", 100, 1, 500, "strategy"),
    "ip_diayn": ("InvertedPendulum", 10, 3, 1000, "strategy"),
}


def _cfg(**overrides):
    cfg = OmegaConf.load(ROOT / "recipes/config/make_demos/default.yaml")
    cfg.pop("hydra")
    for key, value in overrides.items():
        OmegaConf.update(cfg, key, value)
    return cfg


@pytest.fixture(scope="module")
def shipped():
    return {name: load_dataset(name) for name in list_datasets()}


def test_list_and_unknown():
    assert set(EXPECTED) <= set(list_datasets())
    with pytest.raises(KeyError, match="shipped sets"):
        load_dataset("no_such_set")


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_shipped_set_loads(name, shipped):
    env, n, r, t, gt = EXPECTED[name]
    demos = DemonstrationSet.load(dataset_path(name), env=env)
    assert demos.equals(shipped[name])
    assert (demos.env_name, demos.horizon, len(demos)) == (env, t, n)
    for _i, demo in enumerate(demos):
        assert demo.batch_size == torch.Size([r, t])
        assert gt in demo.keys()
        assert ("next", "reward") in demo.keys(True)
        assert bool(demo["next", "done"][:, -1].all())
        assert not bool(demo["next", "done"][:, :-1].any())  # reference protocol: fixed T
    prov = provenance(name)
    for key in ("command", "seed", "commit", "env_steps", "minutes", "versions"):
        assert key in prov, key
    if name == "ip_diayn":  # DIAYN training frames + the recorded demos
        assert prov["env_steps"] == prov["training_frames"] + n * r * t
        assert prov["command"].startswith("python recipes/diayn.py")
    else:
        assert prov["env_steps"] == n * r * t
        assert prov["command"].startswith("python recipes/make_demos.py")


@pytest.mark.parametrize("name", ["ip_experts", "lunar_experts"])
def test_experts_ground_truth_and_info(name, shipped):
    demos = shipped[name]
    for i, demo in enumerate(demos):
        assert bool((demo["strategy"] == i).all())
        assert demos.info[i]["strategy"] == i and demos.info[i]["style"]
    assert len({d["style"] for d in demos.info}) == len(demos)


def test_mix_weights(shipped):
    demos = shipped["ip_mix"]
    w = torch.stack([d["mixture_weights"][0, 0] for d in demos])
    assert w.shape == (100, 5)
    torch.testing.assert_close(w[:5], torch.eye(5))
    torch.testing.assert_close(w.sum(-1), torch.ones(100))
    assert float(w[5:].max(-1).values.min()) < 0.5  # genuine mixtures, not near one-hots
    assert len(demos.metadata["prototypes"]) == 5
    torch.testing.assert_close(
        torch.tensor([d["weights"] for d in demos.info]), w, atol=1e-5, rtol=0
    )


@pytest.mark.parametrize("name", ["ip_test_trajectories", "lunar_test_trajectories"])
def test_test_trajectories_span_poor_to_expert(name, shipped):
    demos = shipped[name]
    ret = torch.stack([demos.returns(i)[0] for i in range(len(demos))])
    noise = torch.tensor([d["noise"] for d in demos.info])
    assert float(noise.min()) == 0.0 and float(noise.max()) == 1.0
    expert, rand = ret[noise == 0].mean(), ret[noise == 1].mean()
    assert expert > rand + 0.5 * ret.std()
    # returns fall with noise: rank correlation clearly negative
    rn, rr = noise.argsort().argsort().float(), ret.argsort().argsort().float()
    assert float(torch.corrcoef(torch.stack([rn, rr]))[0, 1]) < -0.5


def test_separability_ip_experts(shipped):
    """Target: every pair of IP strategies >= 3x the median within-demo KL (measured 8.8)."""
    pytest.importorskip("torchrl_flair.divergence")
    out = heterogeneity(shipped["ip_experts"], stride=4)
    assert out["kl"].shape == (10, 10)
    assert out["ratio"] >= 3.0, (out["min_off_diagonal"], out["median_floor"])
    report = json.loads((dataset_path("ip_experts") / "report.json").read_text())
    assert report["ratio"] >= 3.0 and report["kl_stride"] == 1


def test_separability_lunar_experts_target(shipped):
    """Target: every pair of Lunar strategies >= 3x the median within-demo KL, rest states
    dropped (measured 8.78 at stride 2, 3.64 at stride 1; see docs/datasets.md)."""
    pytest.importorskip("torchrl_flair.divergence")
    out = heterogeneity(shipped["lunar_experts"], stride=2, drop_repeats=True)
    assert out["ratio"] >= 3.0, (out["min_off_diagonal"], out["median_floor"])
    report = json.loads((dataset_path("lunar_experts") / "report.json").read_text())
    assert report["kl_stride"] == 1 and report["drop_repeats"]["ratio"] >= 3.0


def test_lunar_experts_report_is_what_it_says(shipped):
    pytest.importorskip("torchrl_flair.divergence")
    report = json.loads((dataset_path("lunar_experts") / "report.json").read_text())
    assert report["repeated_state_fraction"] > 0.2  # the lander rests for ~26% of the steps
    out = heterogeneity(shipped["lunar_experts"], stride=1, drop_repeats=True)
    assert out["ratio"] == pytest.approx(report["drop_repeats"]["ratio"], rel=1e-4)
    off = out["kl"][~torch.eye(10, dtype=torch.bool)]
    assert float(off.median()) > 3 * out["median_floor"]  # measured 4.4
    returns = torch.tensor(report["returns"])  # every trajectory rests on the pad: +100 a step
    assert float(returns.min()) > 3000  # measured 5658 (rest by step 445)


def test_heterogeneity_checks_input():
    with pytest.raises(ValueError, match="at least 2"):
        heterogeneity([torch.zeros(3, 10, 2)])
    with pytest.raises(ValueError, match="R > floor_split"):
        heterogeneity([torch.zeros(1, 10, 2), torch.zeros(1, 10, 2)])
    with pytest.raises(ValueError, match="stride"):
        heterogeneity([torch.zeros(3, 10, 2)] * 2, stride=0)


@pytest.mark.parametrize("source", ["experts", "mix", "test_trajectories"])
def test_build_deterministic(source):
    kw = {"source": source, "count": 3, "horizon": 30, "prototypes": 2, "styles": 3}
    a, stats = make_demos.build(_cfg(**kw))
    b, _ = make_demos.build(_cfg(**kw))
    c, _ = make_demos.build(_cfg(seed=1, **kw))
    assert a.equals(b)
    assert not torch.equal(a[0]["observation"], c[0]["observation"])
    assert len(a) == 3 and stats["env_steps"] == 3 * a[0].batch_size.numel()


def test_test_trajectories_prefix(monkeypatch):
    monkeypatch.setattr(make_demos, "CHUNK", 2)
    kw = {"source": "test_trajectories", "horizon": 20, "styles": 2}
    small, _ = make_demos.build(_cfg(count=2, **kw))
    big, _ = make_demos.build(_cfg(count=4, **kw))
    for i in range(2):
        assert torch.equal(small[i]["observation"], big[i]["observation"])


def test_build_checks_input():
    with pytest.raises(ValueError, match="source"):
        make_demos.build(_cfg(source="nope"))
    with pytest.raises(ValueError, match="prototypes"):
        make_demos.build(_cfg(source="mix", count=3, prototypes=4, horizon=5))
    with pytest.raises(ValueError, match="no scripted experts"):
        make_demos.build(_cfg(env="BipedalWalker", horizon=5, count=2))


def test_run_writes_provenance(tmp_path):
    out = tmp_path / "set"
    prov = make_demos.run(_cfg(count=2, horizon=20, out_dir=str(out)), argv=["count=2"])
    demos = DemonstrationSet.load(out, env="InvertedPendulum")
    assert len(demos) == 2
    saved = json.loads((out / "provenance.json").read_text())
    assert saved == json.loads(json.dumps(prov))
    assert saved["command"] == "python recipes/make_demos.py count=2"


def test_cli_regenerates(tmp_path):
    out = tmp_path / "cli"
    args = [
        sys.executable,
        str(ROOT / "recipes/make_demos.py"),
        "env=LunarLanderContinuous",
        "count=2",
        "horizon=15",
        f"out_dir={out}",
        f"hydra.run.dir={tmp_path / 'h'}",
    ]
    res = subprocess.run(args, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    again, _ = make_demos.build(_cfg(env="LunarLanderContinuous", count=2, horizon=15))
    assert DemonstrationSet.load(out).equals(again)


def test_select_distinct_is_the_best_subset():
    import itertools

    from torchrl_flair.datasets import select_distinct

    g = torch.Generator().manual_seed(3)
    kl = torch.rand(7, 7, generator=g) * 10 + 1
    kl.fill_diagonal_(float("nan"))
    floor = torch.rand(7, generator=g) * 3 - 1  # negative floors count by magnitude

    def ratio(sub):
        off = min(float(kl[i, j]) for i in sub for j in sub if i != j)
        return off / float(floor[list(sub)].abs().median())

    best = max(itertools.combinations(range(7), 4), key=ratio)
    chosen, r = select_distinct(kl, floor, 4)
    assert chosen == list(best) and r == pytest.approx(ratio(best))
    greedy, rg = select_distinct(kl, floor, 4, max_subsets=1)
    assert len(set(greedy)) == 4 and greedy == sorted(greedy)
    assert rg == pytest.approx(ratio(greedy)) and rg <= r + 1e-12
    # heterogeneity's own ratio of the chosen demos is the one returned
    states = [torch.randn(3, 120, 2, generator=g) + 3 * i * (i % 2) for i in range(5)]
    h = heterogeneity(states)
    idx, got = select_distinct(h["kl"], h["floor"], 3)
    assert heterogeneity([states[i] for i in idx])["ratio"] == pytest.approx(got)


@pytest.mark.parametrize(
    ("kl", "floor", "count", "match"),
    [
        (torch.zeros(3, 4), torch.zeros(3), 2, "square"),
        (torch.ones(3, 3), torch.ones(2), 2, "floor must have shape"),
        (torch.full((3, 3), float("inf")), torch.ones(3), 2, "finite"),
        (torch.ones(3, 3), torch.ones(3), 1, "count must be"),
        (torch.ones(3, 3), torch.ones(3), 4, "count must be"),
        (torch.ones(3, 3), torch.ones(3), True, "count must be"),
    ],
)
def test_select_distinct_checks_input(kl, floor, count, match):
    from torchrl_flair.datasets import select_distinct

    with pytest.raises(ValueError, match=match):
        select_distinct(kl, floor, count)
