"""FLAIR learner: Algorithm 1's decisions on test doubles with known KLs, weight-row bookkeeping,
the MSRD phase trigger, checkpoints (round trip, corrupt files, refused resumes), config checks,
and one tiny real run on Inverted Pendulum that composes search, AIRL and MSRD."""

import json
import subprocess
import sys

import pytest
import torch

from torchrl_flair.datasets import load_dataset
from torchrl_flair.learner import CHECKPOINT_NAME, FLAIR, Candidate, Decision, FLAIRConfig
from torchrl_flair.mixture import LikelihoodStrategy, MixtureResult, MixtureSearchConfig
from torchrl_flair.modules import PolicyBank
from torchrl_flair.modules.prototypes import GaussianMLPPrototype
from torchrl_flair.modules.rewards import StateRewardNet
from torchrl_flair.training import AIRLConfig, CheckpointError, MSRDConfig, PPOConfig

ENV = "InvertedPendulum"
T = 30
PPO = PPOConfig(num_envs=2, epochs=1, minibatch_size=60)


def stream(n=4):
    shipped = load_dataset("ip_stream")
    return [shipped[i][:, :T].clone() for i in range(n)]


def tiny_msrd(**kw):
    base = dict(epochs=1, disc_steps=2, disc_batch=16, bcd_steps=2, bcd_batch=4, eval_every=1,
                eval_episodes=2, fusion_capacity=400, ppo=PPO)  # fmt: skip
    return MSRDConfig(**{**base, **kw})


def tiny_airl(**kw):
    base = dict(iterations=2, eval_every=1, eval_episodes=2, disc_steps=2, disc_batch=16,
                fusion_capacity=400, ppo=PPO)  # fmt: skip
    return AIRLConfig(**{**base, **kw})


class Script:
    """Test doubles with scripted KLs: ``search`` pops the next mixture (KL, weights), ``airl``
    returns a fresh candidate, ``kl`` pops the next candidate KL. Calls are recorded."""

    def __init__(self, mixtures=(), new=()):
        self.mixtures, self.new = list(mixtures), list(new)
        self.search_calls, self.airl_calls, self.kl_calls = [], [], []

    def search(self, demo, bank, config, **kwargs):
        kl, weights = self.mixtures.pop(0)
        if weights is None:
            weights = torch.eye(len(bank))[0]
        self.search_calls.append({"M": len(bank), "config": config})
        return MixtureResult(weights=torch.as_tensor(weights, dtype=torch.float32), kl=kl,
                             episodes=3, env_steps=3 * T)  # fmt: skip

    def airl(self, demo, config, **kwargs):
        self.airl_calls.append(kwargs)
        reward = StateRewardNet(4)
        reward.input_norm.fit(demo["observation"], clip=10.0)
        return Candidate(GaussianMLPPrototype(4, 1), reward, None, episodes=4, env_steps=4 * T)

    def kl(self, demo, policy, **kwargs):
        self.kl_calls.append(kwargs)
        return self.new.pop(0)

    def learner(self, config=None, **kwargs):
        return FLAIR(ENV, config or FLAIRConfig(msrd=tiny_msrd()), progress=False,
                     search_fn=self.search, airl_fn=self.airl, kl_fn=self.kl, **kwargs)  # fmt: skip


def test_first_demo_becomes_a_strategy_without_a_search():
    s = Script(new=[4.0])
    learner = s.learner()
    d = learner.observe(stream(1)[0])
    assert (d.kind, d.strategy, d.weights, d.mixture_kl, d.new_strategy_kl) == (
        "new_strategy", 0, [1.0], None, 4.0)  # fmt: skip
    assert not s.search_calls and len(s.airl_calls) == 1
    assert d.episodes == {"fit": 0, "search": 0, "airl": 4 + 3, "msrd": 0}  # + 3 scoring rollouts
    assert d.kl_floor is not None and d.kl_floor > 0
    assert len(learner.policies) == 1 and learner.rewards.num_strategies == 1
    assert torch.equal(learner.mixture_weights, torch.ones(1, 1))


def test_one_step_demonstrations_are_warned_about():
    s = Script(new=[4.0])
    with pytest.warns(UserWarning, match="one step per trajectory"):
        d = s.learner().observe(stream(1)[0][:, :1].clone())
    assert d.kind == "new_strategy"  # still observed: a warning, not a refusal


