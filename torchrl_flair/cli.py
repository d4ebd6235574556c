"""The ``flair`` command: list envs, run the end-to-end quickstart.

Examples:
    $ flair envs
    $ flair quickstart --out runs/quickstart
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def _envs(_: argparse.Namespace) -> int:
    from torchrl_flair.envs import env_info, list_envs

    for name in list_envs():
        info = env_info(name)
        print(f"{name:24s} {info.description}  [protocols: {', '.join(info.protocols)}]")
    return 0


def _quickstart(args: argparse.Namespace) -> int:
    from torchrl_flair.quickstart import run_quickstart

    run_quickstart(out=Path(args.out), seed=args.seed, airl_iterations=args.airl_iterations)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flair`` console script."""
    os.environ.setdefault("RL_WARNINGS", "0")
    os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
    parser = argparse.ArgumentParser(prog="flair", description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("envs", help="list the environment names make_env accepts")
    p.set_defaults(fn=_envs)
    p = sub.add_parser("quickstart", help="the end-to-end path the library has today")
    p.add_argument("--out", default="runs/quickstart", help="output folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--airl-iterations", type=int, default=60, help="AIRL iterations of step 3 (0 skips it)"
    )
    p.set_defaults(fn=_quickstart)
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    rc = args.fn(args)
    print(f"[flair {args.command}] done in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
