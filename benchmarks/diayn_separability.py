"""Separability of a DIAYN skill set on fresh recording seeds (how much is the shipped seed's luck).

The heterogeneity ratio of a set (min off-diagonal KL / median within-demo floor, see
``torchrl_flair.datasets.heterogeneity``) is one draw: each floor is a single k-NN estimate
(trajectory 3 against trajectories 1–2) and the median of ten of them moves by ±30 % from one
recording seed to the next. This script re-records a skill policy's ``N × 3`` demonstrations on
several seeds and prints the ratio's median and range, at stride 1 and 2, for mean and sampled
actions. The policy is a shipped set's ``policy.safetensors`` (``--set``) or a DIAYN run's
checkpoint (``--checkpoint``).

Usage::

    .venv/bin/python benchmarks/diayn_separability.py --set lunar_diayn
    .venv/bin/python benchmarks/diayn_separability.py --checkpoint runs/diayn/x/seed0/checkpoint.pt
"""

from __future__ import annotations

import argparse
import statistics

import torch
from _common import command_line, machine_info


def _policy(args: argparse.Namespace):
    """(env name, actor, n_skills, horizon) from a shipped set or a checkpoint."""
    from torchrl_flair.diayn import DIAYNTrainer, make_skill_actor

    if args.checkpoint:
        trainer = DIAYNTrainer.load(args.checkpoint, progress=False)
        return trainer.env_name, trainer.actor, trainer.cfg.n_skills, args.horizon
    from safetensors.torch import load_file

    from torchrl_flair.datasets import dataset_path, load_dataset
    from torchrl_flair.envs import make_env

    demos = load_dataset(args.set)
    if demos.metadata.get("source") != "diayn":
        raise SystemExit(f"{args.set} is not a DIAYN set (source {demos.metadata.get('source')!r})")
    # the actor's sizes follow from its weights: [hidden..., out] x [obs_dim + n_skills, ...]
    state = load_file(str(dataset_path(args.set) / "policy.safetensors"))
    layers = sorted((int(k.split(".")[-2]), v) for k, v in state.items() if k.endswith("weight"))
    weights = [v for _, v in layers]
    obs_dim = int(demos[0]["observation"].shape[-1])
    n_skills = int(weights[0].shape[1]) - obs_dim
    if demos.metadata.get("skills", list(range(n_skills))) != list(range(n_skills)):
        raise SystemExit(f"{args.set} keeps a selection of skills; pass --checkpoint instead")
    env_name = str(demos.env_name)
    spec = make_env(env_name, num_envs=1, batched=True).action_spec_unbatched
    actor = make_skill_actor(obs_dim, n_skills, spec, [int(w.shape[0]) for w in weights[:-1]])
    actor.load_state_dict(state)
    return env_name, actor, n_skills, int(demos.horizon)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--set", help="a shipped DIAYN set, e.g. lunar_diayn")
    src.add_argument("--checkpoint", help="a recipes/diayn.py checkpoint.pt")
    parser.add_argument("--seeds", type=int, default=6, help="recording seeds first, first+1, ...")
    parser.add_argument("--first-seed", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--horizon", type=int, default=500, help="with --checkpoint")
    args = parser.parse_args()
    torch.set_num_threads(1)
    from torchrl_flair.datasets import heterogeneity
    from torchrl_flair.diayn import skill_rollout

    env_name, actor, n_skills, horizon = _policy(args)
    print(f"# {command_line()}\n# {machine_info()}")
    print(
        f"# {env_name}: {n_skills} skills x {args.repeats} x {horizon}, seeds "
        f"{args.first_seed}..{args.first_seed + args.seeds - 1}"
    )
    print("| actions | stride | median ratio | min | max | median floor | median min off-diag |")
    print("|---|---|---|---|---|---|---|")
    for deterministic in (True, False):
        rows: dict[int, list[dict]] = {1: [], 2: []}
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            td = skill_rollout(
                env_name,
                actor,
                n_skills,
                repeats=args.repeats,
                horizon=horizon,
                seed=seed,
                deterministic=deterministic,
            )
            states = [td[k]["observation"] for k in range(n_skills)]
            for stride in rows:
                rows[stride].append(heterogeneity(states, stride=stride))
        for stride, hs in rows.items():
            ratios = [h["ratio"] for h in hs]
            floor = statistics.median(h["median_floor"] for h in hs)
            off = statistics.median(h["min_off_diagonal"] for h in hs)
            print(
                f"| {'mean' if deterministic else 'sampled'} | {stride} | "
                f"{statistics.median(ratios):.2f} | {min(ratios):.2f} | {max(ratios):.2f} | "
                f"{floor:.2f} | {off:.2f} |"
            )


if __name__ == "__main__":
    main()