def test_mixture_below_epsilon_is_kept_without_training():
    s = Script(mixtures=[(0.5, [1.0])], new=[4.0])
    learner = s.learner()
    demos = stream(2)
    learner.observe(demos[0])
    d = learner.observe(demos[1])
    assert (d.kind, d.strategy, d.mixture_kl, d.new_strategy_kl) == ("mixture", None, 0.5, None)
    assert len(s.airl_calls) == 1  # only the first demo's
    assert s.search_calls[0]["config"].epsilon == 1.0
    assert len(learner.policies) == 1
    assert torch.equal(learner.mixture_weights, torch.ones(2, 1))


def test_always_trains_the_candidate_but_keeps_the_rule():
    s = Script(mixtures=[(0.5, [1.0])], new=[4.0, 0.1])
    learner = s.learner(FLAIRConfig(train_candidate="always", msrd=tiny_msrd()))
    demos = stream(2)
    learner.observe(demos[0])
    d = learner.observe(demos[1])
    assert (d.kind, d.mixture_kl, d.new_strategy_kl) == ("mixture", 0.5, 0.1)
    assert len(s.airl_calls) == 2 and len(learner.policies) == 1


def test_closer_candidate_becomes_a_new_strategy_and_rows_are_padded():
    s = Script(mixtures=[(2.0, [1.0]), (2.0, [0.25, 0.75]), (2.0, [0.5, 0.5])],
               new=[4.0, 1.5, 3.0, 1.0])  # fmt: skip
    learner = s.learner(FLAIRConfig(start_msrd=5, msrd=tiny_msrd()))
    demos = stream(4)
    d0 = learner.observe(demos[0])
    d1 = learner.observe(demos[1])
    assert (d1.kind, d1.strategy, d1.weights) == ("new_strategy", 1, [0.0, 1.0])
    assert (d1.mixture_kl, d1.new_strategy_kl) == (2.0, 1.5)
    d2 = learner.observe(demos[2])  # mixture KL 2 beats the candidate's 3: the mixture is kept
    assert (d2.kind, d2.weights, d2.new_strategy_kl) == ("mixture", [0.25, 0.75], 3.0)
    assert len(learner.policies) == 2
    d3 = learner.observe(demos[3])
    assert (d3.kind, d3.strategy) == ("new_strategy", 2)
    expected = torch.tensor([[1, 0, 0], [0, 1, 0], [0.25, 0.75, 0], [0, 0, 1]])
    assert torch.equal(learner.mixture_weights, expected)
    assert [d.index for d in learner.decisions] == [0, 1, 2, 3] and d0.kind == "new_strategy"
    assert [c["M"] for c in s.search_calls] == [1, 2, 2]
    assert learner.rewards.num_strategies == 3 and learner._msrd is None  # start_msrd not reached
    raw = torch.randn(5, 4)
    assert learner.task_reward(raw).shape == (5, 1)
    assert learner.strategy_reward(2)(raw).shape == (5, 1)
    with pytest.raises(IndexError, match="out of range"):
        learner.strategy_reward(3)
    json.dumps([d.to_dict() for d in learner.decisions])  # JSON-serialisable
    assert Decision.from_dict(d2.to_dict()) == d2


def test_a_nan_mixture_kl_loses_and_a_nan_candidate_never_wins():
    s = Script(mixtures=[(float("nan"), [1.0]), (2.0, [1.0, 0.0])], new=[4.0, 3.0, float("nan")])
    learner = s.learner(FLAIRConfig(start_msrd=5, msrd=tiny_msrd()))
    kinds = [learner.observe(d).kind for d in stream(3)]
    assert kinds == ["new_strategy", "new_strategy", "mixture"]


def test_action_fit_seeds_the_search_from_two_strategies_on():
    s = Script(mixtures=[(2.0, [1.0]), (0.5, [0.5, 0.5])], new=[4.0, 1.0])
    learner = s.learner(FLAIRConfig(start_msrd=5, action_fit_steps=20, msrd=tiny_msrd()))
    demos = stream(3)
    for d in demos:
        learner.observe(d)
    one, two = (c["config"] for c in s.search_calls)
    assert not isinstance(one.strategy, LikelihoodStrategy)  # one strategy: nothing to fit
    assert isinstance(two.strategy, LikelihoodStrategy)
    fitted = learner.decisions[2].metrics["action_fit_weights"]
    assert torch.allclose(two.strategy.start, torch.tensor(fitted))
    assert learner.decisions[2].episodes["fit"] == 0
    assert one.seed != two.seed  # a seed per demonstration


