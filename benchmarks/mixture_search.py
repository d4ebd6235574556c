"""Benchmark of the mixture search: throughput, KL share, episodes-to-KL and the simplex figure.

On InvertedPendulum with three scripted style experts (``left``, ``right``, ``wide-sway``) and
a demonstration of the mixture ``(0.2, 0.5, 0.3)`` (R = 3 trajectories of T steps):

(a) mixture-search env-steps/s *including* the mixture-policy forwards and the KL estimates,
    for several ``num_envs``, against raw single-env gymnasium steps/s with random actions
    (``gym.make("flair_envs/InvertedPendulumRef-v0")``) measured in the same run (goal ≥ 0.5×);
(b) the share of the search's wall time spent in KL estimation (goal < 10 %), in this process
    alone (``kl_processes=0``) and shared with ``--kl-processes`` worker processes;
(c) best-KL-so-far against episodes for ``strategy="reference"`` (budget B) and the better
    searches ``"gp"`` and ``"cem"`` (budget B/4), median and quartiles over seeds ->
    ``docs/figures/mixture_episodes_to_kl.png``, plus the episodes each better search needs to
    reach the reference's final KL;
(--figures) the KL landscape over the 2-simplex (a grid of weights evaluated in one batched
    rollout and one batched KL call) with the candidates of both strategies on top ->
    ``docs/figures/mixture_simplex.png``.

Run: ``python benchmarks/mixture_search.py`` (``--quick`` for a smoke run, ``--figures`` for the
simplex figure too, ``--no-curves`` to skip (c)). Timings are wall-clock on one torch thread.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import numpy as np
import torch
from _common import command_line, machine_info, raw_gymnasium_rate
from torchrl.envs import TransformedEnv

import torchrl_flair.divergence as divergence
from torchrl_flair.envs import make_env
from torchrl_flair.mixture import BatchedMixtureRollout, KLProcessPool, optimize_mixture
from torchrl_flair.modules import MixturePolicy, MixtureWeightsPrimer, PolicyBank

ENV = "InvertedPendulum"
STYLES = ("left", "right", "wide-sway")
TRUE_W = torch.tensor([0.2, 0.5, 0.3])
FIGURES = Path(__file__).resolve().parent.parent / "docs" / "figures"


def make_problem(horizon: int, seed: int = 11) -> tuple[PolicyBank, object]:
    from flair_envs.experts import inverted_pendulum_styles

    table = {e.name: e for e in inverted_pendulum_styles(10)}
    bank = PolicyBank([table[n] for n in STYLES])
    env = TransformedEnv(
        make_env(ENV, num_envs=3, seed=seed, horizon=horizon), MixtureWeightsPrimer(TRUE_W)
    )
    torch.manual_seed(seed)
    with torch.no_grad():
        demo = env.rollout(horizon, MixturePolicy(bank), break_when_any_done=False)
    return bank, demo


def raw_rate(steps: int, repeats: int) -> float:
    return raw_gymnasium_rate("flair_envs/InvertedPendulumRef-v0", steps, repeats=repeats)


class TimedRollout(BatchedMixtureRollout):
    """The default rollout factory, timing its calls."""

    seconds = 0.0

    def __call__(self, weights, *, seed):
        start = time.perf_counter()
        try:
            return super().__call__(weights, seed=seed)
        finally:
            self.seconds += time.perf_counter() - start


class TimedKL:
    """Wraps the estimator entry points the search calls (``divergence.knn_kl_divergence``
    every round, ``divergence.knn_self_distances`` once per search, ``KLProcessPool.__call__``
    every round with worker processes) with one timer; nested calls count once."""

    NAMES = ("knn_kl_divergence", "knn_self_distances")

    def __init__(self) -> None:
        self.inner = {name: getattr(divergence, name) for name in self.NAMES}
        self.pool_call = KLProcessPool.__call__
        self.seconds = 0.0
        self.depth = 0

    def wrap(self, fn):
        def timed(*args, **kwargs):
            self.depth += 1
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.depth -= 1
                if self.depth == 0:
                    self.seconds += time.perf_counter() - start

        return timed

    def install(self) -> None:
        for name in self.NAMES:
            setattr(divergence, name, self.wrap(self.inner[name]))
        KLProcessPool.__call__ = self.wrap(self.pool_call)

    def uninstall(self) -> None:
        for name, fn in self.inner.items():
            setattr(divergence, name, fn)
        KLProcessPool.__call__ = self.pool_call


def throughput(
    bank, demo, horizon: int, num_envs: int, rounds: int, kl_processes: int = 0
) -> dict[str, float]:
    """One reference search of ``rounds`` full rounds; steps/s and the time split."""
    rollout = TimedRollout(ENV, bank, horizon=horizon)
    rollout(torch.full((num_envs, len(bank)), 1 / len(bank)), seed=0)  # build the env, warm up
    rollout.seconds = 0.0
    timed = TimedKL()
    timed.install()
    try:
        start = time.perf_counter()
        result = optimize_mixture(
            demo,
            bank,
            epsilon=1e-9,
            max_episodes=num_envs * rounds,
            num_envs=num_envs,
            rollout=rollout,
            progress=False,
            kl_processes=kl_processes,
        )
        wall = time.perf_counter() - start
    finally:
        timed.uninstall()
    return {
        "steps_per_s": result.env_steps / wall,
        "wall": wall,
        "kl": timed.seconds / wall,
        "rollout": rollout.seconds / wall,
    }


BETTER = ("gp", "cem")  # the better searches, run on a quarter of the reference's budget


def curves(bank, demo, seeds: int, budget: int) -> dict[str, list]:
    out: dict[str, list] = {"reference": [], **{s: [] for s in BETTER}}
    for seed in range(seeds):
        for strategy in out:
            b = budget if strategy == "reference" else budget // 4
            r = optimize_mixture(
                demo,
                bank,
                ENV,
                epsilon=1e-9,
                max_episodes=b,
                strategy=strategy,
                seed=seed,
                progress=False,
            )
            out[strategy].append(r)
        cells = ", ".join(f"{s} KL {r[-1].kl:.3f} (L1 {l1(r[-1]):.3f})" for s, r in out.items())
        print(f"  seed {seed}: {cells}", flush=True)
    return out


def l1(result) -> float:
    return float((result.weights - TRUE_W).abs().sum())


def step_curve(result, grid: np.ndarray) -> np.ndarray:
    episodes, best = result.best_so_far()
    idx = np.searchsorted(np.asarray(episodes), grid, side="right") - 1
    return np.where(idx >= 0, np.asarray(best)[np.clip(idx, 0, None)], np.nan)


def plot_curves(runs: dict[str, list], budget: int, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.arange(1, budget + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for strategy, color in zip(runs, ("tab:blue", "tab:green", "tab:orange")):
        ys = np.stack([step_curve(r, grid) for r in runs[strategy]])
        seen = np.isfinite(ys).all(0)  # from the first round every seed has finished
        g, ys = grid[seen], ys[:, seen]
        q1, med, q3 = np.percentile(ys, [25, 50, 75], axis=0)
        label = f"{strategy} (median of {len(runs[strategy])} seeds)"
        ax.step(g, med, where="post", color=color, label=label)
        ax.fill_between(g, q1, q3, step="post", color=color, alpha=0.25, lw=0)
    ax.set_xlabel("environment episodes")
    ax.set_ylabel("best KL(demo ‖ mixture) so far")
    ax.set_title(title, fontsize=10)
    ax.set_yscale("symlog", linthresh=0.1)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _ternary(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners: prototype 0 bottom-left, 1 bottom-right, 2 top."""
    return w[:, 1] + 0.5 * w[:, 2], w[:, 2] * np.sqrt(3) / 2


