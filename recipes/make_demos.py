"""Demonstration sets from scripted experts, their mixtures and graded test trajectories.

Examples:
    python recipes/make_demos.py env=InvertedPendulum source=experts            # ip_experts
    python recipes/make_demos.py env=LunarLanderContinuous source=experts       # lunar_experts
    python recipes/make_demos.py env=InvertedPendulum source=mix                # ip_mix
    python recipes/make_demos.py env=InvertedPendulum source=test_trajectories  # 100 trajs
    python recipes/make_demos.py env=InvertedPendulum source=test_trajectories count=10000 \\
        out_dir=runs/demos/ip_test_10000
    python recipes/make_demos.py env=InvertedPendulum source=experts report=true

Sources (hydra config in ``config/make_demos/``):

- ``experts``: ``count`` styles of ``flair_envs.experts.STYLE_FACTORIES[env]``, ``repeats``
  trajectories each; ground truth ``strategy`` = style index, per-demo info = style parameters.
- ``mix``: a ``PolicyBank`` of the first ``prototypes`` experts run through ``MixturePolicy``
  with the reference's action rule (a = Σ w_m a_m, each a_m sampled); the first ``prototypes``
  demos are the pure one-hot strategies, the rest use weights u ~ U[0, 1]^M / Σ u. Ground truth
  ``mixture_weights``.
- ``test_trajectories``: one trajectory per demo with a noise level ν in [0, 1] (ν_i = u_i²,
  u_i = frac(i φ); u_i > 0.95 -> ν = 1): each step takes a uniform random action with
  probability ν, else the expert's sampled action plus N(0, (ν · half range)²); ν = 1 is a
  random policy, ν = 0 the expert. Style i mod 10. Ground-truth returns are
  ``("next", "reward")``. Generated in chunks of 100 with per-chunk seeds, so the first 100 of
  ``count=10000`` are the shipped 100.

Every run is deterministic for ``seed`` (env seeds and torch's RNG). The set is written to
``out_dir`` (default ``torchrl_flair/datasets/<name>``) with ``provenance.json``; ``report=true``
adds ``report.json`` and figures ``docs/figures/demos_<name>_*.png``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_flair.data.validation import TRANSITION_KEYS

ROOT = Path(__file__).resolve().parents[1]
PREFIX = {"InvertedPendulum": "ip", "LunarLanderContinuous": "lunar", "dmc/cartpole-swingup": "cp"}
SOURCES = ("experts", "mix", "test_trajectories")
DEFAULTS = {  # source -> (count, repeats)
    "experts": (10, 3),
    "mix": (100, 1),
    "test_trajectories": (100, 1),
}
KEEP = TRANSITION_KEYS
CHUNK = 100
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


class NoisyActor(TensorDictModuleBase):
    """Wraps a policy: per env i, noise level ``nu[i]`` (see the module docstring)."""

    def __init__(self, policy: TensorDictModuleBase, nu: torch.Tensor, low, high) -> None:
        super().__init__()
        self.policy = policy
        self.in_keys = list(policy.in_keys)
        self.out_keys = ["action"]
        self.register_buffer("nu", torch.as_tensor(nu, dtype=torch.float32)[:, None])
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td = self.policy(td)
        act = td["action"]
        half = (self.high - self.low) / 2
        noisy = (act + self.nu * half * torch.randn_like(act)).clamp(self.low, self.high)
        uniform = self.low + (self.high - self.low) * torch.rand_like(act)
        take_random = torch.rand((*act.shape[:-1], 1)) < self.nu
        td.set("action", torch.where(take_random, uniform, noisy))
        return td


def _experts(env_name: str, n: int, std: float | None = None) -> list:
    from flair_envs.experts import STYLE_FACTORIES

    if env_name not in STYLE_FACTORIES:
        raise ValueError(f"no scripted experts for {env_name!r}; known: {sorted(STYLE_FACTORIES)}")
    return STYLE_FACTORIES[env_name](n, std=std)


def _style_info(expert) -> dict[str, Any]:
    info: dict[str, Any] = {"style": getattr(expert, "name", "")}
    for name, buf in expert.named_buffers():
        if name != "scale" and not name.startswith("_"):
            info[name] = [round(float(v), 6) for v in buf.flatten()]
    return info


def rollout_bank(
    env_name: str,
    experts: list,
    weights: torch.Tensor,
    *,
    horizon: int,
    protocol: str,
    seed: int,
    nu: torch.Tensor | None = None,
) -> TensorDictBase:
    """One batched rollout: env copy i follows the mixture ``weights[i]`` of ``experts``.

    Returns a TensorDict ``[N, T]`` with the demonstration keys (last step marked done).
    """
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_flair.envs import make_env
    from torchrl_flair.modules import MixturePolicy, MixtureWeightsPrimer, PolicyBank

    n = weights.shape[0]
    base = make_env(env_name, num_envs=n, seed=seed, horizon=horizon, protocol=protocol)
    env = TransformedEnv(base, MixtureWeightsPrimer(weights.float()))
    policy: TensorDictModuleBase = MixturePolicy(
        PolicyBank(experts), sampling="per_prototype", return_loc_scale=False
    )
    if nu is not None:
        spec = base.action_spec
        policy = NoisyActor(policy, nu, spec.space.low[0], spec.space.high[0])
    torch.manual_seed(seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        td = env.rollout(horizon, policy, break_when_any_done=False)
    td = td.select(*[k for k in KEEP if k in td.keys(True, True)]).clone()
    td["next", "done"][:, -1] = True
    if ("next", "truncated") in td.keys(True, True):
        td["next", "truncated"][:, -1] = True
    return td


def noise_levels(count: int) -> torch.Tensor:
    """ν_i = u_i² with u_i = frac(i φ), and u_i > 0.95 -> ν = 1 (random policy); ν_0 = 0.

    Squaring puts more trajectories at low noise, where the returns change fastest (IP falls
    from ν ≈ 0.25 on).
    """
    u = torch.tensor([(i * GOLDEN) % 1.0 for i in range(count)], dtype=torch.float64)
    return torch.where(u > 0.95, torch.ones_like(u), u**2).float()


def build(cfg: DictConfig) -> tuple[Any, dict[str, Any]]:
    """Generates the set described by ``cfg``; returns ``(DemonstrationSet, stats)``."""
    from torchrl_flair.data import DemonstrationSet
    from torchrl_flair.envs import env_info

    if cfg.source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {cfg.source!r}")
    count_d, repeats_d = DEFAULTS[cfg.source]
    count = int(cfg.count if cfg.count is not None else count_d)
    repeats = int(cfg.repeats if cfg.repeats is not None else repeats_d)
    horizon = int(cfg.horizon if cfg.horizon is not None else env_info(cfg.env).horizon)
    seed, protocol = int(cfg.seed), str(cfg.protocol)
    if count < 1 or repeats < 1 or horizon < 1:
        raise ValueError(
            f"count, repeats and horizon must be >= 1, got {count}, {repeats}, {horizon}"
        )
    meta = {
        "source": cfg.source,
        "protocol": protocol,
        "seed": seed,
        "repeats": repeats,
        "expert_std": cfg.expert_std,
        "generator": "recipes/make_demos.py",
    }
    info: list[dict[str, Any]] = []
    gt: list[dict[str, Any]] = []
    if cfg.source == "experts":
        experts = _experts(cfg.env, count, cfg.expert_std)
        w = torch.eye(count).repeat_interleave(repeats, 0)
        td = rollout_bank(cfg.env, experts, w, horizon=horizon, protocol=protocol, seed=seed)
        groups = td.reshape(count, repeats, horizon)
        info = [{"strategy": i, **_style_info(e)} for i, e in enumerate(experts)]
        gt = [{"strategy": torch.tensor(i)} for i in range(count)]
        meta["action_rule"] = "expert sampled action (loc + scale * N(0, 1))"
    elif cfg.source == "mix":
        m = int(cfg.prototypes)
        if not 1 <= m <= count:
            raise ValueError(f"prototypes must be in [1, count={count}], got {m}")
        experts = _experts(cfg.env, m, cfg.expert_std)
        g = torch.Generator().manual_seed(seed)
        u = torch.rand(count - m, m, generator=g, dtype=torch.float64)
        weights = torch.cat([torch.eye(m, dtype=torch.float64), u / u.sum(-1, keepdim=True)])
        weights = (weights / weights.sum(-1, keepdim=True)).float()
        td = rollout_bank(
            cfg.env,
            experts,
            weights.repeat_interleave(repeats, 0),
            horizon=horizon,
            protocol=protocol,
            seed=seed,
        )
        groups = td.reshape(count, repeats, horizon)
        info = [
            {"weights": [round(float(x), 6) for x in w], "pure": i < m}
            for i, w in enumerate(weights)
        ]
        gt = [{"mixture_weights": w} for w in weights]
        meta["prototypes"] = [_style_info(e) for e in experts]
        meta["action_rule"] = "reference: a = sum_m w_m a_m, a_m ~ pi_m independently"
    else:
        n_styles = int(cfg.styles)
        experts = _experts(cfg.env, n_styles, cfg.expert_std)
        nu_all = noise_levels(count)
        chunks = []
        for c, start in enumerate(range(0, count, CHUNK)):
            idx = torch.arange(start, min(start + CHUNK, count))
            w = torch.eye(n_styles)[idx % n_styles]
            chunks.append(
                rollout_bank(
                    cfg.env,
                    experts,
                    w,
                    horizon=horizon,
                    protocol=protocol,
                    seed=seed * 100_003 + c,
                    nu=nu_all[idx],
                )
            )
        groups = torch.cat(chunks, 0).unsqueeze(1)
        info = [
            {
                "noise": round(float(nu_all[i]), 6),
                "style": i % n_styles,
                "style_name": getattr(experts[i % n_styles], "name", ""),
            }
            for i in range(count)
        ]
        gt = [{"strategy": torch.tensor(i % n_styles)} for i in range(count)]
        meta["noise_rule"] = (
            "per step: uniform random action w.p. nu, else expert sample + "
            "N(0, (nu * half_range)^2), clipped; nu_i = frac(i*phi)^2, frac > 0.95 -> 1"
        )
    demos = DemonstrationSet(env_name=cfg.env, horizon=horizon, metadata=meta)
    for i in range(groups.shape[0]):
        demo = groups[i].clone()
        for key, value in gt[i].items():
            demo.set(key, value.expand(*demo.batch_size, *value.shape).clone())
        demos.append(demo, info=info[i])
    stats = {
        "env_steps": int(groups.numel()),
        "count": count,
        "repeats": repeats,
        "horizon": horizon,
    }
    return demos, stats


def _git_commit() -> dict[str, Any]:
    def git(*args: str) -> str:
        try:
            return subprocess.run(
                ["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10
            ).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return {
        "commit": git("rev-parse", "HEAD") or None,
        "dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
    }


def set_name(cfg: DictConfig) -> str:
    """``cfg.name`` or ``<env prefix>_<source>`` (e.g. ``ip_experts``)."""
    if cfg.name:
        return str(cfg.name)
    prefix = PREFIX.get(cfg.env, str(cfg.env).replace("/", "_").lower())
    return f"{prefix}_{cfg.source}"


def run(cfg: DictConfig, argv: list[str] | None = None) -> dict[str, Any]:
    """Builds, saves and (optionally) reports a set; returns the provenance dict."""
    torch.set_num_threads(int(cfg.threads))
    name = set_name(cfg)
    out = Path(cfg.out_dir) if cfg.out_dir else ROOT / "torchrl_flair" / "datasets" / name
    t0 = time.perf_counter()
    demos, stats = build(cfg)
    minutes = (time.perf_counter() - t0) / 60
    demos.save(out, overwrite=bool(cfg.overwrite))
    argv = sys.argv[1:] if argv is None else argv
    prov = {
        "name": name,
        "command": " ".join(["python recipes/make_demos.py", *argv]),
        "seed": int(cfg.seed),
        **_git_commit(),
        **stats,
        "demos": len(demos),
        "minutes": round(minutes, 3),
        "versions": {"torch": torch.__version__, **_versions()},
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    if cfg.report:
        prov["report"] = report(demos, name, Path(cfg.figures_dir), out, stride=int(cfg.stride))
    (out / "provenance.json").write_text(json.dumps(prov, indent=1))
    print(
        f"[make_demos] {name}: {len(demos)} demos x {list(demos[0].batch_size)}, "
        f"{stats['env_steps']} env steps, {minutes:.2f} min -> {out}",
        file=sys.stderr,
    )
    return prov


def _versions() -> dict[str, str]:
    import tensordict
    import torchrl

    return {"torchrl": torchrl.__version__, "tensordict": tensordict.__version__}


# ------------------------------------------------------------------------------ report
def _xy(env_name: str, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, str, str]:
    """What to draw per trajectory: Lunar x-y path, otherwise cart x over time."""
    if env_name.startswith("LunarLander"):
        return obs[..., 0], obs[..., 1], "lander x", "lander y"
    t = torch.arange(obs.shape[-2]).expand(obs.shape[:-1])
    return t, obs[..., 0], "step", "cart x"


def report(demos, name: str, figures_dir: Path, out: Path, *, stride: int = 1) -> dict[str, Any]:
    """Heterogeneity report: KL matrix + noise floor, returns, trajectory plots.

    Writes ``out/report.json`` and ``figures_dir/demos_<name>_{kl,returns,trajectories}.png``
    and returns the numbers (without the full matrix).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchrl_flair.datasets import heterogeneity

    figures_dir.mkdir(parents=True, exist_ok=True)
    n, env_name = len(demos), str(demos.env_name)
    source = demos.metadata.get("source", "")
    rets = [demos.returns(i).tolist() for i in range(n)]
    full: dict[str, Any] = {"returns": rets}
    summary: dict[str, Any] = {"return_mean": [round(sum(r) / len(r), 2) for r in rets]}
    figs = []
    if demos[0].batch_size[0] >= 2 and n >= 2:
        t0 = time.perf_counter()
        h = heterogeneity(demos, stride=stride)
        summary |= {k: h[k] for k in ("min_off_diagonal", "median_floor", "ratio")}
        summary |= {
            "argmin_pair": list(h["argmin_pair"]),
            "kl_stride": stride,
            "kl_k": 3,
            "kl_metric": "chebyshev",
            "floor_max": float(h["floor"].abs().max()),
        }
        obs = torch.cat([d["observation"] for d in demos])
        repeats = float(((obs[:, 1:] - obs[:, :-1]).abs().amax(-1) <= 1e-6).float().mean())
        summary["repeated_state_fraction"] = round(repeats, 4)
        if repeats > 0.01:  # k-NN KL is broken by exact repeats: also report without them
            h = heterogeneity(demos, stride=stride, drop_repeats=True)
            summary["drop_repeats"] = {
                k: h[k] for k in ("min_off_diagonal", "median_floor", "ratio")
            }
            summary["drop_repeats"]["argmin_pair"] = list(h["argmin_pair"])
        summary["kl_seconds"] = round(time.perf_counter() - t0, 2)
        kl = h["kl"]
        full |= {
            "kl": [[None if math.isnan(v) else round(v, 4) for v in row] for row in kl.tolist()],
            "floor": [round(v, 4) for v in h["floor"].tolist()],
        }
        fig, ax = plt.subplots(figsize=(6.4, 5.2))
        shown = kl.clone()
        shown[torch.isnan(shown)] = h["floor"]
        im = ax.imshow(shown.abs().clamp_min(1e-2).log10(), cmap="viridis")
        fig.colorbar(im, ax=ax, label="log10 KL (diagonal: within-demo floor)")
        ax.set_xlabel("demo j")
        ax.set_ylabel("demo i")
        tag = " (repeats dropped)" if "drop_repeats" in summary else ""
        ax.set_title(f"{name}{tag}: KL(i || j), min / median floor = {h['ratio']:.2f}", fontsize=10)
        figs.append(_save(fig, figures_dir / f"demos_{name}_kl.png"))
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    if source == "test_trajectories":
        noise = [d.get("noise", 0.0) for d in demos.info]
        ax.scatter(noise, [r[0] for r in rets], s=8)
        ax.set_xlabel("noise level nu")
    else:
        for i, r in enumerate(rets):
            ax.scatter([i] * len(r), r, s=10, color="C0")
        ax.set_xlabel("demo")
    ax.set_ylabel("return")
    ax.set_title(f"{name}: per-trajectory returns")
    figs.append(_save(fig, figures_dir / f"demos_{name}_returns.png"))
    figs.append(_trajectory_figure(demos, name, env_name, source, figures_dir, plt))
    summary["figures"] = [
        str(f.relative_to(ROOT)) if f.is_relative_to(ROOT) else str(f) for f in figs
    ]
    (out / "report.json").write_text(json.dumps({**summary, **full}, indent=1))
    if "ratio" in summary:
        print(
            f"[make_demos] {name}: min off-diagonal KL {summary['min_off_diagonal']:.3f}, "
            f"median floor {summary['median_floor']:.3f}, ratio {summary['ratio']:.2f}",
            file=sys.stderr,
        )
    return summary