def test_joint_action_fit_uses_every_demonstration_so_far(monkeypatch):
    """action_fit="joint": the strategies' own demonstrations as anchors and the earlier
    mixtures with their rows; the learner's policies are left as they were."""
    import torchrl_flair.mixture.joint_fit as jf

    seen = []
    real = jf.joint_mixture_fit

    def spy(demo, bank, anchors, mixtures=(), **kw):
        seen.append((len(bank), len(anchors), [len(r) for _, r in mixtures]))
        return real(demo, bank, anchors, mixtures, **kw)

    monkeypatch.setattr(jf, "joint_mixture_fit", spy)
    s = Script(mixtures=[(2.0, [1.0]), (0.5, [0.5, 0.5]), (0.5, [0.2, 0.8])], new=[4.0, 1.0])
    cfg = FLAIRConfig(start_msrd=5, action_fit="joint", joint_fit={"steps": 5, "batch": 64},
                      msrd=tiny_msrd())  # fmt: skip
    learner = s.learner(cfg)
    for d in stream(4):
        before = {k: v.clone() for k, v in learner.policies.state_dict().items()}
        learner.observe(d)
    assert seen == [(2, 2, []), (2, 2, [2])]  # demo 2: no mixture yet; demo 3: demo 2's row
    after = learner.policies.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # demo 3 was a mixture
    fitted = learner.decisions[3].metrics["action_fit_weights"]
    assert torch.allclose(s.search_calls[2]["config"].strategy.start, torch.tensor(fitted))
    assert FLAIRConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="action_fit must be one of"):
        FLAIRConfig(action_fit="both")


def test_search_stop_floor_lowers_the_search_stop_but_not_the_decision():
    s = Script(mixtures=[(6.0, [1.0]), (0.9, [0.5, 0.5])], new=[4.0, 1.0])
    learner = s.learner(FLAIRConfig(epsilon=5.0, start_msrd=5, search_stop_floor=2.0,
                                    use_action_fit=False, msrd=tiny_msrd()))  # fmt: skip
    for d in stream(3):
        learner.observe(d)
    floor = learner.decisions[2].kl_floor
    assert floor is not None and 2 * floor < 5.0
    assert s.search_calls[1]["config"].epsilon == pytest.approx(2 * floor)
    assert learner.decisions[2].kind == "mixture"  # 0.9 <= ε still explains it
    with pytest.raises(ValueError, match="search_stop_floor"):
        FLAIRConfig(search_stop_floor=0.0)


def test_msrd_runs_once_start_msrd_strategies_exist():
    s = Script(mixtures=[(2.0, [1.0]), (2.0, [0.25, 0.75]), (2.0, [0.0, 1.0])],
               new=[4.0, 1.5, 3.0, 1.0])  # fmt: skip
    learner = s.learner(FLAIRConfig(start_msrd=2, msrd=tiny_msrd(epochs=1)))
    demos = stream(4)
    msrd_steps = [learner.observe(d).env_steps["msrd"] for d in demos]
    assert msrd_steps[0] == 0 and msrd_steps[2] == 0  # M = 1; a mixture demo trains nothing
    assert msrd_steps[1] == 1 * 2 * 2 * T and msrd_steps[3] == 1 * 3 * 2 * T  # epochs·M·envs·T
    trainer = learner._msrd
    assert trainer.epoch == 2 and trainer.num_strategies == 3
    assert all(p.requires_grad for st in trainer.strategies for p in st.policy.parameters())
    assert torch.equal(trainer.buffer.weights, learner.mixture_weights)  # the mixture row too
    # the bank and the rewards are the MSRD-trained ones
    for m in range(3):
        got, want = learner.policies.prototype(m), trainer.result().policies.prototype(m)
        assert all(torch.equal(a, b) for a, b in zip(got.parameters(), want.parameters()))
    raw = torch.randn(7, 4)
    torch.testing.assert_close(learner.task_reward(raw), trainer.reward.task_reward(raw))


def test_msrd_after_every_demonstration():
    s = Script(mixtures=[(0.5, [1.0])], new=[4.0])
    cfg = FLAIRConfig(start_msrd=1, msrd_after="every_demonstration", msrd=tiny_msrd())
    learner = s.learner(cfg)
    steps = [learner.observe(d).env_steps["msrd"] for d in stream(2)]
    assert steps == [2 * T, 2 * T] and learner._msrd.buffer.num_demonstrations == 2


