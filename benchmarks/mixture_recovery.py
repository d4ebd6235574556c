"""How well do the mixture searches recover known weights? L1 error per seed and budget.

A demonstration is recorded from a known mixture of a bank of scripted InvertedPendulum experts
(the slow recovery test's banks and weights, T = 1000, seed 11, ``--trajectories`` R), then the
reference and the GP search run for every seed and budget. Printed per run: the search's best
KL, ``L1 = ‖ŵ − w*‖₁`` of its best-KL weights, and ``L1_dn`` of the GP-denoised optimum (the
tried candidate with the lowest GP posterior mean, fitted to the search's whole history).
Medians at the end.

Usage::

    .venv/bin/python benchmarks/mixture_recovery.py                       # 5-bank, R = 3
    .venv/bin/python benchmarks/mixture_recovery.py --trajectories 10     # more demo data
    .venv/bin/python benchmarks/mixture_recovery.py --bank 3 --budgets 300 --seeds 10
    .venv/bin/python benchmarks/mixture_recovery.py --trajectories 10 --mix-repeats 6
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch
from _common import command_line, machine_info

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bank", type=int, choices=(3, 5), default=5)
    parser.add_argument("--trajectories", type=int, default=3, help="R of the demonstration")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--budgets", default="225,900", help="episode budgets, comma-separated")
    parser.add_argument("--strategies", default="reference,gp")
    parser.add_argument("--mix-repeats", type=int, default=3, help="episodes per candidate")
    parser.add_argument("--num-envs", type=int, default=30, help="episodes per round")
    args = parser.parse_args()
    torch.set_num_threads(1)
    sys.path.insert(0, str(ROOT / "tests"))
    from test_mixture_search import ENV, RECOVERY_WEIGHTS, _record, recovery_bank

    from torchrl_flair.mixture import GaussianProcessStrategy, optimize_mixture
    from torchrl_flair.modules import PolicyBank

    print(f"# {machine_info()}\n# command: {command_line()}")
    bank = PolicyBank(recovery_bank(args.bank))
    w_true = torch.tensor(RECOVERY_WEIGHTS[args.bank])
    demo = _record(bank, w_true, horizon=1000, seed=11, repeats=args.trajectories)
    print(
        f"# bank {args.bank}, true weights {[round(w, 3) for w in w_true.tolist()]}, demo "
        f"{list(demo.batch_size)}, mix_repeats {args.mix_repeats}, num_envs {args.num_envs}"
    )
    gp = GaussianProcessStrategy()

    def denoised(result) -> torch.Tensor:
        fit = gp.fit(result.history)
        mean, _ = gp.posterior(fit, fit["x"])
        return fit["x"][torch.argmin(mean)].float()

    budgets = [int(b) for b in args.budgets.split(",")]
    strategies = args.strategies.split(",")
    rows = []
    for seed in range(args.seeds):
        for strategy in strategies:
            for budget in budgets:
                start = time.perf_counter()
                res = optimize_mixture(
                    demo,
                    bank,
                    ENV,
                    max_episodes=budget,
                    mix_repeats=args.mix_repeats,
                    num_envs=args.num_envs,
                    strategy=strategy,
                    epsilon=1e-3,
                    seed=seed,
                    progress=False,
                )
                row = {
                    "seed": seed,
                    "strategy": strategy,
                    "budget": budget,
                    "kl": round(res.kl, 4),
                    "l1": round(float((res.weights - w_true).abs().sum()), 3),
                    "l1_dn": round(float((denoised(res) - w_true).abs().sum()), 3),
                    "seconds": round(time.perf_counter() - start, 1),
                }
                rows.append(row)
                print(json.dumps(row), flush=True)
    for strategy in strategies:
        for budget in budgets:
            sel = [r for r in rows if r["strategy"] == strategy and r["budget"] == budget]
            print(
                f"{strategy:>9} {budget:>5} episodes: median L1 "
                f"{statistics.median(r['l1'] for r in sel):.3f}, denoised "
                f"{statistics.median(r['l1_dn'] for r in sel):.3f}, median KL "
                f"{statistics.median(r['kl'] for r in sel):.4f} ({len(sel)} seeds)"
            )


if __name__ == "__main__":
    main()
