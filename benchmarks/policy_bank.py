"""Benchmark: the stacked ``PolicyBank`` forward against a per-policy Python loop.

Times one forward of M prototype policies (garage-style Gaussian MLPs, hidden (32, 32)) on a
batch of observations, for each bank backend and for a plain loop over M standalone modules, on
one torch thread, under ``torch.no_grad()`` (as in collectors). Prints median microseconds over
repeats and the loop/bank ratio. Also times a full ``MixturePolicy`` step (bank forward, weight
checks, mixing, sampling) to show the overhead on top of the bank.

Numbers are wall-clock on whatever machine runs it; the development box is shared with other
jobs, so treat small differences as noise and rerun before quoting.

Usage::

    .venv/bin/python benchmarks/policy_bank.py                 # M=10, batch 128 and 1024
    .venv/bin/python benchmarks/policy_bank.py --num-prototypes 4 --batch 32 256 --repeats 500
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict

from torchrl_flair.modules.mixture_policy import MixturePolicy
from torchrl_flair.modules.policy_bank import PolicyBank
from torchrl_flair.modules.prototypes import GaussianMLPPrototype


def median_us(fn: Callable[[], object], repeats: int, warmup: int = 20) -> float:
    """Median wall time of ``fn()`` in microseconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e6


def run(num_prototypes: int, batches: list[int], obs_dim: int, act_dim: int, repeats: int) -> None:
    torch.manual_seed(0)
    prototypes = [GaussianMLPPrototype(obs_dim, act_dim) for _ in range(num_prototypes)]
    banks = {b: PolicyBank(prototypes, backend=b) for b in ("stacked", "vmap")}
    policy = MixturePolicy(banks["stacked"])

    def loop(obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        outs = [p(obs) for p in prototypes]
        return torch.stack([o[0] for o in outs], -2), torch.stack([o[1] for o in outs], -2)

    print(
        f"M={num_prototypes} prototypes, obs {obs_dim}, act {act_dim}, hidden (32, 32), "
        f"{torch.get_num_threads()} torch thread(s), median of {repeats}, microseconds"
    )
    header = f"{'batch':>6} {'loop':>9} {'stacked':>9} {'vmap':>9} {'loop/stacked':>13} "
    print(header + f"{'loop/vmap':>10} {'MixturePolicy':>14}")
    with torch.no_grad():
        for batch in batches:
            obs = torch.randn(batch, obs_dim)
            ref = loop(obs)[0]
            for bank in banks.values():  # same numbers before timing anything
                torch.testing.assert_close(bank(obs)[0], ref, atol=1e-5, rtol=0)
            td = TensorDict(
                observation=obs,
                mixture_weights=torch.distributions.Dirichlet(torch.ones(num_prototypes)).sample(
                    (batch,)
                ),
                batch_size=[batch],
            )
            t_loop = median_us(lambda obs=obs: loop(obs), repeats)
            t_stacked = median_us(lambda obs=obs: banks["stacked"](obs), repeats)
            t_vmap = median_us(lambda obs=obs: banks["vmap"](obs), repeats)
            t_policy = median_us(lambda td=td: policy(td), repeats)
            print(
                f"{batch:>6} {t_loop:>9.1f} {t_stacked:>9.1f} {t_vmap:>9.1f} "
                f"{t_loop / t_stacked:>12.2f}x {t_loop / t_vmap:>9.2f}x {t_policy:>14.1f}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-prototypes", type=int, default=10)
    parser.add_argument("--batch", type=int, nargs="+", default=[128, 1024])
    parser.add_argument("--obs-dim", type=int, default=8)
    parser.add_argument("--act-dim", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    run(args.num_prototypes, args.batch, args.obs_dim, args.act_dim, args.repeats)


if __name__ == "__main__":
    main()