def test_checkpoint_each_demo_resume_and_refusals(tmp_path):
    demos = stream(3)
    s = Script(mixtures=[(2.0, [1.0]), (0.5, [0.5, 0.5])], new=[4.0, 1.0])
    learner = s.learner(FLAIRConfig(start_msrd=2, msrd=tiny_msrd()), run_dir=tmp_path)
    learner.run(demos[:2])
    ckpt = tmp_path / CHECKPOINT_NAME
    assert ckpt.is_file()
    resumed_script = Script(mixtures=[(0.5, [0.5, 0.5])])
    resumed = FLAIR.load(ckpt, demonstrations=demos, search_fn=resumed_script.search,
                         airl_fn=resumed_script.airl, kl_fn=resumed_script.kl,
                         progress=False, run_dir=tmp_path)  # fmt: skip
    assert [d.to_dict() for d in resumed.decisions] == [d.to_dict() for d in learner.decisions]
    assert torch.equal(resumed.mixture_weights, learner.mixture_weights)
    assert resumed._msrd.epoch == 1 and resumed._msrd.num_strategies == 2
    new = resumed.run(demos)  # skips the two observed demonstrations
    assert len(new) == 1 and new[0].index == 2 and new[0].kind == "mixture"
    # refusals, each naming the difference
    with pytest.raises(CheckpointError, match=r"config epsilon: stored 1.0, given 2.0"):
        FLAIR.load(ckpt, FLAIRConfig(epsilon=2.0, start_msrd=2, msrd=tiny_msrd()))
    with pytest.raises(CheckpointError, match=r"demonstration 1 differs"):
        FLAIR.load(ckpt, demonstrations=[demos[0], demos[2]])
    with pytest.raises(CheckpointError, match=r"seed: stored 0, given 1"):
        FLAIR.load(ckpt, seed=1)
    with pytest.raises(CheckpointError, match=r"demonstration 0 differs"):
        resumed.run([demos[1]])
    with pytest.raises(CheckpointError, match="exists"):  # a new run never overwrites one
        s.learner(run_dir=tmp_path)


