"""Plots the slow AIRL learning check: KL(demo ‖ policy) and env return vs env steps per seed.

Reads ``runs/airl_learning/seed*/result.json`` written by ``pytest -m slow
tests/test_airl_learning.py`` and writes ``docs/figures/airl_ip_learning.png``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

ROOT = Path(__file__).resolve().parents[1]


def main(run_dir: str = "runs/airl_learning") -> None:
    runs = sorted((ROOT / run_dir).glob("seed*/result.json"))
    if not runs:
        raise SystemExit(
            f"no results under {run_dir}; run pytest -m slow tests/test_airl_learning.py"
        )
    fig, (ax_kl, ax_ret) = plt.subplots(1, 2, figsize=(11, 4))
    for path in runs:
        r = json.loads(path.read_text())
        steps = [h["env_steps"] for h in r["history"]]
        ax_kl.plot(steps, [h["kl"] for h in r["history"]], marker=".", label=f"seed {r['seed']}")
        ax_ret.plot(
            steps, [h["env_return"] for h in r["history"]], marker=".", label=f"seed {r['seed']}"
        )
        floor, demo_ret = r["demo_kl_floor"], r["demo_return"]
    ax_kl.axhline(floor, color="k", ls="--", label="demo noise floor")
    ax_kl.axhline(2 * floor, color="k", ls=":", label="2x floor (target)")
    ax_kl.set_yscale("log")
    ax_kl.set_xlabel("training env steps")
    ax_kl.set_ylabel("KL(demo || policy), 10 rollouts")
    ax_kl.legend()
    ax_ret.axhline(demo_ret, color="k", ls="--", label="demonstrator")
    ax_ret.set_yscale("symlog")
    ax_ret.set_xlabel("training env steps")
    ax_ret.set_ylabel("env return (reference protocol, T=1000)")
    ax_ret.legend()
    fig.suptitle("AIRL on InvertedPendulum, scripted 'right' expert (3 x 1000 steps)")
    fig.tight_layout()
    out = ROOT / "docs" / "figures" / "airl_ip_learning.png"
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main(*sys.argv[1:])
