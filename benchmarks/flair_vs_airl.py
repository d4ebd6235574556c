"""FLAIR against AIRL on every demonstration, the paper's protocol (Table 1 / Q5 "sample
efficiency") on a finished FLAIR run.

For every demonstration of the run's stream, AIRL is trained from scratch on that
demonstration alone with the run's own AIRL config and the learner's seed rule for the
demonstration (so wherever FLAIR trained a candidate, this AIRL run is that candidate: same
seed, config and demonstration; measured equal KLs on ``ip_diayn``). Both sides are then
measured the same way:

* **decision KL** — :meth:`FLAIR.score_policy <torchrl_flair.learner.FLAIR>` (the learner's
  candidate protocol: ``search.mix_repeats`` rollouts pooled, k-NN KL). For FLAIR the KL it
  kept when it decided (mixture or new strategy).
* **evaluation** — :func:`torchrl_flair.metrics.evaluate` with the run's evaluation episodes and
  seed (10 rollouts of exactly T steps): mean env return and mean per-rollout KL. For FLAIR the
  run's ``metrics.json`` (the final learner: after the last MSRD phase).
* **episodes** — env episodes spent on the demonstration: FLAIR's over all its phases for that
  demonstration (action fit, search, AIRL candidate, MSRD), AIRL's training episodes plus the
  scoring rollouts, as the learner counts a candidate's.

AIRL results are cached per demonstration (``--cache``, default ``RUN/airl_baseline/``), so an
interrupted benchmark continues where it stopped and ``--workers`` processes can share the
demonstrations.

Examples:
    cd benchmarks && ../.venv/bin/python flair_vs_airl.py ../runs/flair/ip_diayn/seed0 \\
        --workers 2 --json results/flair_vs_airl_ip_diayn_seed0.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from _common import command_line, machine_info


def _run_config(run_dir: Path) -> dict:
    import yaml

    return yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())


def _load(run_dir: Path):
    """The run's learner and its stream in arrival order (checked against the learner's
    fingerprints, so AIRL trains on exactly the demonstrations FLAIR saw)."""
    from torchrl_flair.learner import FLAIR
    from torchrl_flair.recipe import load_demonstrations

    stream = json.loads((run_dir / "stream.json").read_text())
    cfg = _run_config(run_dir).get("stream", {})
    demos = load_demonstrations(
        stream["path"],
        env=stream.get("env"),
        horizon=cfg.get("horizon"),
        repeats=cfg.get("repeats", 3),
    )
    order = stream.get("order") or list(range(len(demos)))
    demos = [demos[i] for i in order]
    learner = FLAIR.load(run_dir / "checkpoint.pt", progress=False, demonstrations=demos)
    return learner, demos, stream


def airl_on_demo(run_dir: str, index: int, episodes: int, eval_seed: int) -> dict:
    """Trains and measures AIRL on the stream's ``index``-th demonstration (one process)."""
    import torch

    from torchrl_flair.learner.pieces import STREAM_AIRL, STREAM_SCORE
    from torchrl_flair.metrics import evaluate
    from torchrl_flair.modules import PolicyBank

    torch.set_num_threads(1)
    learner, demos, _ = _load(Path(run_dir))
    demo = demos[index]
    start = time.process_time()
    torch.manual_seed(learner._seed_for(index, STREAM_AIRL))
    candidate = learner._train_airl(
        demo, learner.config.airl, seed=learner._seed_for(index, STREAM_AIRL), progress=False
    )
    kl = learner.score_policy(demo, candidate.policy, seed=learner._seed_for(index, STREAM_SCORE))
    table = evaluate(
        PolicyBank([candidate.policy]), torch.ones(1, 1), [demo], learner.env_name,
        episodes=episodes, seed=eval_seed,
    )  # fmt: skip
    return {
        "demo": index,
        "decision_kl": kl,
        "return": float(table["return"][0]),
        "kl": float(table["kl"][0]),
        "episodes": int(candidate.episodes) + learner.config.search.mix_repeats,
        "cpu_seconds": round(time.process_time() - start, 1),
    }


def _cached(cache: Path, index: int) -> dict | None:
    path = cache / f"demo{index}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def run_airl(args: argparse.Namespace, n: int, episodes: int, eval_seed: int) -> list[dict]:
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    todo = [i for i in range(n) if _cached(cache, i) is None]
    print(f"AIRL on {len(todo)} of {n} demonstrations ({n - len(todo)} cached in {cache})")

    def keep(row: dict) -> None:
        tmp = cache / f".demo{row['demo']}.json.tmp"
        tmp.write_text(json.dumps(row, indent=1))
        tmp.replace(cache / f"demo{row['demo']}.json")
        print(f"  demo {row['demo']}: AIRL decision KL {row['decision_kl']:.3g}, return "
              f"{row['return']:.4g}, {row['episodes']} episodes, {row['cpu_seconds']} CPU s",
              flush=True)  # fmt: skip

    if args.workers <= 1:
        for i in todo:
            keep(airl_on_demo(args.run, i, episodes, eval_seed))
    else:
        with ProcessPoolExecutor(args.workers) as pool:
            futures = [pool.submit(airl_on_demo, args.run, i, episodes, eval_seed) for i in todo]
            for f in futures:
                keep(f.result())
    return [_cached(cache, i) for i in range(n)]


