"""How identifiable are mixture weights from states? KL at the true weights vs. nearby weights.

For a demonstration recorded from a known mixture ``w*`` of a bank of scripted IP experts, this
script estimates KL(demo ‖ rollouts) at ``w*`` and at random simplex points ``w* + δ`` with
``‖δ‖₁ = r`` (δ sums to 0), ``mix_repeats`` episodes each, for a few rollout seeds. If some
``δ`` of sizable ``r`` give a KL as low as ``w*`` itself, no KL-driven search can recover ``w*``
to better than ``r`` — the weights are not identifiable from the states at this estimator's
resolution. The flattest directions found are printed.

Usage::

    .venv/bin/python benchmarks/mixture_identifiability.py            # the 5-prototype bank
    .venv/bin/python benchmarks/mixture_identifiability.py --bank 3   # the 3-prototype bank
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from _common import command_line, machine_info

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bank", type=int, choices=(3, 5), default=5)
    parser.add_argument("--per-radius", type=int, default=6, help="random directions per r")
    parser.add_argument("--seeds", type=int, default=2, help="rollout seeds")
    parser.add_argument("--repeats", type=int, default=3, help="episodes per candidate")
    args = parser.parse_args()
    torch.set_num_threads(1)
    sys.path.insert(0, str(ROOT / "tests"))
    from test_mixture_search import ENV, RECOVERY_WEIGHTS, _record, recovery_bank

    from torchrl_flair.divergence import knn_kl_divergence
    from torchrl_flair.mixture import BatchedMixtureRollout
    from torchrl_flair.modules import PolicyBank

    print(f"# {machine_info()}\n# command: {command_line()}")
    experts = recovery_bank(args.bank)
    w_true = torch.tensor(RECOVERY_WEIGHTS[args.bank])
    print(f"bank: {[e.name for e in experts]}, true weights {w_true.tolist()}")
    bank = PolicyBank(experts)
    demo = _record(bank, w_true, horizon=1000, seed=11)  # as the slow recovery test
    p = demo["observation"].reshape(-1, demo["observation"].shape[-1])
    gen = torch.Generator().manual_seed(0)
    cands, radii = [w_true], [0.0]
    for r in (0.15, 0.3, 0.5):
        for _ in range(args.per_radius):
            while True:
                d = torch.randn(len(experts), generator=gen)
                d = (d - d.mean()) / (d - d.mean()).abs().sum() * r
                if bool((w_true + d >= 0).all()):
                    break
            cands.append(w_true + d)
            radii.append(r)
    weights = torch.stack(cands)
    rollout = BatchedMixtureRollout(ENV, bank, horizon=1000)
    kls = []
    for seed in range(args.seeds):
        states = rollout(weights.repeat_interleave(args.repeats, 0), seed=seed)
        q = states.reshape(len(cands), args.repeats * states.shape[1], states.shape[-1])
        kls.append(knn_kl_divergence(p.expand(len(cands), *p.shape), q))
    kl = torch.stack(kls).mean(0)
    print(f"KL at the true weights (mean of {args.seeds} seeds): {float(kl[0]):.3f}")
    for r in (0.15, 0.3, 0.5):
        idx = [i for i, x in enumerate(radii) if x == r]
        vals = ", ".join(f"{float(kl[i]):.3f}" for i in idx)
        print(f"L1 {r:.2f} away: KL {vals}")
    flat = [i for i in range(1, len(cands)) if kl[i] <= 1.2 * kl[0]]
    for i in sorted(flat, key=lambda i: -radii[i]):
        delta = [round(x, 3) for x in (cands[i] - w_true).tolist()]
        print(f"flat: L1 {radii[i]:.2f}, KL {float(kl[i]):.3f}, delta {delta}")
    if not flat:
        print("no direction tried is as good as the truth (within 20 %)")


if __name__ == "__main__":
    main()
