"""Recovering known mixture weights from the demonstration's actions (no rollouts).

For each bank, a demonstration of the known weights is recorded with the reference protocol
(R = 3 trajectories of T = 1000 on InvertedPendulum, the action rule Σ w_m a_m) for each of
``--seeds`` recording seeds, and :func:`torchrl_flair.mixture.fit_mixture_weights` fits the
weights to its actions. Printed per bank: ``L1 = ‖ŵ − w*‖₁`` per seed, the median and maximum,
and the fit's time. Banks: the 3-prototype recovery bank, the slow KL-recovery test's
5-prototype bank (its mixed controllers differ mostly in gains, which the small states hardly
excite) and the action-recovery 5-bank of ``tests/test_action_fit.py`` (two of its styles
differ in action noise).

Usage::

    .venv/bin/python benchmarks/mixture_action_fit.py
    .venv/bin/python benchmarks/mixture_action_fit.py --seeds 10 --trajectories 1
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
from _common import command_line, machine_info

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="recording seeds (11, 12, ...)")
    parser.add_argument("--trajectories", type=int, default=3, help="R of each demonstration")
    parser.add_argument("--horizon", type=int, default=1000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    sys.path.insert(0, str(ROOT / "tests"))
    from test_action_fit import ACTION_WEIGHTS5, action_bank5
    from test_mixture_search import RECOVERY_WEIGHTS, _record, recovery_bank

    from torchrl_flair.mixture import fit_mixture_weights
    from torchrl_flair.modules import PolicyBank

    print(f"# {machine_info()}\n# command: {command_line()}")
    banks = {
        "3-bank (left, right, wide-sway)": (recovery_bank(3), RECOVERY_WEIGHTS[3]),
        "KL-test 5-bank (+ near-right-tight, soft)": (recovery_bank(5), RECOVERY_WEIGHTS[5]),
        "action 5-bank (+ quiet-right-sway, noisy-left)": (action_bank5(), ACTION_WEIGHTS5),
    }
    for name, (experts, weights) in banks.items():
        bank = PolicyBank(experts)
        w = torch.tensor(weights)
        errors, seconds = [], []
        for seed in range(11, 11 + args.seeds):
            demo = _record(bank, w, horizon=args.horizon, seed=seed, repeats=args.trajectories)
            t0 = time.perf_counter()
            fit = fit_mixture_weights(demo, bank)
            seconds.append(time.perf_counter() - t0)
            errors.append(float((fit.weights - w).abs().sum()))
        print(
            f"{name}: true {list(weights)} | L1 per seed "
            + " ".join(f"{e:.3f}" for e in errors)
            + f" | median {statistics.median(errors):.3f}, max {max(errors):.3f}, "
            f"<= 0.15 in {sum(e <= 0.15 for e in errors)}/{len(errors)} | fit "
            f"{statistics.median(seconds):.2f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
