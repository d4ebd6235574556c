"""What a user of ``recipes/airl.py`` sees first: ``--help``, the log file, rounded messages."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import leaf_keys

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "recipes" / "config" / "airl"
TINY = [
    "demo.path=ip_experts",
    "demo.index=1",
    "airl.iterations=3",
    "airl.eval_every=2",
    "airl.eval_episodes=1",
    "airl.train_horizon=50",
    "airl.disc_steps=2",
    "airl.ppo.num_envs=2",
    "airl.ppo.minibatch_size=50",
    "airl.ppo.epochs=2",
    "progress=false",
]


def _recipe(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "airl.py"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


@pytest.mark.parametrize("config", ["inverted_pendulum", "lunar_lander"])
def test_help_describes_every_knob(config):
    proc = _recipe("--config-name", config, "--help")
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "== Knobs ==" in text and "== Current config ==" in text
    knobs = text.split("== Knobs ==")[1].split("== Current config ==")[0]
    described = {line.split()[0] for line in knobs.splitlines() if re.match(r"^\S", line)}
    keys = leaf_keys(yaml.safe_load((CONFIGS / f"{config}.yaml").read_text()))
    missing = [k for k in keys if k not in described]
    assert not missing, f"--help does not describe {missing}"
    # and the current values follow: this config's env
    assert f"env: {yaml.safe_load((CONFIGS / f'{config}.yaml').read_text())['env']}" in text


def test_run_logs_to_file_rounded_and_matches_one_call(tmp_path):
    out = tmp_path / "run"
    proc = _recipe(f"out_dir={out}", *TINY)
    assert proc.returncode == 0, proc.stderr[-3000:]
    logged = (out / "airl.log").read_text()
    lines = [line for line in logged.splitlines() if "[airl]" in line]
    # start, one line per evaluation (iterations 2 and 3), the summary
    assert len(lines) == 4, logged
    assert "demo KL floor" in lines[0]
    assert "iteration 2 (200 env steps" in lines[1] and "iteration 3 (300 env steps" in lines[2]
    assert "policy of iteration" in lines[3]
    # no float printed with more than 4 significant digits (e.g. 0.25813719630241394)
    numbers = re.findall(r"\d+\.\d+", " ".join(line.split("] - ", 1)[1] for line in lines))
    assert numbers and all(len(x.replace(".", "").lstrip("0")) <= 4 for x in numbers), numbers

    # training up to each evaluation in turn is the same run as one train() call
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from torchrl_flair.datasets import load_dataset
    from torchrl_flair.training import AIRLConfig, AIRLTrainer

    with initialize_config_dir(config_dir=str(CONFIGS), version_base=None):
        cfg = compose(config_name="inverted_pendulum", overrides=TINY)
    config = AIRLConfig.from_dict(OmegaConf.to_container(cfg.airl, resolve=True))
    trainer = AIRLTrainer(load_dataset("ip_experts")[1], "InvertedPendulum", config, seed=0)
    history = trainer.train().history
    recorded = json.loads((out / "result.json").read_text())["history"]
    assert [r["iteration"] for r in recorded] == [2, 3]
    for ours, theirs in zip(recorded, history):
        assert ours["kl"] == theirs["kl"] and ours["env_return"] == theirs["env_return"]


def test_fmt_rounds_to_significant_digits():
    sys.path.insert(0, str(ROOT / "recipes"))
    try:
        from airl import fmt
    finally:
        sys.path.remove(str(ROOT / "recipes"))
    assert fmt(0.25813719630241394) == "0.2581"
    assert fmt(-23.765432) == "-23.77"
    assert fmt(1234567.0) == "1.235e+06"
    assert fmt(float("nan")) == "n/a" and fmt(None) == "n/a" and fmt(300) == "300"
