"""Where one training step of a stacked ensemble goes, and the ceiling its GEMMs set (one thread).

    python benchmarks/bench_step_parts.py [--seeds 10] [--N 20] [--target 1600]

Three timings in one process, interleaved in ``--repeat`` rounds, the best round of each counting:

* step   : one env step of :func:`risjam.systems.training.run_episode` after the warm-up (act, simulate, store, update)
* update : :meth:`TD3Ensemble.update` alone, on the same agent
* GEMMs  : the matrix products of one update replayed alone: the same ATen calls (``bmm``, ``baddbmm``, ``mm``,
           ``addmm``, their ``out=`` forms) with operands of the same shapes and strides, recorded from a real update
           with a ``TorchDispatchMode``

and the ratios between them.  The "GEMM ceiling" is the rate the loop would reach if nothing but these products took
time; the floor is :func:`bench_train.flops_per_seed_step` at the dense GEMM rate of one large product measured in the
same run.  For a target rate it prints what the rest of the step (everything but the products) would have to shrink
to, with the products as fast as they are now.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

GEMMS = ("aten.bmm.", "aten.baddbmm.", "aten.mm.", "aten.addmm.")


def _record_gemms(fn):
    """The GEMM calls ``fn()`` makes, as (op, args, kwargs), every tensor replaced by a fresh one of its layout."""
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode
    from torch.utils._pytree import tree_map

    calls, bases = [], {}

    def fresh(x):
        """A view of the same shape, strides and offset into a fresh buffer standing for x's storage (one per storage,
        so the replay reuses memory, and hits the cache, as the update does)."""
        if not isinstance(x, torch.Tensor):
            return x
        key = x.untyped_storage().data_ptr()
        if key not in bases:
            bases[key] = torch.empty(x.untyped_storage().nbytes() // x.element_size(), dtype=x.dtype).uniform_(-1, 1)
        return bases[key].as_strided(x.shape, x.stride(), x.storage_offset())

    class Recorder(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            if str(func).startswith(GEMMS):
                calls.append((func, tree_map(fresh, args), tree_map(fresh, kwargs)))
            return func(*args, **kwargs)

    with Recorder():
        fn()
    return calls


def _best(fn, n: int, repeat: int) -> float:
    """Seconds per call of ``fn``, best of ``repeat`` rounds of ``n`` calls."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--N", type=int, default=20)
    ap.add_argument("--target", type=float, default=1600.0, help="seed-steps/s to size the rest of the step for")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--by-call", action="store_true", help="also time each recorded GEMM call alone")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)  # as risjam.systems.training does
    from bench_train import flops_per_seed_step, gemm_rate
    from risjam.scenario import load_scenario
    from risjam.sim.batch import BatchSim
    from risjam.systems.td3 import TD3Config, TD3Ensemble
    from risjam.systems.training import LoopState, run_episode

    S, cfg = args.seeds, TD3Config()
    sc = load_scenario({"N": args.N})
    sim = BatchSim(sc)
    agent = TD3Ensemble(sim.obs_dim, sim.action_dim, cfg, tuple(range(S)))
    st, warm, e = LoopState(), 900, 0
    with torch.no_grad():
        while st.global_step < warm + sc.n_steps:  # warm-up, then one episode of updates
            e += 1
            run_episode(agent, sim, e, sc.n_steps, warm, st)

        def episode():
            nonlocal e
            e += 1
            run_episode(agent, sim, e, sc.n_steps, warm, st)

        noise = agent.draw_episode_noise(sc.n_steps)
        slot = itertools.count()

        def updates():  # one cycle of the policy delay: policy_delay critic updates, one actor update
            for _ in range(cfg.policy_delay):
                i = next(slot) % sc.n_steps
                agent.update(noise["sample"][i], noise["target"][i] if "target" in noise else None)

        calls = _record_gemms(updates)
        step = upd = gemm = math.inf
        for _ in range(args.repeat):  # the three timings interleaved, best of the rounds each
            step = min(step, _best(episode, 1, 1) / sc.n_steps)
            upd = min(upd, _best(updates, 100, 1) / cfg.policy_delay)
            gemm = min(gemm, _best(lambda: [f(*a, **kw) for f, a, kw in calls], 100, 1) / cfg.policy_delay)
        per_call = [(_best(lambda: f(*a, **kw), 200, args.repeat), f, a, kw) for f, a, kw in calls] if args.by_call else []
    dense = gemm_rate()
    flops = flops_per_seed_step(sim.obs_dim, sim.action_dim, cfg)
    rate, ceiling, floor = S / step, S / gemm, dense / flops
    print(f"S={S}, N={args.N}: {len(calls)} GEMM calls per {cfg.policy_delay} updates; best of {args.repeat} rounds")
    print(f"  step   {step * 1e3:7.3f} ms  {rate:6.0f} seed-steps/s")
    print(f"  update {upd * 1e3:7.3f} ms  {upd / step:6.1%} of the step")
    print(f"  GEMMs  {gemm * 1e3:7.3f} ms  {gemm / upd:6.1%} of the update, {S * flops / gemm / 1e9:.1f} GFLOP/s "
          f"(dense {dense / 1e9:.1f})")
    print(f"  rest   {(step - gemm) * 1e3:7.3f} ms  {(step - gemm) / step:6.1%} of the step")
    print(f"ceilings: GEMMs alone {ceiling:.0f} seed-steps/s ({ceiling / floor:.2f} of the floor {floor:.0f}); "
          f"now {rate / floor:.2f} of the floor")
    for t, f, a, kw in sorted(per_call, key=lambda c: -c[0]):
        shapes = " ".join("x".join(map(str, x.shape)) for x in a if isinstance(x, torch.Tensor))
        print(f"    {t * 1e6:8.1f} us  {str(f):22s} {shapes}")
    budget = S / args.target - gemm
    if budget > 0:
        print(f"target {args.target:.0f}: a step of {S / args.target * 1e3:.3f} ms leaves {budget * 1e3:.3f} ms for "
              f"the rest (now {(step - gemm) * 1e3:.3f}: {(step - gemm) / budget:.1f}x less)")
    else:
        print(f"target {args.target:.0f}: above the GEMM ceiling; the products alone take {gemm * 1e3:.3f} ms of the "
              f"{S / args.target * 1e3:.3f} ms step it allows")


if __name__ == "__main__":
    main()
