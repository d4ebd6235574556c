"""Re-evaluates the policies picked by the slow AIRL check on fresh rollouts (no selection bias).

The trainer keeps the snapshot with the lowest evaluation KL, a minimum over noisy estimates;
this script rolls each saved ``policy.safetensors`` out again with new seeds (10 episodes, the
reference protocol) and reports KL(demo ‖ policy) and the return, next to the demo's floor.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch
from _common import command_line, machine_info
from safetensors.torch import load_file

ROOT = Path(__file__).resolve().parents[1]


def main(run_dir: str = "runs/airl_learning") -> None:
    torch.set_num_threads(1)
    from flair_envs.experts import expert_actor, inverted_pendulum_styles
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_flair.data import DemonstrationSet
    from torchrl_flair.envs import make_env
    from torchrl_flair.modules import GaussianMLPPrototype
    from torchrl_flair.training import demo_kl_floor, policy_kl, prototype_actor

    print(f"# {machine_info()}\n# command: {command_line()}")
    experts = inverted_pendulum_styles()
    for group in sorted(p for p in (ROOT / run_dir).iterdir() if any(p.glob("seed*/policy*"))):
        rows = []
        demo = floor = demo_ret = None
        for path in sorted(group.glob("seed*/policy.safetensors")):
            r = json.loads((path.parent / "result.json").read_text())
            if demo is None:  # the recipe's demo: expert style, seed 1000, 3 repeats
                torch.manual_seed(1000)
                demo = DemonstrationSet.record(
                    make_env("InvertedPendulum", num_envs=3, seed=1000, protocol="reference"),
                    [expert_actor(experts[int(r["demo"]["expert_style"])])],
                    repeats=3,
                )[0]
                floor = demo_kl_floor(demo)
                demo_ret = float(demo["next", "reward"].sum((-2, -1)).mean())
            policy = GaussianMLPPrototype(4, 1)
            policy.load_state_dict(load_file(str(path)))
            for eval_seed in (12345, 54321):
                env = make_env(
                    "InvertedPendulum", num_envs=10, seed=eval_seed, protocol="reference"
                )
                torch.manual_seed(eval_seed)
                with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                    td = env.rollout(1000, prototype_actor(policy), break_when_any_done=False)
                kl, _ = policy_kl(demo, td)
                ret = float(td["next", "reward"].sum((-2, -1)).mean())
                rows.append(
                    {
                        "demonstrator": group.name,
                        "seed": r["seed"],
                        "eval_seed": eval_seed,
                        "kl": kl,
                        "kl_ratio": kl / floor,
                        "return": ret,
                        "return_rel_err": abs(ret - demo_ret) / abs(demo_ret),
                    }
                )
                print(json.dumps(rows[-1]))
        print(f"{group.name}: demo floor {floor:.3f}, demo return {demo_ret:.2f}")


if __name__ == "__main__":
    main(*sys.argv[1:])
