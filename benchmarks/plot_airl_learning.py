"""Plots the slow AIRL learning check: KL(demo ‖ policy) and env return vs env steps per seed.

Reads ``runs/airl_learning/<demonstrator>/seed*/result.json`` written by ``pytest -m slow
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
    groups = sorted(p for p in (ROOT / run_dir).iterdir() if any(p.glob("seed*/result.json")))
    if not groups:
        raise SystemExit(
            f"no results under {run_dir}; run pytest -m slow tests/test_airl_learning.py"
        )
    fig, axes = plt.subplots(len(groups), 2, figsize=(11, 4 * len(groups)), squeeze=False)
    for (ax_kl, ax_ret), group in zip(axes, groups):
        for path in sorted(group.glob("seed*/result.json")):
            r = json.loads(path.read_text())
            steps = [h["env_steps"] for h in r["history"]]
            label = f"seed {r['seed']}"
            ax_kl.plot(steps, [h["kl"] for h in r["history"]], marker=".", label=label)
            ax_ret.plot(steps, [h["env_return"] for h in r["history"]], marker=".", label=label)
            best = r["best"]
            ax_kl.plot(best["env_steps"], best["kl"], "k*", ms=10)
            ax_ret.plot(best["env_steps"], best["env_return"], "k*", ms=10)
            floor, demo_ret = r["demo_kl_floor"], r["demo_return"]
        ax_kl.axhline(floor, color="k", ls="--", label="demo noise floor")
        ax_kl.axhline(2 * floor, color="k", ls=":", label="2x floor (target)")
        ax_kl.set_yscale("log")
        ax_kl.set_xlabel("training env steps")
        ax_kl.set_ylabel("KL(demo || policy), 10 rollouts")
        ax_kl.set_title(f"'{group.name}' demonstrator: KL (star = kept snapshot)")
        ax_kl.legend()
        ax_ret.axhline(demo_ret, color="k", ls="--", label="demonstrator")
        ax_ret.axhspan(1.1 * demo_ret, 0.9 * demo_ret, color="k", alpha=0.1, label="±10 %")
        ax_ret.set_yscale("symlog")
        ax_ret.set_xlabel("training env steps")
        ax_ret.set_ylabel("env return (reference protocol, T=1000)")
        ax_ret.set_title(f"'{group.name}' demonstrator: return")
        ax_ret.legend()
    fig.suptitle("AIRL on InvertedPendulum from 3 x 1000 steps of a scripted expert")
    fig.tight_layout()
    out = ROOT / "docs" / "figures" / "airl_ip_learning.png"
    fig.savefig(out, dpi=100)
    print(out)


if __name__ == "__main__":
    main(*sys.argv[1:])