def _trajectory_figure(demos, name, env_name, source, figures_dir, plt) -> Path:
    n = len(demos)
    if source in ("experts", "diayn"):  # one panel per strategy, all its trajectories
        cols = min(5, n)
        rows = math.ceil(min(n, 20) / cols)
        fig, axes = plt.subplots(
            rows, cols, figsize=(2.6 * cols, 2.2 * rows), squeeze=False, sharex=True, sharey=True
        )
        for i, ax in enumerate(axes.flat):
            if i >= min(n, 20):
                ax.axis("off")
                continue
            x, y, xl, yl = _xy(env_name, demos[i]["observation"])
            for r in range(x.shape[0]):
                ax.plot(x[r], y[r], lw=0.7)
            label = demos.info[i].get("style", "") or f"skill {demos.info[i].get('skill', i)}"
            ax.set_title(f"{i}: {label}", fontsize=8)
        if env_name.startswith("LunarLander"):  # the screen; a lander that flies off is cut
            axes.flat[0].set_xlim(-1.1, 1.1)
            axes.flat[0].set_ylim(-0.1, 1.9)
        fig.supxlabel(xl)
        fig.supylabel(yl)
    else:
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        cmap = plt.get_cmap("viridis")
        for i in range(n):
            x, y, xl, yl = _xy(env_name, demos[i]["observation"][:1])
            if source == "test_trajectories":
                color, lw = cmap(demos.info[i].get("noise", 0.0)), 0.5
            else:
                pure = demos.info[i].get("pure", False)
                color, lw = (f"C{i}", 1.5) if pure else ("0.6", 0.4)
            ax.plot(x[0], y[0], color=color, lw=lw)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(
            f"{name}: first trajectory of each demo"
            + (
                " (colour = noise)"
                if source == "test_trajectories"
                else " (colour = pure prototypes)"
            )
        )
    return _save(fig, figures_dir / f"demos_{name}_trajectories.png")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


@hydra.main(version_base=None, config_path="config/make_demos", config_name="default")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
