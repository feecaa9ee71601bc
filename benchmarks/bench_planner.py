"""Baseline 3 planner on the full problem: planning time per mission, objective vs Newton iterations, start gap.

Usage: python benchmarks/bench_planner.py [--durations 30] [--draws 16] [--set key=value ...]
For each mission duration T (the test protocol's 300 slots of δ = T/300) it plans with every start and prints, per
start, the surrogate mean rate after 0, 10, 20, 40, 80, ... Newton iterations, the wall and CPU seconds (CPU time of
this process: with the other core busy it is the fairer measure), the gap between the starts, and the chosen plan's
mean rate with Dinkelbach phases on the planning draws.  Named alternative in the same run: the best *start* before
optimisation (the guidance flights), as the ratio optimised / start of the surrogate objective.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from risjam.systems import planner as P
from risjam.scenario import load_scenario, scenario_for_test


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", default="30")
    ap.add_argument("--draws", type=int, default=16)
    ap.add_argument("--set", action="append", default=[], help="scenario override key=value")
    ap.add_argument("--hp", action="append", default=[], help="planner setting key=value")
    args = ap.parse_args()
    torch.set_num_threads(1)
    base = load_scenario(args.set)
    cfg = P.planner_config({"draws": str(args.draws), **dict(kv.split("=", 1) for kv in args.hp)})
    for dur in (float(x) for x in args.durations.split(",")):
        sc = scenario_for_test(base, dur)
        wall, cpu = time.perf_counter(), time.process_time()
        plan = P.plan(sc, cfg, log=print)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        print(f"\nT = {dur:g} s ({sc.n_steps} slots, K = {cfg.draws}): planned in {plan.seconds:.1f} s wall; "
              f"with Dinkelbach scoring {wall:.1f} s wall, {cpu:.1f} s CPU")
        print(f"{'start':>9} {'it 0':>7} {'10':>7} {'20':>7} {'40':>7} {'80':>7} {'160':>7} {'final':>7} {'its':>5}"
              f" {'conv':>5} {'s':>6}")
        for name, hist in plan.history.items():
            at = [hist[min(i, len(hist) - 1), 1] for i in (0, 10, 20, 40, 80, 160)]
            info = plan.starts[name]
            print(f"{name:>9} " + " ".join(f"{x:7.3f}" for x in at) + f" {hist[-1, 1]:7.3f} {len(hist) - 1:5d}"
                  f" {str(info['converged']):>5} {info['seconds']:6.1f}")
        objs = [v["objective"] for v in plan.starts.values()]
        starts0 = max(h[0, 1] for h in plan.history.values())
        print(f"best start {plan.start}: surrogate {plan.objective:.3f}, Dinkelbach {plan.objective_dinkelbach:.3f} "
              f"bit/s/Hz; gap between starts {max(objs) - min(objs):.3f}; optimised / best guidance start = "
              f"{plan.objective / starts0:.2f}x; final distance {plan.final_distance:.2f} m "
              f"(reachable {plan.reachable}); min distance to the RIS "
              f"{np.linalg.norm(plan.positions - sc.q_ris, axis=1).min():.2f} m")


if __name__ == "__main__":
    main()
