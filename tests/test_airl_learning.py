"""Does AIRL learn? (slow) InvertedPendulum, reference protocol, a scripted expert's demo.

Target (issue 3): the learned policy's rollouts have an estimated KL(demo ‖ policy) within 2× of
the demo's own held-out KL (trajectory 3 vs trajectories 1–2) and an env return within 10% of
the demonstrator's, in ≤ 1 M env steps, for 3 seeds. Three demonstrators, every criterion
asserted for each:

* ``wide-sway`` (a cart sway of ±0.55 about the centre; ~90 % of its return -Σ|angle| is set by
  the sway itself);
* ``right-sway`` (a sway of ±0.25 about a cart offset of +0.35);
* ``right`` (a still balancer at cart +0.45, the issue's example): ~77 % of its return comes
  from its action noise (std 0.3), which a state-only reward sees only through the states —
  the IP recipe's behaviour-cloning term (``bc_coeff``) gives the policy the demonstrator's
  gains and noise directly, and its parameter average (``policy_ema``) keeps the adversarial
  game's wander out of the kept policy.

The per-seed figures are written to ``runs/airl_learning/<demonstrator>/summary.json`` and
printed (run with ``-s``).
"""

import json
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
SEEDS = (0, 1, 2)


DEMONSTRATORS = {"wide-sway": 4, "right-sway": 5, "right": 1}  # name -> expert style index


def run_seed(seed: int, out_root: Path, style: int) -> dict:
    sys.path.insert(0, str(ROOT / "recipes"))
    try:
        import airl as recipe
    finally:
        sys.path.pop(0)
    cfg = OmegaConf.load(ROOT / "recipes/config/airl/inverted_pendulum.yaml")
    cfg.seed = seed
    cfg.demo.expert_style = style
    cfg.out_dir = str(out_root / f"seed{seed}")
    cfg.resume = True  # a rerun continues finished/partial seeds from their checkpoints
    cfg.progress = False
    cfg.airl.iterations = 100  # 1 M env steps, the budget
    cfg.airl.eval_every = 5
    cfg.airl.eval_episodes = 10
    return recipe.run(cfg)


@pytest.mark.slow
@pytest.mark.timeout(3 * 3600)
@pytest.mark.parametrize("demonstrator", list(DEMONSTRATORS))
def test_airl_learns_inverted_pendulum(demonstrator):
    out_root = ROOT / "runs" / "airl_learning" / demonstrator
    rows = []
    for seed in SEEDS:
        s = run_seed(seed, out_root, DEMONSTRATORS[demonstrator])
        best = s["best"]
        rows.append(
            {
                "demonstrator": demonstrator,
                "seed": seed,
                "best_iteration": best["iteration"],
                "env_steps_to_best": best["env_steps"],
                "env_steps_total": s["env_steps"],
                "minutes_to_best": best["train_minutes"],
                "minutes_total": s["train_minutes_total"],
                "kl": best["kl"],
                "kl_floor": s["demo_kl_floor"],
                "kl_ratio": best["kl"] / s["demo_kl_floor"],
                "return": best["env_return"],
                "demo_return": s["demo_return"],
                "return_rel_err": abs(best["env_return"] - s["demo_return"])
                / abs(s["demo_return"]),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    (out_root / "summary.json").write_text(json.dumps(rows, indent=1))
    for r in rows:
        assert r["env_steps_total"] <= 1_000_000
        assert r["kl_ratio"] <= 2.0, r
    missed = [r for r in rows if r["return_rel_err"] > 0.10]
    assert not missed, missed
