"""Behaviour cloning alone on the slow AIRL check's demonstrations: what the BC term does by itself.

The IP AIRL recipe adds a behaviour-cloning term to every PPO step (``airl.bc_coeff``). This
script answers the obvious question — is AIRL still needed, or does BC do all the work? — by
fitting the same policy (``GaussianMLPPrototype``, 2×32 tanh, the recipe's initial std) to each
demonstration by maximum likelihood alone (Adam, ``--steps`` minibatches of ``--batch`` demo
transitions) and scoring it exactly as the trainer scores its snapshots: KL(demo ‖ policy) over
10 reference-protocol rollouts against the demo's own floor, and the env return.

Usage::

    .venv/bin/python benchmarks/bc_baseline.py
    .venv/bin/python benchmarks/bc_baseline.py --steps 20000 --seeds 3
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from _common import command_line, machine_info
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
DEMONSTRATORS = {"wide-sway": 4, "right-sway": 5, "right": 1}  # as tests/test_airl_learning.py


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="Adam steps of BC")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--eval-every", type=int, default=1000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    sys.path.insert(0, str(ROOT / "recipes"))
    import airl as recipe

    from torchrl_flair.training import AIRLConfig, AIRLTrainer

    print(f"# {machine_info()}\n# command: {command_line()}")
    base = OmegaConf.load(ROOT / "recipes/config/airl/inverted_pendulum.yaml")
    for name, style in DEMONSTRATORS.items():
        cfg = base.copy()
        cfg.demo.expert_style = style
        demo, _ = recipe.load_demo(cfg)
        demo_ret = float(demo["next", "reward"].sum((-2, -1)).mean())
        airl_cfg = AIRLConfig.from_dict(OmegaConf.to_container(cfg.airl, resolve=True))
        airl_cfg.eval_episodes = 10
        airl_cfg.policy_ema = 0.0  # score the BC-trained policy itself, not an average of it
        for seed in range(args.seeds):
            trainer = AIRLTrainer(demo, cfg.env, airl_cfg, seed=seed, progress=False)
            policy, expert = trainer.policy, trainer.expert
            optim = torch.optim.Adam(policy.parameters(), lr=args.lr)
            gen = torch.Generator().manual_seed(seed)
            rows = []
            for step in range(1, args.steps + 1):
                idx = torch.randint(expert.shape[0], (args.batch,), generator=gen)
                loc, scale = policy(expert["observation"][idx])
                nll = -torch.distributions.Normal(loc, scale).log_prob(expert["action"][idx])
                loss = nll.sum(-1).mean()
                optim.zero_grad(set_to_none=True)
                loss.backward()
                optim.step()
                if step % args.eval_every == 0 or step == args.steps:
                    ev = trainer.evaluate(10)
                    err = abs(ev["env_return"] - demo_ret) / abs(demo_ret)
                    with torch.no_grad():
                        std = float(policy(expert["observation"][:1])[1].mean())
                    rows.append((step, ev["kl"] / trainer.kl_floor, ev["env_return"], err, std))
            last = rows[-1]
            print(
                f"{name:10s} seed {seed}: BC {last[0]} steps, nll {float(loss.detach()):.3f},"
                f" std {last[4]:.3f}"
                f" | KL/floor {last[1]:.2f}, return {last[2]:.2f} (demo {demo_ret:.2f}),"
                f" error {100 * last[3]:.1f} % | per eval (KL/floor, err %): "
                + " ".join(f"{r[1]:.2f}/{100 * r[3]:.0f}" for r in rows),
                flush=True,
            )


if __name__ == "__main__":
    main()
