"""Cost of one seed-step of the reference check (``risjam reference-check``): ours (S seeds as one ensemble) vs
Stable-Baselines3 (one seed), the same task, hyperparameters and loop, one thread each, CPU seconds.

    python benchmarks/bench_reference.py [--task Pendulum-v1] [--steps 2200] [--warmup 200] [--seeds 5]
                                         [--algos td3,ddpg]

Each contender runs :func:`risjam.protocol.reference_tasks.train_ours` / ``train_sb3`` in a subprocess of its own with
one evaluation at the end only (``eval_every`` = steps, 1 episode), so the number is the training loop's: env steps,
acting and one update per step after the warm-up.  "ms/seed-step" is CPU time (``time.process_time``) over
seeds x steps, so a machine shared with other jobs inflates it less than wall time would; "x SB3" is SB3's
ms/seed-step over the contender's.  The full check's cost: steps x seeds x that, plus its evaluations (printed from
the run directories' ``timing.json`` by ``risjam reference-check``).  Needs the ``reference`` extra.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys


def _worker(kind: str, task: str, algo: str, steps: int, warmup: int, seeds: int) -> dict:
    import torch

    torch.set_num_threads(1)
    from risjam.protocol import reference_tasks as rt

    cfg = rt.reference_config(algo)
    if kind == "sb3":
        _, cpu = rt.train_sb3(task, cfg, 0, steps, warmup, steps, 1)
        n = 1
    else:
        n = seeds if kind == "ours-ens" else 1
        _, cpu = rt.train_ours(task, cfg, list(range(n)), steps, warmup, steps, 1)
    return {"kind": kind, "seeds": n, "ms_per_seed_step": 1e3 * cpu["cpu_train_s"] / (n * steps)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="Pendulum-v1")
    p.add_argument("--steps", type=int, default=2200)
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument("--seeds", type=int, default=5, help="seeds of the ours-ens contender")
    p.add_argument("--algos", default="td3,ddpg")
    p.add_argument("--only", default="ours-ens,ours,sb3")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--algo", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        print(json.dumps(_worker(args.worker, args.task, args.algo, args.steps, args.warmup, args.seeds)))
        return
    print(f"{args.task}: {args.steps} steps ({args.warmup} warm-up), CPU ms per seed-step")
    for algo in args.algos.split(","):
        res = {}
        for kind in args.only.split(","):
            cmd = [sys.executable, __file__, "--worker", kind, "--algo", algo, "--task", args.task, "--steps",
                   str(args.steps), "--warmup", str(args.warmup), "--seeds", str(args.seeds)]
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{algo} {kind}: failed\n{out.stderr[-2000:]}")
                continue
            res[kind] = json.loads(out.stdout.strip().splitlines()[-1])
        for kind, r in res.items():
            ratio = f"{res['sb3']['ms_per_seed_step'] / r['ms_per_seed_step']:5.2f}" if "sb3" in res else "    -"
            print(f"{algo:5s} {kind:9s} S={r['seeds']:<2d} {r['ms_per_seed_step']:7.3f} ms/seed-step  x SB3 {ratio}",
                  flush=True)


if __name__ == "__main__":
    main()