def test_corrupt_checkpoint_is_reported_and_never_overwritten(tmp_path):
    s = Script(new=[4.0])
    s.learner(run_dir=tmp_path).observe(stream(1)[0])
    ckpt = tmp_path / CHECKPOINT_NAME
    data = ckpt.read_bytes()
    ckpt.write_bytes(data[: len(data) // 2])  # truncated
    truncated = ckpt.read_bytes()
    with pytest.raises(CheckpointError, match="corrupt"):
        FLAIR.load(ckpt)
    with pytest.raises(CheckpointError, match="exists"):
        Script().learner(run_dir=tmp_path)
    assert ckpt.read_bytes() == truncated
    with pytest.raises(CheckpointError, match="no checkpoint"):
        FLAIR.load(tmp_path / "missing.pt")


def test_config_checks():
    with pytest.raises(ValueError, match="unknown FLAIRConfig keys"):
        FLAIRConfig.from_dict({"epsilom": 1.0})
    with pytest.raises(ValueError, match="unknown AIRLConfig keys"):
        FLAIRConfig.from_dict({"airl": {"iterationz": 1}})
    for bad in ({"epsilon": 0.0}, {"epsilon": float("inf")}, {"start_msrd": 0},
                {"train_candidate": "never"}, {"msrd_after": "sometimes"},
                {"eval_episodes": -1}, {"use_action_fit": "yes"}):  # fmt: skip
        with pytest.raises(ValueError):
            FLAIRConfig(**bad)
    with pytest.raises(ValueError, match="airl.policy_hidden"):
        FLAIRConfig(airl=AIRLConfig(policy_hidden=(16,)))
    cfg = FLAIRConfig.from_dict({"epsilon": 3, "search": {"max_episodes": 30, "num_envs": 6}})
    assert cfg.search.epsilon == 3.0 and cfg.search.max_episodes == 30
    assert FLAIRConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(TypeError, match="FLAIRConfig"):
        FLAIR(ENV, {"epsilon": 1.0})


def test_import_is_lazy_and_aliases_agree():
    code = "import sys, torchrl_flair; assert 'torchrl_flair.learner' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
    import torchrl_flair
    from torchrl_flair.flair import FLAIR as ALIAS

    assert torchrl_flair.FLAIR is FLAIR and ALIAS is FLAIR
    assert torchrl_flair.FLAIRConfig is FLAIRConfig


def params(module):
    return torch.cat([p.detach().reshape(-1) for p in module.parameters()])


def test_tiny_real_run_and_exact_resume_at_a_demo_boundary(tmp_path):
    """Search, AIRL, scoring and MSRD composed on 3 short IP demos; a learner saved after the
    second demo and reloaded makes the same third decision, bitwise."""
    demos = stream(3)
    cfg = FLAIRConfig(
        epsilon=1.0,
        start_msrd=2,
        airl=tiny_airl(),
        msrd=tiny_msrd(),
        search=MixtureSearchConfig(max_episodes=6, mix_repeats=1, num_envs=3, kl_processes=0),
        action_fit_steps=50,
        eval_episodes=2,
    )
    learner = FLAIR(ENV, cfg, seed=3, progress=False)
    for d in demos[:2]:
        learner.observe(d)
    learner.save(tmp_path / "after2.pt")
    third = learner.observe(demos[2])
    resumed = FLAIR.load(tmp_path / "after2.pt", cfg, demonstrations=demos, progress=False)
    again = resumed.observe(demos[2])
    strip = lambda d: {k: v for k, v in d.to_dict().items() if k != "seconds"}  # noqa: E731
    assert strip(again) == strip(third)
    assert torch.equal(resumed.mixture_weights, learner.mixture_weights)
    assert torch.equal(params(resumed.policies), params(learner.policies))
    assert torch.equal(params(resumed.rewards), params(learner.rewards))
    # the pieces composed: a strategy per AIRL acceptance, MSRD after the second strategy
    kinds = [d.kind for d in learner.decisions]
    assert kinds[0] == "new_strategy" and len(learner.policies) == kinds.count("new_strategy")
    assert isinstance(learner.policies, PolicyBank) and learner._msrd is not None
    d1 = learner.decisions[1]
    assert d1.mixture_kl is not None and d1.episodes["search"] == 1  # M = 1: w = [1] once
    assert all(d.metrics["kl"] > 0 for d in learner.decisions)  # eval_episodes metrics
    assert learner.mixture_weights.shape == (3, len(learner.policies))


def real_config(**kw):
    base = dict(
        epsilon=1.0,
        start_msrd=2,
        airl=tiny_airl(),
        msrd=tiny_msrd(),
        search=MixtureSearchConfig(max_episodes=6, mix_repeats=1, num_envs=3, kl_processes=0),
        action_fit_steps=50,
        checkpoint_every=1,
    )
    return FLAIRConfig(**{**base, **kw})


def switching_search(script, seen, crash_after=None):
    """The scripted search for one strategy, the real one (optionally crashing after a round)
    from two on; records the history each real search was given."""
    from torchrl_flair.mixture import optimize_mixture

    def search(demo, bank, config, *, history=None, callback=None, progress=True):
        if len(bank) == 1:
            return script.search(demo, bank, config)
        seen.append(history)

        def after_round(result):
            callback(result)
            if result.rounds == crash_after:
                raise RuntimeError("killed mid-search")

        return optimize_mixture(demo, bank, ENV, config, history=history, callback=after_round,
                                progress=False)  # fmt: skip

    return search


def test_search_resumes_mid_demonstration(tmp_path):
    demos = stream(3)
    search_cfg = MixtureSearchConfig(max_episodes=12, mix_repeats=1, num_envs=3, kl_processes=0)
    cfg = real_config(epsilon=1e-3, start_msrd=5, search=search_cfg)

    def learner(run_dir, crash_after=None, seen=None, new=(4.0, 1.5, 9.0)):
        s = Script(mixtures=[(2.0, [1.0])], new=list(new))
        search = switching_search(s, [] if seen is None else seen, crash_after)
        return FLAIR(ENV, cfg, progress=False, run_dir=run_dir, airl_fn=s.airl, kl_fn=s.kl,
                     search_fn=search)  # fmt: skip

    straight = learner(tmp_path / "a")
    straight.run(demos)
    crashing = learner(tmp_path / "b", crash_after=2)
    with pytest.raises(RuntimeError, match="killed mid-search"):
        crashing.run(demos)
    assert (tmp_path / "b" / "progress.pt").is_file()
    seen = []
    resumed = FLAIR.load(tmp_path / "b" / CHECKPOINT_NAME, run_dir=tmp_path / "b", progress=False)
    assert resumed.num_demonstrations == 2
    s = Script(new=[9.0])
    resumed._search_fn, resumed._airl_fn, resumed._kl_fn = switching_search(s, seen), s.airl, s.kl
    resumed.run(demos)
    assert seen[0]["history"] and len({c["round"] for c in seen[0]["history"]}) == 2
    strip = lambda d: {k: v for k, v in d.to_dict().items() if k != "seconds"}  # noqa: E731
    assert [strip(d) for d in resumed.decisions] == [strip(d) for d in straight.decisions]
    assert resumed.decisions[2].episodes["search"] == 12  # the whole budget, counted once
    assert not (tmp_path / "b" / "progress.pt").exists()  # cleared at the demo boundary


_CHILD = """
import sys, time, torch
from pathlib import Path
torch.set_num_threads(1)
sys.path.insert(0, {tests!r})
from test_learner import ENV, real_config, stream
from torchrl_flair.learner import FLAIR
from torchrl_flair.training import AIRLTrainer
real_save = AIRLTrainer.save
def slow_save(self, path):  # the second demo's AIRL checkpoint lands, then the run lingers
    out = real_save(self, path)
    if Path(path).name == "airl_0001.pt":
        Path({marker!r}).touch()
        time.sleep(60)
    return out
AIRLTrainer.save = slow_save
FLAIR(ENV, real_config(), seed=5, run_dir={run_dir!r}, progress=False).run(stream(2))
"""


def _assert_airl_resumes_exactly(run_dir, monkeypatch):
    """The run stopped during demonstration 1's AIRL (after its first checkpoint): resuming it
    continues that AIRL from its checkpoint and ends exactly as a run that never stopped."""
    from pathlib import Path

    from torchrl_flair.training import AIRLTrainer

    assert (run_dir / "progress.pt").is_file() and (run_dir / "airl_0001.pt").is_file()
    straight = FLAIR(ENV, real_config(), seed=5, progress=False)
    straight.run(stream(2))
    loads = []
    real_load = AIRLTrainer.load.__func__

    def spy(cls, path, *args, **kwargs):
        loads.append(Path(path).name)
        return real_load(cls, path, *args, **kwargs)

    monkeypatch.setattr(AIRLTrainer, "load", classmethod(spy))
    resumed = FLAIR.load(run_dir / CHECKPOINT_NAME, run_dir=run_dir, progress=False)
    assert resumed.num_demonstrations == 1
    resumed.run(stream(2))
    assert loads == ["airl_0001.pt"]  # AIRL went on from its checkpoint
    strip = lambda d: {k: v for k, v in d.to_dict().items() if k != "seconds"}  # noqa: E731
    assert [strip(d) for d in resumed.decisions] == [strip(d) for d in straight.decisions]
    assert torch.equal(resumed.mixture_weights, straight.mixture_weights)
    assert torch.equal(params(resumed.policies), params(straight.policies))
    assert torch.equal(params(resumed.rewards), params(straight.rewards))
    assert sorted(p.name for p in run_dir.iterdir()) == [CHECKPOINT_NAME, CHECKPOINT_NAME + ".prev"]


def test_airl_resumes_mid_demonstration(tmp_path, monkeypatch):
    from pathlib import Path

    from torchrl_flair.training import AIRLTrainer

    real_save = AIRLTrainer.save

    def crashing_save(self, path):
        out = real_save(self, path)
        if Path(path).name == "airl_0001.pt":
            raise RuntimeError("killed mid-AIRL")
        return out

    monkeypatch.setattr(AIRLTrainer, "save", crashing_save)
    with pytest.raises(RuntimeError, match="killed mid-AIRL"):
        FLAIR(ENV, real_config(), seed=5, run_dir=tmp_path, progress=False).run(stream(2))
    monkeypatch.undo()
    _assert_airl_resumes_exactly(tmp_path, monkeypatch)


@pytest.mark.slow
def test_exact_resume_after_sigkill_during_airl(tmp_path, monkeypatch):
    import os
    import signal
    import time
    from pathlib import Path

    run_dir, marker = tmp_path / "run", tmp_path / "killed_here"
    code = _CHILD.format(tests=str(Path(__file__).parent), marker=str(marker), run_dir=str(run_dir))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RL_WARNINGS": "0"}
    child = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        deadline = time.monotonic() + 240
        while not marker.exists():
            if child.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"child exited ({child.returncode}) or timed out before AIRL saved")
            time.sleep(0.05)
        child.send_signal(signal.SIGKILL)  # mid-AIRL of demonstration 1 (iteration 1 of 2)
    finally:
        child.wait(timeout=60)
    assert child.returncode == -signal.SIGKILL
    _assert_airl_resumes_exactly(run_dir, monkeypatch)


def test_docstring_examples():
    import doctest
    import importlib

    for name in ("config", "decision", "learner"):
        module = importlib.import_module(f"torchrl_flair.learner.{name}")
        failures, tried = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert tried > 0 and failures == 0, name
