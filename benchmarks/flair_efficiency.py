"""Episodes to model a demonstration: FLAIR's mixture against AIRL trained on it (paper Q5).

For every demonstration a finished FLAIR run explained by a mixture without training an AIRL
candidate (its KL met ε), AIRL (the run's own AIRL config and seed rule) is trained from
scratch on that demonstration and scored every
``--every`` iterations with the learner's own candidate protocol
(:meth:`FLAIR.score_policy <torchrl_flair.learner.FLAIR>`: ``search.mix_repeats`` rollouts of T
steps pooled, the search's k-NN KL). The first evaluation whose KL is at most the mixture's KL
gives the episodes AIRL needed to model the demonstration as well as FLAIR did (training
episodes up to that iteration; evaluation rollouts are not counted for either side). FLAIR's
episodes are its action fit (none) and search episodes for that demonstration. This is the
paper's Q5 / Fig. "efficiency" protocol with the KL in place of the log-likelihood (the
learner's decisions use the KL).

Examples:
    cd benchmarks && ../.venv/bin/python flair_efficiency.py \\
        ../runs/flair/inverted_pendulum/seed0 --json results/flair_efficiency_seed0.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from _common import command_line, machine_info


def airl_episodes_to_match(learner, demo, target: float, *, seed: int, every: int, limit: int):
    """``(episodes, kl history)``: training episodes until the KL is <= ``target`` (None: not
    within ``limit`` iterations)."""
    from torchrl_flair.training import AIRLTrainer

    cfg = dataclasses.replace(learner.config.airl, iterations=limit, eval_every=every)
    trainer = AIRLTrainer(demo, learner.env_name, cfg, seed=seed, progress=False)
    history = []
    for it in range(every, limit + 1, every):
        trainer.train(it)
        kl = learner.score_policy(demo, trainer.eval_policy, seed=seed + it)
        history.append({"iteration": it, "episodes": it * cfg.ppo.num_envs, "kl": kl})
        print(f"    AIRL iteration {it}: KL {kl:.4g} (target {target:.4g})", flush=True)
        if kl <= target:
            return it * cfg.ppo.num_envs, history
    return None, history


def run(args: argparse.Namespace) -> dict:
    import torch

    from torchrl_flair.learner import FLAIR
    from torchrl_flair.recipe import load_demonstrations
    from torchrl_flair.report import read_decisions

    torch.set_num_threads(1)
    run_dir = Path(args.run)
    stream = json.loads((run_dir / "stream.json").read_text())
    demos = load_demonstrations(stream["path"], env=stream.get("env"))
    learner = FLAIR.load(run_dir / "checkpoint.pt", progress=False)
    rows = []
    # the mixtures FLAIR accepted without training a candidate (KL <= ε): where a candidate was
    # trained and lost (a failed AIRL run), FLAIR paid the AIRL episodes itself
    mixtures = [
        d
        for d in read_decisions(run_dir / "decisions.jsonl")
        if d["kind"] == "mixture" and not (d.get("episodes") or {}).get("airl")
    ]
    for n, d in enumerate(mixtures):
        demo = demos[int(d["demo"])]
        flair_eps = int(sum((d.get("episodes") or {}).get(p, 0) for p in ("fit", "search")))
        print(f"demo {d['demo']} ({n + 1}/{len(mixtures)}): FLAIR mixture KL "
              f"{d['mixture_kl']:.4g} in {flair_eps} episodes", flush=True)  # fmt: skip
        t0 = time.process_time()
        eps, history = airl_episodes_to_match(
            learner, demo, float(d["mixture_kl"]), seed=args.seed + int(d["demo"]),
            every=args.every, limit=args.limit,
        )  # fmt: skip
        rows.append(
            {
                "demo": int(d["demo"]),
                "mixture_kl": d["mixture_kl"],
                "flair_episodes": flair_eps,
                "airl_episodes": eps,
                "reduction": None if eps is None else 1.0 - flair_eps / eps,
                "airl_cpu_seconds": round(time.process_time() - t0, 1),
                "history": history,
            }
        )
    return {"command": command_line(), "machine": machine_info(), "run": str(run_dir),
            "airl_episodes_limit": args.limit * learner.config.airl.ppo.num_envs,
            "rows": rows}  # fmt: skip


def markdown(result: dict, limit_episodes: int) -> str:
    lines = [
        "| demo | FLAIR mixture KL | FLAIR episodes | AIRL episodes to that KL | fewer |",
        "|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        airl = f"> {limit_episodes}" if r["airl_episodes"] is None else str(r["airl_episodes"])
        fewer = "–" if r["reduction"] is None else f"{r['reduction']:.1%}"
        lines.append(
            f"| {r['demo']} | {r['mixture_kl']:.3g} | {r['flair_episodes']} | {airl} | {fewer} |"
        )
    flair = sum(r["flair_episodes"] for r in result["rows"])
    airl = sum(r["airl_episodes"] or limit_episodes for r in result["rows"])
    lines += ["", f"Total: FLAIR {flair} episodes, AIRL ≥ {airl} ({1 - flair / airl:.1%} fewer)."]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a finished FLAIR run folder (flair run / recipes/flair.py)")
    parser.add_argument("--every", type=int, default=5, help="AIRL iterations between scores")
    parser.add_argument("--limit", type=int, default=100, help="AIRL iterations at most")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    result = run(args)
    text = markdown(result, result["airl_episodes_limit"])
    print(text)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({**result, "markdown": text}, indent=1))


if __name__ == "__main__":
    main()