def flair_rows(run_dir: Path) -> list[dict]:
    """FLAIR's side per arrival position: the decision's kept KL and episodes, and the run's
    final evaluation (``metrics.json``, keyed by the set's demonstration index)."""
    from torchrl_flair.report import read_decisions

    path = run_dir / "metrics.json"
    metrics = json.loads(path.read_text()) if path.is_file() else {}
    per_demo = {int(r["demo"]): r for r in metrics.get("per_demo") or []}
    stream = json.loads((run_dir / "stream.json").read_text())
    decisions = read_decisions(run_dir / "decisions.jsonl")
    order = stream.get("order") or list(range(len(decisions)))
    rows = []
    for j, d in enumerate(decisions):
        kept = d["mixture_kl"] if d["kind"] == "mixture" else d["new_strategy_kl"]
        m = per_demo.get(int(order[j]), {})
        rows.append({
            "demo": j, "kind": d["kind"], "decision_kl": kept, "kl_floor": d.get("kl_floor"),
            "return": m.get("return"), "kl": m.get("kl"), "demo_return": m.get("demo_return"),
            "episodes": int(sum((d.get("episodes") or {}).values())),
        })  # fmt: skip
    return rows


def _g(x: float | None, fmt: str = ".3g") -> str:
    return "–" if x is None or not math.isfinite(x) else format(x, fmt)


def markdown(flair: list[dict], airl: list[dict]) -> str:
    lines = [
        "| demo | FLAIR decision | FLAIR KL | AIRL KL | floor | FLAIR eval KL | AIRL eval KL "
        "| demo return | FLAIR return | AIRL return | FLAIR episodes | AIRL episodes |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for f, a in zip(flair, airl, strict=True):
        lines.append(
            f"| {f['demo']} | {f['kind'].replace('_', ' ')} | {_g(f['decision_kl'])} | "
            f"{_g(a['decision_kl'])} | {_g(f['kl_floor'])} | {_g(f['kl'])} | {_g(a['kl'])} | "
            f"{_g(f['demo_return'], '.4g')} | {_g(f['return'], '.4g')} | "
            f"{_g(a['return'], '.4g')} | {f['episodes']} | {a['episodes']} |"
        )
    summary = summarize(flair, airl)
    lines += [
        "",
        f"Strategies learned: {summary['strategies']} of {len(flair)} demonstrations. Episodes: "
        f"FLAIR {summary['flair_episodes']}, AIRL on every demonstration "
        f"{summary['airl_episodes']} → **{summary['fewer']:.1%} fewer**. Mean decision KL FLAIR "
        f"{summary['flair_kl']:.3g} vs AIRL {summary['airl_kl']:.3g}; FLAIR's KL ≤ AIRL's on "
        f"{summary['flair_kl_le']} of {len(flair)}; mean eval KL {summary['flair_eval_kl']:.3g} "
        f"vs {summary['airl_eval_kl']:.3g}.",
    ]
    return "\n".join(lines)


def summarize(flair: list[dict], airl: list[dict]) -> dict:
    def finite(x: float | None) -> bool:
        return x is not None and math.isfinite(x)

    def mean(rows: list[dict], key: str) -> float:
        vals = [r[key] for r in rows if finite(r.get(key))]
        return sum(vals) / len(vals) if vals else math.nan

    fe, ae = sum(r["episodes"] for r in flair), sum(r["episodes"] for r in airl)
    return {
        "strategies": sum(r["kind"] == "new_strategy" for r in flair),
        "flair_episodes": fe,
        "airl_episodes": ae,
        "fewer": 1.0 - fe / ae if ae else math.nan,
        "flair_kl": mean(flair, "decision_kl"),
        "airl_kl": mean(airl, "decision_kl"),
        "flair_kl_le": sum(
            finite(f["decision_kl"])
            and finite(a["decision_kl"])
            and f["decision_kl"] <= a["decision_kl"]
            for f, a in zip(flair, airl, strict=True)
        ),
        "flair_eval_kl": mean(flair, "kl"),
        "airl_eval_kl": mean(airl, "kl"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", help="a FLAIR run folder (flair run / recipes/flair.py)")
    parser.add_argument("--workers", type=int, default=1, help="AIRL processes (1 thread each)")
    parser.add_argument("--cache", default=None, help="per-demo AIRL results (RUN/airl_baseline)")
    parser.add_argument("--airl-only", action="store_true", help="train the AIRL side only")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    run_dir = Path(args.run)
    missing = [n for n in ("stream.json", "decisions.jsonl", "checkpoint.pt", ".hydra/config.yaml")
               if not (run_dir / n).is_file()]  # fmt: skip
    if missing:
        raise SystemExit(f"{run_dir} is not a FLAIR run folder (missing {', '.join(missing)})")
    args.cache = args.cache or str(run_dir / "airl_baseline")
    from torchrl_flair.report import read_decisions

    ev = _run_config(run_dir).get("evaluation", {})
    n = len(read_decisions(run_dir / "decisions.jsonl"))  # what the run has observed so far
    if n == 0:
        raise SystemExit(f"{run_dir}: the run has no decisions yet")
    airl = run_airl(args, n, int(ev.get("episodes", 10)), int(ev.get("seed", 0)))
    if args.airl_only:
        return
    flair = flair_rows(run_dir)
    text = markdown(flair, airl)
    print(text)
    if args.json:
        out = {
            "command": command_line(),
            "machine": machine_info(),
            "run": str(run_dir),
            "flair": flair,
            "airl": airl,
            "summary": summarize(flair, airl),
            "markdown": text,
        }
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
