"""AIRL training-loop speed: env-steps/s against the raw env, and time per phase.

Measures, in one run on InvertedPendulum (reference protocol):

* raw single-env gymnasium steps/s (``flair_envs/InvertedPendulumRef-v0``, random actions);
* the AIRL loop's env-steps/s over whole iterations (collect + discriminator + PPO), and the
  seconds per iteration spent collecting, in the discriminator steps and in the PPO update.

The discriminator defaults to the IP recipe's 40 steps of 128 + 128 transitions
(``recipes/config/airl/inverted_pendulum.yaml``); ``--disc-steps 10 --disc-batch 32`` gives the
reference's.

Run: ``python benchmarks/airl_speed.py`` (``--quick`` for a smoke run).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import torch
from _common import command_line, machine_info, raw_gymnasium_rate


def raw_rate(steps: int) -> float:
    return raw_gymnasium_rate("flair_envs/InvertedPendulumRef-v0", steps, repeats=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--disc-steps", type=int, default=40)
    parser.add_argument("--disc-batch", type=int, default=128)
    args = parser.parse_args()
    torch.set_num_threads(1)
    from flair_envs.experts import expert_actor, inverted_pendulum_styles

    from torchrl_flair.data import DemonstrationSet
    from torchrl_flair.envs import make_env
    from torchrl_flair.training import AIRLConfig, AIRLTrainer, PPOConfig

    iters = 2 if args.quick else args.iterations
    num_envs, horizon = (4, 100) if args.quick else (40, 250)
    torch.manual_seed(0)
    demo = DemonstrationSet.record(
        make_env("InvertedPendulum", num_envs=3, seed=1),
        [expert_actor(inverted_pendulum_styles(2)[1])],
        repeats=3,
    )[0]
    cfg = AIRLConfig(
        iterations=iters,
        train_horizon=horizon,
        eval_every=10_000,
        init_log_std=-0.5,
        disc_steps=args.disc_steps,
        disc_batch=args.disc_batch,
        ppo=PPOConfig(num_envs=num_envs, minibatch_size=500, lr=1e-3),
    )
    trainer = AIRLTrainer(demo, "InvertedPendulum", cfg, seed=0, progress=False)
    # time the phases of each iteration through the trainer's own pieces
    phases = {"collect": [], "discriminator": [], "generator": []}
    steps = 0
    wall = time.perf_counter()
    for _ in range(iters):
        t0 = time.perf_counter()
        batch = trainer.generator.collect()
        t1 = time.perf_counter()
        trainer._discriminator_update(batch)
        t2 = time.perf_counter()
        trainer.generator.update(batch, reward_fn=trainer._reward_fn)
        t3 = time.perf_counter()
        phases["collect"].append(t1 - t0)
        phases["discriminator"].append(t2 - t1)
        phases["generator"].append(t3 - t2)
        steps += batch.numel()
    wall = time.perf_counter() - wall
    raw = raw_rate(5000 if args.quick else 20000)
    loop = steps / wall
    print(f"# AIRL speed | {machine_info()}")
    print(f"# command: {command_line()}")
    print(
        f"# batch: {num_envs} envs x {horizon} steps = {num_envs * horizon} steps/iteration, "
        f"{iters} iterations; discriminator {args.disc_steps} steps x {args.disc_batch} + "
        f"{args.disc_batch} transitions"
    )
    print(f"raw gymnasium IP (1 env)      {raw:10.0f} steps/s")
    print(f"AIRL loop (collect+D+PPO)     {loop:10.0f} steps/s  ({loop / raw:.2f}x raw)")
    for name, ts in phases.items():
        print(f"  {name:14s} median {statistics.median(ts):6.2f} s/iteration")
    collect = sum(phases["collect"])
    print(
        f"collection alone              {steps / collect:10.0f} steps/s  "
        f"({steps / collect / raw:.2f}x raw)"
    )


if __name__ == "__main__":
    main()
