"""The ``flair`` command, the FLAIR recipe configs and the run report.

Listings, ``--version``, every ``--help``, config composition and ``flair report`` (on a
hand-written run folder) need no learner. The tiny-size recipe runs, ``observe`` and
``evaluate`` need :mod:`torchrl_flair.learner` and skip with that reason when it is missing.
"""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import leaf_keys

import torchrl_flair
from torchrl_flair.cli import build_parser, dataset_rows, main
from torchrl_flair.recipe import (
    CONFIG_DIR,
    compose_config,
    learner_available,
    list_configs,
    load_demonstrations,
    metrics_table,
    truth_of,
)
from torchrl_flair.report import (
    RunFileError,
    read_decisions,
    summarize_decisions,
    weight_matrix,
    write_report,
)

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ["bipedal_walker", "dmc_cartpole", "inverted_pendulum", "lunar_lander"]
needs_learner = pytest.mark.skipif(
    not learner_available(), reason="torchrl_flair.learner (the FLAIR learner) is not importable"
)


# -- version, listings, help -------------------------------------------------------------------
def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"flair {torchrl_flair.__version__}"


def test_python_dash_m_is_the_same_command():
    proc = subprocess.run(
        [sys.executable, "-m", "torchrl_flair", "--version"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"flair {torchrl_flair.__version__}"


def test_datasets_lists_every_shipped_set(capsys):
    from torchrl_flair.datasets import list_datasets

    assert main(["datasets"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["name", "env", "demos", "R", "x", "T", "source"]
    rows = {line.split()[0]: line.split() for line in out[1:-1]}
    assert sorted(rows) == list_datasets()
    assert rows["ip_stream"] == ["ip_stream", "InvertedPendulum", "10", "3", "x", "1000", "stream"]
    assert rows["lunar_experts"][1:6] == ["LunarLanderContinuous", "10", "3", "x", "500"]
    assert rows["ip_mix"][2:6] == ["100", "1", "x", "1000"]
    as_json = {r["name"]: r for r in dataset_rows()}
    assert as_json["wam_mix"]["demos"] == 6 and as_json["wam_mix"]["R"] == 10


def test_envs_lists_every_env(capsys):
    from torchrl_flair.envs import env_info, list_envs

    assert main(["envs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:3] == ["name", "T", "protocols"]
    by_name = {line.split()[0]: line for line in lines[1:-1]}
    assert sorted(by_name) == list_envs()
    for name in list_envs():
        info = env_info(name)
        assert by_name[name].split()[1] == str(info.horizon)
        assert ", ".join(info.protocols) in by_name[name] and info.description in by_name[name]
    assert by_name["LunarLanderContinuous"].split()[1] == "500"


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return parser, action.choices


def test_every_subcommand_help_explains_its_options():
    parser, subs = _subparsers()
    assert set(subs) == {"run", "observe", "evaluate", "report", "datasets", "envs", "quickstart"}
    top = parser.format_help()
    for name in subs:
        assert name in top
    for name, sub in subs.items():
        text = sub.format_help()
        assert sub.description, f"flair {name} has no description"
        for action in sub._actions:
            if action.help is None or action.dest == "help":
                continue
            assert action.help and action.help in " ".join(text.split()), (name, action.dest)
            for opt in action.option_strings:
                assert opt in text, (name, opt)


def test_run_help_lists_configs_and_every_knob(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "inverted_pendulum", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "Shipped configs: bipedal_walker, dmc_cartpole, inverted_pendulum, lunar_lander" in text
    assert "flair.epsilon" in text and "stream.order" in text


@pytest.mark.parametrize("config", CONFIGS)
def test_help_describes_every_knob(config):
    help_cfg = yaml.safe_load((CONFIG_DIR / "hydra" / "help" / "flair.yaml").read_text())
    knobs = help_cfg["template"].split("== Knobs ==")[1].split("== Current config ==")[0]
    described = {line.split()[0] for line in knobs.splitlines() if re.match(r"^\S", line)}
    sections = {d[:-1] for d in described if d.endswith(".*")}
    keys = leaf_keys(yaml.safe_load((CONFIG_DIR / f"{config}.yaml").read_text()))
    missing = [k for k in keys if k not in described and not any(k.startswith(s) for s in sections)]
    assert not missing, f"knobs of {config}.yaml not described in hydra/help/flair.yaml: {missing}"


def test_recipe_script_help():
    proc = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "flair.py"), "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    assert "== Knobs ==" in proc.stdout and "stream.path" in proc.stdout
    assert "env: InvertedPendulum" in proc.stdout  # the current config, after the knobs


# -- configs -------------------------------------------------------------------------------------
def test_shipped_configs_compose_with_overrides(tmp_path):
    assert list_configs() == CONFIGS
    cfg = compose_config("inverted_pendulum", ["seed=3", "stream.limit=2", "flair.epsilon=0.5"])
    assert (cfg.env, cfg.out_dir, cfg.stream.limit) == (
        "InvertedPendulum",
        "runs/flair/inverted_pendulum/seed3",
        2,
    )
    assert cfg.flair.search.seed == 3 and cfg.flair.search.epsilon == 0.5  # interpolated
    envs = {name: compose_config(name).env for name in CONFIGS}
    assert envs == {
        "bipedal_walker": "BipedalWalker",
        "dmc_cartpole": "dmc/cartpole-swingup",
        "inverted_pendulum": "InvertedPendulum",
        "lunar_lander": "LunarLanderContinuous",
    }
    # a yaml of one's own, elsewhere, that keeps the shipped help override
    own = tmp_path / "mine.yaml"
    own.write_text((CONFIG_DIR / "lunar_lander.yaml").read_text().replace("seed: 0", "seed: 7"))
    assert compose_config(str(own)).out_dir == "runs/flair/lunar_lander/seed7"
    with pytest.raises(FileNotFoundError, match="inverted_pendulum"):
        compose_config("no_such_config")


def test_reference_values_in_the_configs():
    ip, lunar, bip = (
        compose_config(n) for n in ("inverted_pendulum", "lunar_lander", "bipedal_walker")
    )
    assert ip.flair.epsilon == 1.0 and bip.flair.epsilon == 8.0  # the authors' ε
    assert ip.flair.start_msrd == lunar.flair.start_msrd == bip.flair.start_msrd == 3
    assert lunar.flair.msrd.epochs == 20 and bip.flair.msrd.epochs == 10  # msrd_itrs
    assert bip.flair.airl.iterations == 1800  # airl_itrs
    assert lunar.flair.search.max_episodes == 900 * 3 and bip.flair.search.max_episodes == 500 * 3
    assert ip.flair.airl.iterations == 100  # the measured AIRL IP budget (1 M env steps)


def test_cfg_prints_the_composed_config(capsys):
    assert main(["run", "inverted_pendulum", "--cfg", "seed=5"]) == 0
    out = yaml.safe_load(capsys.readouterr().out)
    assert out["seed"] == 5 and out["flair"]["search"]["seed"] == 5 and "hydra" not in out


def test_run_errors_are_one_line(capsys):
    assert main(["run", "no_such_config"]) == 2
    assert "no FLAIR config 'no_such_config'" in capsys.readouterr().err
    assert main(["run", "inverted_pendulum", "bogus.key=1"]) == 2
    assert "bogus.key" in capsys.readouterr().err


@needs_learner
@pytest.mark.parametrize("config", CONFIGS)
def test_configs_build_the_learner_config(config):
    from torchrl_flair.recipe import build_flair_config

    cfg = compose_config(config)
    flair = build_flair_config(cfg.flair)
    assert flair.epsilon == cfg.flair.epsilon == flair.search.epsilon
    assert flair.airl.iterations == cfg.flair.airl.iterations
    assert flair.msrd.epochs == cfg.flair.msrd.epochs
    assert flair.search.max_episodes == cfg.flair.search.max_episodes
    assert flair.airl.ppo.num_envs == cfg.flair.airl.ppo.num_envs


def test_bad_section_is_named():
    if not learner_available():
        pytest.skip("torchrl_flair.learner (the FLAIR learner) is not importable")
    from torchrl_flair.recipe import build_flair_config

    cfg = compose_config("inverted_pendulum", ["+flair.airl.iterationz=3"])
    with pytest.raises(ValueError, match=r"flair\.airl: unknown AIRLConfig keys \['iterationz'\]"):
        build_flair_config(cfg.flair)


def test_truth_and_demonstration_loading():
    stream = load_demonstrations("ip_stream", env="InvertedPendulum")
    assert truth_of(stream.info[2]) == {"kind": "mixture", "weights": [0.3, 0.7, 0.0, 0.0]}
    assert truth_of(stream.info[0])["kind"] == "prototype"
    assert truth_of(stream.info[0])["strategy"] == 0
    with pytest.raises(FileNotFoundError, match="shipped"):
        load_demonstrations("no_such_set")


def test_reference_pickle_is_imported(tmp_path):
    import pickle

    import numpy as np

    rec = {
        "observations": [np.full(4, i, np.float32) for i in range(6)],
        "actions": [np.zeros((1, 1), np.float32) for _ in range(6)],
    }
    path = tmp_path / "two.pkl"
    path.write_bytes(pickle.dumps([rec, rec]))
    demos = load_demonstrations(path, env="InvertedPendulum", horizon=3, repeats=2)
    assert len(demos) == 2 and tuple(demos[0].batch_size) == (2, 3)
    assert demos[1]["observation"][1, 2, 0].item() == 5.0  # trajectory 2, step 3 = row 5
    with pytest.raises(ValueError, match="horizon"):
        load_demonstrations(path)


# -- report ------------------------------------------------------------------------------------
def _decisions() -> list[dict]:
    return [
        {"index": 0, "kind": "new_strategy", "strategy": 0, "weights": [1.0],
         "mixture_kl": None, "new_strategy_kl": 0.5, "epsilon": 1.0, "kl_floor": 0.2,
         "episodes": {"fit": 0, "search": 0, "airl": 400, "msrd": 0},
         "env_steps": {"fit": 0, "search": 0, "airl": 100000, "msrd": 0}, "seconds": 60.0,
         "demo": 0, "truth": {"kind": "prototype", "strategy": 0}},
        {"index": 1, "kind": "new_strategy", "strategy": 1, "weights": [0.0, 1.0],
         "mixture_kl": 2.5, "new_strategy_kl": 0.6, "epsilon": 1.0, "kl_floor": 0.3,
         "episodes": {"fit": 0, "search": 30, "airl": 400, "msrd": 0},
         "env_steps": {"fit": 0, "search": 30000, "airl": 100000, "msrd": 0}, "seconds": 70.0,
         "demo": 1, "truth": {"kind": "prototype", "strategy": 1}},
        {"index": 2, "kind": "mixture", "strategy": None, "weights": [0.3, 0.7],
         "mixture_kl": 0.4, "new_strategy_kl": None, "epsilon": 1.0, "kl_floor": 0.25,
         "episodes": {"fit": 0, "search": 30, "airl": 0, "msrd": 0},
         "env_steps": {"fit": 0, "search": 30000, "airl": 0, "msrd": 0}, "seconds": 5.0,
         "demo": 2, "truth": {"kind": "mixture", "weights": [0.3, 0.7]}},
        {"index": 3, "kind": "mixture", "strategy": None, "weights": [0.5, 0.5],
         "mixture_kl": 1.4, "new_strategy_kl": 1.6, "epsilon": 1.0, "kl_floor": None,
         "episodes": {"fit": 0, "search": 60, "airl": 400, "msrd": 0},
         "env_steps": {"fit": 0, "search": 60000, "airl": 100000, "msrd": 0}, "seconds": 80.0,
         "demo": 5, "truth": {"kind": "prototype", "strategy": 2}},
    ]  # fmt: skip


def _metrics() -> dict:
    return {
        "env": "InvertedPendulum",
        "episodes": 10,
        "per_demo": [
            {
                "demo": d,
                "return": -20.0 - d,
                "demo_return": -21.0 - d,
                "kl": 0.5 + d / 10,
                "log_likelihood": -900.0 - d,
            }
            for d in (0, 1, 2, 5)
        ],
        "mean": {"return": -22.0, "demo_return": -23.0, "kl": 0.7, "log_likelihood": -902.0},
        "weights": [[1.0, 0.0], [0.0, 1.0], [0.3, 0.7], [0.5, 0.5]],
        "task_reward": {
            "r": 0.9,
            "scores": [0.1, 0.2, 0.35, 0.4],
            "returns": [-100.0, -60.0, -30.0, -20.0],
            "trajectories": "ip_test_trajectories",
        },
        "strategy_reward_distance": {"mean": 0.125, "per_strategy": [0.1, 0.15]},
    }


@pytest.fixture
def run_dir(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    lines = [json.dumps(d) for d in _decisions()]
    (run / "decisions.jsonl").write_text(
        "\n".join(lines[:2]) + "\n\n" + "\n".join(lines[2:]) + "\n"
    )
    (run / "metrics.json").write_text(json.dumps(_metrics()))
    return run


def test_summary_of_decisions(run_dir):
    decisions = read_decisions(run_dir)
    assert [d["index"] for d in decisions] == [0, 1, 2, 3]  # the blank line is skipped
    s = summarize_decisions(decisions)
    assert (s["demonstrations"], s["new_strategy"], s["mixture"], s["strategies"]) == (4, 2, 2, 2)
    assert s["episodes"] == {"fit": 0, "search": 120, "airl": 1200, "msrd": 0, "total": 1320}
    assert s["env_steps"]["total"] == 420000
    assert s["seconds"] == 215.0
    assert (s["truth_known"], s["truth_agrees"]) == (4, 3)  # demo 3: a prototype taken as mixture
    assert weight_matrix(decisions) == [[1.0, 0.0], [0.0, 1.0], [0.3, 0.7], [0.5, 0.5]]


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 2000


def test_report_from_a_run_folder(run_dir, capsys):
    assert main(["report", str(run_dir)]) == 0
    assert capsys.readouterr().out.strip() == f"report: {run_dir / 'report.md'}"
    text = (run_dir / "report.md").read_text()
    assert text.startswith("# FLAIR run on InvertedPendulum: run\n")
    assert "Demonstrations observed: **4**: 2 new strategies, 2 mixtures (2 strategies" in text
    assert "episodes spent: **1320** (search 120, airl 1200); env steps 420000" in text
    assert "learner time 3.6 min" in text  # 215 s
    assert "match the stream's truth (a prototype is a new strategy): **3 of 4**" in text
    # the decision rows: #, demo, truth, decision, weights, both KLs, ε, floor, KL / floor,
    # weights L1 vs truth, episodes, seconds
    assert (
        "| 1 | 0 | prototype – | new strategy 0 | [1.00] | – | 0.5 | 1 | 0.2 | 2.5 | – | 400 | 60 |"
        in text
    )
    assert (
        "| 3 | 2 | mixture [0.30, 0.70] | mixture | [0.30, 0.70] | 0.4 | – | 1 | 0.25 | 1.6 | 0 "
        "| 30 | 5 |" in text
    )
    assert (
        "| 4 | 5 | prototype – | mixture | [0.50, 0.50] | 1.4 | 1.6 | 1 | – | – | – | 460 | 80 |"
        in text
    )
    assert "Mixture weights against the truth (L1, strategies matched to prototypes" in text
    assert "max **0.000**, mean 0.000 over 1 mixtures" in text
    assert "at most 2x the demonstration's noise floor: **2 of 3**" in text
    # the metrics table and the reward metrics
    assert "| 4 | 5 | -25 | -26 | 1 | -905 |" in text
    assert "| mean | | -22 | -23 | 0.7 | -902 |" in text
    assert "4 test trajectories of `ip_test_trajectories`): **0.9**" in text
    assert "**0.125** (per strategy: 0.1, 0.15)" in text
    for png in ("decisions_kl.png", "mixture_weights.png", "episodes.png", "task_reward.png"):
        assert f"]({png})" in text
        assert _is_png(run_dir / png), png


def test_report_without_metrics_and_elsewhere(run_dir, tmp_path):
    (run_dir / "metrics.json").unlink()
    out = tmp_path / "elsewhere"
    path = write_report(run_dir, out_dir=out, title="T")
    text = path.read_text()
    assert path == out / "report.md" and text.startswith("# T\n")
    assert "## Evaluation" not in text
    assert sorted(p.name for p in out.glob("*.png")) == [
        "decisions_kl.png",
        "episodes.png",
        "mixture_weights.png",
    ]


def test_bad_run_files_are_named(tmp_path, capsys):
    run = tmp_path / "bad"
    run.mkdir()
    assert main(["report", str(run)]) == 2
    assert "no decisions.jsonl" in capsys.readouterr().err
    (run / "decisions.jsonl").write_text('{"index": 0, "kind": "mixture"}\n{"index": 1\n')
    with pytest.raises(RunFileError, match=r"decisions\.jsonl, line 2: not JSON"):
        read_decisions(run)
    (run / "decisions.jsonl").write_text('{"index": 0, "kind": "merge"}\n')
    with pytest.raises(RunFileError, match=r"line 1: kind must be one of"):
        read_decisions(run)
    (run / "decisions.jsonl").write_text('{"kind": "mixture"}\n')
    with pytest.raises(RunFileError, match=r"without \['index'\]"):
        read_decisions(run)
    assert main(["report", str(tmp_path / "absent")]) == 2
    assert "no run folder" in capsys.readouterr().err


def test_metrics_table_text():
    table = metrics_table(_metrics()).splitlines()
    assert table[0].split() == ["demo", "return", "demo", "return", "KL", "log-likelihood"]
    assert table[1].split() == ["0", "-20.0", "-21.0", "0.500", "-900.0"]
    assert table[5].split() == ["mean", "-22.0", "-23.0", "0.700", "-902.0"]
    assert table[6] == "task-reward correlation r = 0.900 (ip_test_trajectories)"
    assert table[7] == "strategy-reward distance = 0.125"


# -- tiny recipe runs (need the learner) -------------------------------------------------------
def _tiny(stream: Path, out: Path) -> list[str]:
    return [
        f"stream.path={stream}",
        f"out_dir={out}",
        "progress=false",
        "report=true",
        "evaluation.episodes=1",
        "flair.action_fit_steps=10",
        "flair.joint_fit.steps=5",
        "flair.search.max_episodes=6",
        "flair.search.num_envs=6",
        "flair.airl.iterations=1",
        "flair.airl.train_horizon=20",
        "flair.airl.disc_steps=1",
        "flair.airl.eval_every=1",
        "flair.airl.eval_episodes=1",
        "flair.airl.ppo.num_envs=2",
        "flair.airl.ppo.epochs=1",
        "flair.airl.ppo.minibatch_size=40",
        "flair.msrd.epochs=1",
        "flair.msrd.train_horizon=20",
        "flair.msrd.disc_steps=1",
        "flair.msrd.bcd_steps=1",
        "flair.msrd.eval_every=1",
        "flair.msrd.eval_episodes=1",
        "flair.msrd.ppo.num_envs=2",
        "flair.msrd.ppo.epochs=1",
        "flair.msrd.ppo.minibatch_size=40",
    ]


def _short_set(name: str, count: int, horizon: int, path: Path) -> Path:
    from torchrl_flair.data import DemonstrationSet
    from torchrl_flair.datasets import load_dataset

    src = load_dataset(name)
    demos = [src[i][:, :horizon].clone() for i in range(count)]
    info = [src.info[i] for i in range(count)] if src.info else None
    DemonstrationSet(demos, env_name=src.env_name, horizon=horizon, info=info).save(path)
    return path


@needs_learner
def test_ip_recipe_run_resume_observe_evaluate(tmp_path, capsys):
    stream = _short_set("ip_stream", 4, 40, tmp_path / "stream")
    out = tmp_path / "run"
    tiny = [*_tiny(stream, out), "stream.limit=3", "flair.start_msrd=2",
            "evaluation.test_trajectories=ip_test_trajectories"]  # fmt: skip
    assert main(["run", "inverted_pendulum", *tiny]) == 0
    assert "demo 3/3:" in capsys.readouterr().out  # each decision is printed as it is made
    decisions = read_decisions(out)
    assert [d["demo"] for d in decisions] == [0, 1, 2]
    assert decisions[0]["kind"] == "new_strategy" and decisions[0]["mixture_kl"] is None
    assert decisions[2]["truth"] == {"kind": "mixture", "weights": [0.3, 0.7, 0.0, 0.0]}
    log = (out / "flair.log").read_text()
    assert "demo 1/3: new strategy 0" in log and "ETA" in log and "report:" in log
    metrics = json.loads((out / "metrics.json").read_text())
    assert [r["demo"] for r in metrics["per_demo"]] == [0, 1, 2]
    assert len(metrics["task_reward"]["scores"]) == 100
    assert len(metrics["weights"]) == 3
    assert (out / "report.md").is_file() and _is_png(out / "mixture_weights.png")
    assert list((out / "tb").rglob("events.out.tfevents*"))
    # a rerun resumes: nothing is observed again
    before = (out / "decisions.jsonl").read_text()
    assert main(["run", "inverted_pendulum", *tiny]) == 0
    assert "resumed from" in capsys.readouterr().out
    assert (out / "decisions.jsonl").read_text() == before
    # observe one more demonstration of the set, then evaluate all four in observed order
    assert main(["observe", str(out / "checkpoint.pt"), str(stream), "--indices", "3",
                 "--no-progress"]) == 0  # fmt: skip
    assert "demo 4/4:" in capsys.readouterr().out
    assert [d["demo"] for d in read_decisions(out)] == [0, 1, 2, 3]
    assert main(["evaluate", str(out / "checkpoint.pt"), str(stream), "--episodes", "1",
                 "--json", str(tmp_path / "m.json")]) == 0  # fmt: skip
    table = capsys.readouterr().out
    assert table.splitlines()[0].split()[0] == "demo" and "mean" in table
    assert [r["demo"] for r in json.loads((tmp_path / "m.json").read_text())["per_demo"]] == [
        0, 1, 2, 3,
    ]  # fmt: skip
    assert main(["evaluate", str(out / "checkpoint.pt"), str(stream), "--order", "0,1"]) == 2
    assert "explains 4 demonstrations" in capsys.readouterr().err


@needs_learner
@pytest.mark.parametrize("config", ["lunar_lander", "dmc_cartpole", "bipedal_walker"])
def test_other_recipes_run_at_tiny_size(config, tmp_path):
    if config == "bipedal_walker":  # no shipped set: two random-action demonstrations
        from torchrl_flair.data import DemonstrationSet
        from torchrl_flair.envs import make_env

        env = make_env("BipedalWalker", num_envs=3, seed=0)
        stream = DemonstrationSet.record(env, [None, None], repeats=3, horizon=30)
        stream.save(tmp_path / "stream")
        stream = tmp_path / "stream"
    else:
        name = {"lunar_lander": "lunar_experts", "dmc_cartpole": "cartpole_diayn"}[config]
        stream = _short_set(name, 2, 30, tmp_path / "stream")
    out = tmp_path / "run"
    args = [*_tiny(stream, out), "report=false", "evaluation.test_trajectories=null"]
    assert main(["run", config, *args]) == 0
    decisions = read_decisions(out)
    assert len(decisions) == 2 and decisions[0]["kind"] == "new_strategy"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["env"] == compose_config(config).env and len(metrics["per_demo"]) == 2