def simplex_figure(bank, demo, horizon: int, grid: int, budget: int, path: Path) -> None:
    import itertools

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.tri as mtri

    points = [c for c in itertools.product(range(grid + 1), repeat=3) if sum(c) == grid]
    weights = torch.tensor(points, dtype=torch.float32) / grid
    rollout = BatchedMixtureRollout(ENV, bank, horizon=horizon)
    start = time.perf_counter()
    states = rollout(weights.repeat_interleave(3, 0), seed=12345)  # one batched rollout
    q = states.reshape(len(points), 3 * horizon, -1)
    p = demo["observation"].reshape(-1, q.shape[-1])
    kl = divergence.knn_kl_divergence(p, q, k=3, metric="chebyshev")  # one batched KL call
    print(
        f"  simplex grid: {len(points)} weights × 3 episodes × T={horizon} in one rollout, "
        f"{time.perf_counter() - start:.1f} s"
    )
    runs = {
        s: optimize_mixture(
            demo, bank, ENV, epsilon=1e-9, max_episodes=b, strategy=s, seed=0, progress=False
        )
        for s, b in (("reference", budget), ("gp", budget // 4), ("cem", budget // 4))
    }
    x, y = _ternary(weights.numpy())
    fig, ax = plt.subplots(figsize=(6.4, 6.2))
    z = np.log10(np.clip(kl.numpy(), 1e-2, None))
    tri = mtri.Triangulation(x, y)
    im = ax.tricontourf(tri, z, levels=20, cmap="viridis")
    fig.colorbar(im, ax=ax, label="log10 KL(demo ‖ mixture) (clipped at 0.01)", shrink=0.8)
    for s, marker, color in (
        ("reference", "o", "white"),
        ("gp", "s", "tab:red"),
        ("cem", "^", "tab:orange"),
    ):
        w, _ = runs[s].candidates()
        cx, cy = _ternary(w.numpy())
        ax.scatter(
            cx,
            cy,
            s=14,
            marker=marker,
            facecolors="none",
            edgecolors=color,
            linewidths=0.9,
            label=f"{s}: {len(w)} candidates, {runs[s].episodes} episodes",
        )
    tx, ty = _ternary(TRUE_W.numpy()[None])
    ax.scatter(tx, ty, marker="*", s=220, color="gold", edgecolors="k", label="true weights")
    for name, (cx, cy, ha) in zip(
        STYLES, ((0, -0.05, "center"), (1, -0.05, "center"), (0.5, 0.89, "center"))
    ):
        ax.text(cx, cy, name, ha=ha, va="center", fontsize=10)
    ax.set_aspect("equal")
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-0.1, 0.95)
    ax.axis("off")
    ax.legend(
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=2,
        fontsize=8,
        facecolor="0.55",
        framealpha=0.9,
    )
    fig.suptitle(f"KL landscape, 3 IP styles, T={horizon}, R=3, mix_repeats=3", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for a smoke run")
    parser.add_argument("--figures", action="store_true", help="also draw the simplex figure")
    parser.add_argument("--no-curves", action="store_true", help="skip (c)")
    parser.add_argument("--no-throughput", action="store_true", help="skip (a) and (b)")
    parser.add_argument("--horizon", type=int, default=None, help="T (default 1000; quick 200)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds for (c) (default 10)")
    parser.add_argument("--budget", type=int, default=None, help="reference episodes in (c)")
    parser.add_argument("--num-envs", type=int, nargs="*", default=None)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--kl-processes",
        type=int,
        nargs="*",
        default=[0, 1],
        help="kl_processes values to compare (default: 0 1)",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    horizon = args.horizon or (200 if args.quick else 1000)
    seeds = args.seeds or (2 if args.quick else 10)
    budget = args.budget or (120 if args.quick else 300)
    sizes = args.num_envs or ([30] if args.quick else [30, 90, 300])
    rounds = 1 if args.quick else 2
    print(f"# mixture search | {machine_info()}")
    print(f"# command: {command_line()}")
    print(f"# problem: {ENV}, styles {STYLES}, demo w={TRUE_W.tolist()}, R=3, T={horizon}")
    bank, demo = make_problem(horizon)

    if not args.no_throughput:
        raw = raw_rate(5000 if args.quick else 20000, 1 if args.quick else 3)
        print(f"\n(a)+(b) reference search, mix_repeats=3, {rounds} round(s) per row")
        head = f"{'num_envs':>8s} {'KL proc':>7s} {'steps/s':>10s} {'vs raw':>8s}"
        print(f"{head} {'KL share':>9s} {'rollout':>8s}")
        print(f"{'raw 1':>8s} {'':>7s} {raw:10.0f} {'1.00x':>8s}")
        for n in sizes:
            for procs in args.kl_processes:
                t = throughput(bank, demo, horizon, n, rounds, procs)
                print(
                    f"{n:8d} {procs:7d} {t['steps_per_s']:10.0f} {t['steps_per_s'] / raw:7.2f}x "
                    f"{100 * t['kl']:8.1f}% {100 * t['rollout']:7.1f}%",
                    flush=True,
                )
        print("# goals: steps/s >= 0.5x raw; KL share < 10%")

    if not args.no_curves:
        print(
            f"\n(c) episodes to KL: reference {budget} episodes, {BETTER} {budget // 4}, "
            f"{seeds} seeds"
        )
        runs = curves(bank, demo, seeds, budget)
        refs = runs["reference"]
        found = [r.best_candidate.episodes for r in refs]
        print(
            f"  reference: final KL median {statistics.median(r.kl for r in refs):.3f}, "
            f"L1 median {statistics.median(map(l1, refs)):.3f}, best found at episode "
            f"median {statistics.median(found)}"
        )
        for strategy in BETTER:
            mine = runs[strategy]
            reach = [c.episodes_to_reach(r.kl) for r, c in zip(refs, mine)]
            ratio = [np.inf if e is None else e / budget for e in reach]
            print(
                f"  {strategy}: final KL median {statistics.median(r.kl for r in mine):.3f}, "
                f"L1 median {statistics.median(map(l1, mine)):.3f}; episodes to reach the "
                f"reference's final KL {reach}; / {budget}: median "
                f"{statistics.median(ratio):.3f} (goal <= 0.25)"
            )
        path = FIGURES / "mixture_episodes_to_kl.png"
        plot_curves(runs, budget, path, f"{ENV}, 3 styles, T={horizon}, R=3, mix_repeats=3")
        print(f"  wrote {path}")
    if args.figures:
        path = FIGURES / "mixture_simplex.png"
        simplex_figure(bank, demo, horizon, 10 if args.quick else 20, budget, path)
        print(f"  wrote {path}")


if __name__ == "__main__":
    main()
