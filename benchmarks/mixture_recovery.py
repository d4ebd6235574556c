"""How well do the mixture searches recover known weights? L1 error per seed and budget.

A demonstration is recorded from a known mixture of a bank of scripted InvertedPendulum experts
(the slow recovery test's banks and weights, T = 1000, seed 11, ``--trajectories`` R), then the
reference and the GP search run for every seed and budget. Printed per run: the search's best
KL, ``L1 = ‖ŵ − w*‖₁`` of its best-KL weights, and ``L1_dn`` of the GP-denoised optimum (the
tried candidate with the lowest GP posterior mean, fitted to the search's whole history).
Medians at the end.

``--reeval N`` separates the two reasons a search can end far from the true weights: after each
run, its 10 best-KL candidates and the true weights are evaluated again on N fresh rollout
seeds (``mix_repeats`` episodes each). If a candidate's fresh KL is as low as the truth's, the
demonstration does not tell the two apart (identifiability); if only its search-time KL was
low, the search picked a lucky draw (winner's curse).

Usage::

    .venv/bin/python benchmarks/mixture_recovery.py                       # 5-bank, R = 3
    .venv/bin/python benchmarks/mixture_recovery.py --trajectories 10     # more demo data
    .venv/bin/python benchmarks/mixture_recovery.py --bank 3 --budgets 300 --seeds 10
    .venv/bin/python benchmarks/mixture_recovery.py --trajectories 10 --mix-repeats 6
    .venv/bin/python benchmarks/mixture_recovery.py --strategies gp --budgets 900 --reeval 8
    .venv/bin/python benchmarks/mixture_recovery.py --bank action5 --strategies gp,likelihood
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
    parser.add_argument(
        "--bank",
        choices=("3", "5", "action5"),
        default="5",
        help="3 / 5: the KL recovery test's banks; action5: tests/test_action_fit.py's bank",
    )
    parser.add_argument("--trajectories", type=int, default=3, help="R of the demonstration")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--budgets", default="225,900", help="episode budgets, comma-separated")
    parser.add_argument("--strategies", default="reference,gp")
    parser.add_argument("--mix-repeats", type=int, default=3, help="episodes per candidate")
    parser.add_argument("--num-envs", type=int, default=30, help="episodes per round")
    parser.add_argument("--reeval", type=int, default=0, help="fresh seeds for the top 10")
    args = parser.parse_args()
    torch.set_num_threads(1)
    sys.path.insert(0, str(ROOT / "tests"))
    from test_mixture_search import ENV, RECOVERY_WEIGHTS, _record, recovery_bank

    from torchrl_flair.divergence import knn_kl_divergence, knn_self_distances
    from torchrl_flair.mixture import (
        BatchedMixtureRollout,
        GaussianProcessStrategy,
        optimize_mixture,
    )
    from torchrl_flair.modules import PolicyBank

    print(f"# {machine_info()}\n# command: {command_line()}")
    if args.bank == "action5":
        from test_action_fit import ACTION_WEIGHTS5, action_bank5

        bank, w_true = PolicyBank(action_bank5()), torch.tensor(ACTION_WEIGHTS5)
    else:
        bank = PolicyBank(recovery_bank(int(args.bank)))
        w_true = torch.tensor(RECOVERY_WEIGHTS[int(args.bank)])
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

    states = demo["observation"].reshape(-1, demo["observation"].shape[-1]).float()
    rho = knn_self_distances(states)
    fresh = BatchedMixtureRollout(ENV, bank, horizon=1000)

    def reeval(result) -> dict:
        """Fresh-seed KL (mean, standard error) of the truth and of the 10 best candidates."""
        weights, kls = result.candidates()
        top = kls.argsort()[:10]
        cand = torch.cat([w_true[None], weights[top].float()])
        reps = args.mix_repeats
        runs = []
        for s in range(args.reeval):
            visited = fresh(cand.repeat_interleave(reps, 0), seed=10_000 + s)
            q = visited.reshape(len(cand), reps * visited.shape[-2], visited.shape[-1])
            runs.append(knn_kl_divergence(states, q, self_distances=rho))
        fresh_kl = torch.stack(runs)
        mean, se = fresh_kl.mean(0), fresh_kl.std(0) / args.reeval**0.5
        l1s = (weights[top].float() - w_true).abs().sum(-1)
        return {
            "truth_fresh": [round(float(mean[0]), 4), round(float(se[0]), 4)],
            "top10": [
                {
                    "kl": round(float(kls[j]), 4),
                    "l1": round(float(l1s[i]), 3),
                    "fresh": [round(float(mean[i + 1]), 4), round(float(se[i + 1]), 4)],
                }
                for i, j in enumerate(top.tolist())
            ],
            "as_good_as_truth": int((mean[1:] <= mean[0] + se[0]).sum()),
        }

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
                if args.reeval:
                    row["reeval"] = reeval(res)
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
            if args.reeval:
                far = [c for r in sel for c in r["reeval"]["top10"] if c["l1"] > 0.15]
                good = [
                    c
                    for r in sel
                    for c in r["reeval"]["top10"]
                    if c["l1"] > 0.15 and c["fresh"][0] <= r["reeval"]["truth_fresh"][0]
                ]
                print(
                    f"{'':>9} top-10 candidates with L1 > 0.15: {len(far)}, of which "
                    f"{len(good)} have a fresh KL <= the true weights' fresh KL"
                )


if __name__ == "__main__":
    main()
