"""Training throughput: risjam's TD3 vs Stable-Baselines3 TD3 vs SBX (JAX) TD3 on the same env, one thread each.

    python benchmarks/bench_train.py [--steps 4800] [--warmup 900] [--N 20] [--baseline-tree PATH]

Every contender runs in its own subprocess (so thread settings stick: torch.set_num_threads(1); JAX with
XLA_FLAGS=--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1), with the paper's networks (actor
64-128-64, critic 64-128), batch 128, replay 1e5, gamma 0.99, tau 5e-3, policy delay 2, exploration/target noise std
sqrt(0.2), target clip 0.5, one gradient step per env step after ``--warmup`` uniform-random steps.  The clock covers
``--steps`` env steps starting one episode (300 steps) after the warm-up, so one-time costs (SBX's jit compile, the
first updates) are excluded for everyone.  SB3 has one learning rate for actor and critic (1e-4 here; speed does not
depend on it).  Contenders:

* ours        : risjam TD3 through its own BatchSim loop, S = 1 (the "our training" number)
  (ours, ours-ensK: RISJAM_BENCH_DENORMALS=1 measures them without the denormal flush that training sets)
* ours-gym    : risjam TD3 agent driven through gymnasium.make("risjam/RisUav-v0") (B = 1 view of the same sim)
* ours-ensK   : K seeds as one stacked ensemble through BatchSim (B = K), e.g. ours-ens5 (the paper profile's 5 seeds)
                and ours-ens10: total env steps/s over all seeds (seed-steps/s), on the one core
* sb3, sbx    : Stable-Baselines3 / SBX TD3 ``learn()`` on the Gymnasium env

``--baseline-tree PATH`` also runs every risjam contender with ``PYTHONPATH=PATH`` (another checkout, e.g. the previous
commit's worktree), interleaved with this tree's run of the same contender, and prints new/old.  The "floor" column is
the learner's FLOPs per seed-step (:func:`flops_per_seed_step`: every GEMM of one TD3 update, policy delay included)
at the dense GEMM rate this core reaches on one large matrix product (measured in the same run): a contender at 0.8
runs at 80 % of what its arithmetic alone would allow.  "per CPU-s": seed-steps per CPU-second of the worker (its
rate on a core of its own, roughly, when the machine is shared).
Requires ``pip install stable-baselines3 sbx-rl "jax[cpu]" torch==2.13.0`` (the ``bench`` extra).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

EPISODE = 300


def flops_per_seed_step(obs_dim: int, act_dim: int, cfg) -> float:
    """Floating-point operations (2 per multiply-add) of the GEMMs of one TD3 update of one seed (Sec. IV-C).

    Critic step: target actor forward, the n_critics target critics' and critics' forwards, the critics' backward
    (weight gradients and the deltas of layers 2..L); every ``policy_delay``-th step: actor forward, Q_1 forward, Q_1
    backward to the action rows, actor backward.
    """
    B, nc = cfg.batch_size, cfg.n_critics
    crit = [obs_dim + act_dim, *cfg.critic_hidden, 1]
    act = [obs_dim, *cfg.actor_hidden, act_dim]

    def mac(sizes, first=0):
        return sum(i * o for i, o in list(zip(sizes[:-1], sizes[1:]))[first:])

    critic = nc * (2 * mac(crit) + mac(crit) + mac(crit, 1))
    actor = mac(act) + mac(crit) + mac(crit, 1) + act_dim * crit[1] + mac(act) + mac(act, 1)
    return 2.0 * B * (mac(act) + critic + actor / cfg.policy_delay)


def gemm_rate(clock=time.perf_counter) -> float:
    """FLOP/s of one large float32 matrix product on one thread (this core's dense GEMM rate), best of 5."""
    import torch

    torch.set_num_threads(1)
    a, b, c = torch.rand(2560, 128), torch.rand(128, 128), torch.empty(2560, 128)
    for _ in range(20):
        torch.mm(a, b, out=c)
    best = math.inf
    for _ in range(5):
        t0 = clock()
        for _ in range(50):
            torch.mm(a, b, out=c)
        best = min(best, (clock() - t0) / 50)
    return 2.0 * 2560 * 128 * 128 / best


def _worker(kind: str, steps: int, warmup: int, n: int) -> dict:
    import numpy as np

    if kind == "sbx":
        os.environ["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    import torch

    torch.set_num_threads(1)
    from risjam.scenario import load_scenario

    sc = load_scenario({"N": n})
    start, stop = warmup + EPISODE, warmup + EPISODE + steps
    total = stop

    if kind == "ours" or kind.startswith("ours-ens"):
        torch.set_flush_denormal(not os.environ.get("RISJAM_BENCH_DENORMALS"))  # as risjam.systems.training does
        from risjam.systems.td3 import TD3Config, TD3Ensemble
        from risjam.systems.training import LoopState, run_episode
        from risjam.sim.batch import BatchSim

        seeds = tuple(range(int(kind.removeprefix("ours-ens")) if kind != "ours" else 1))
        sim = BatchSim(sc)
        agent = TD3Ensemble(sim.obs_dim, sim.action_dim, TD3Config(), seeds)
        st = LoopState()
        e, t0, c0 = 0, None, None
        with torch.no_grad():
            while st.global_step < stop:
                if st.global_step == start:
                    t0, c0 = time.perf_counter(), time.process_time()
                e += 1
                run_episode(agent, sim, e, sc.n_steps, warmup, st)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        return {"kind": kind, "steps_per_s": len(seeds) * steps / dt, "cpu_steps_per_s": len(seeds) * steps / dc,
                "seeds": len(seeds)}

    import gymnasium as gym

    from risjam.sim.env import ENV_ID, register

    register()
    env = gym.make(ENV_ID, N=n)

    if kind == "ours-gym":
        from risjam.systems.td3 import TD3Config, TD3Ensemble

        cfg = TD3Config()
        agent = TD3Ensemble(env.observation_space.shape[0], env.action_space.shape[0], cfg, (0,))
        rng = np.random.default_rng(0)
        obs, _ = env.reset(seed=0)
        t0, ep = None, 0
        with torch.no_grad():
            for t in range(total):
                if t == start:
                    t0 = time.perf_counter()
                if t % EPISODE == 0:
                    noise = agent.draw_episode_noise(EPISODE)
                o = torch.from_numpy(np.asarray(obs, dtype=np.float32)).view(1, 1, -1)
                if t < warmup:
                    a = torch.from_numpy(rng.uniform(-1, 1, (1, env.action_space.shape[0])).astype(np.float32))
                else:
                    a = agent.act(o)[:, 0].add_(noise["explore"][t % EPISODE]).clamp_(-1, 1)
                obs2, r, term, trunc, _ = env.step(a.numpy()[0])
                agent.replay.add(o[:, 0], a, torch.tensor([r]), torch.from_numpy(np.asarray(obs2, np.float32)).view(1, -1))
                if t + 1 > warmup:
                    agent.update(noise["sample"][t % EPISODE], noise["target"][t % EPISODE])
                obs = obs2
                if term or trunc:
                    ep += 1
                    obs, _ = env.reset(seed=ep)
        return {"kind": kind, "steps_per_s": steps / (time.perf_counter() - t0), "seeds": 1}

    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    if kind == "sb3":
        from stable_baselines3 import TD3

        extra = {"device": "cpu", "learning_rate": 1e-4}
    else:
        from sbx import TD3

        extra = {"learning_rate": 1e-4, "qf_learning_rate": 1e-3}

    class Clock(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps == start:
                self.t0 = time.perf_counter()
            if self.num_timesteps == stop:
                self.t1 = time.perf_counter()
            return True

    act_dim = env.action_space.shape[0]
    model = TD3(
        "MlpPolicy", env, buffer_size=100_000, batch_size=128, gamma=0.99, tau=5e-3, learning_starts=warmup,
        train_freq=1, gradient_steps=1, policy_delay=2, target_policy_noise=math.sqrt(0.2), target_noise_clip=0.5,
        action_noise=NormalActionNoise(np.zeros(act_dim), math.sqrt(0.2) * np.ones(act_dim)), seed=0, verbose=0,
        policy_kwargs={"net_arch": {"pi": [64, 128, 64], "qf": [64, 128]}}, **extra,
    )
    clock = Clock()
    model.learn(total_timesteps=total, callback=clock)
    return {"kind": kind, "steps_per_s": steps / (clock.t1 - clock.t0), "seeds": 1}


def _versions() -> dict:
    out = {}
    for mod in ("torch", "stable_baselines3", "sbx", "jax"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - a missing optional library is reported, not fatal
            out[mod] = "missing"
    return out


def _run(kind: str, args: argparse.Namespace, tree: str | None) -> tuple[float, float] | None:
    cmd = [sys.executable, __file__, "--worker", kind, "--steps", str(args.steps), "--warmup", str(args.warmup),
           "--N", str(args.N)]
    env = dict(os.environ, PYTHONPATH=tree) if tree else None
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        print(f"{kind}{' (old)' if tree else ''}: failed\n{out.stderr[-2000:]}")
        return None
    res = json.loads(out.stdout.strip().splitlines()[-1])
    return (res["steps_per_s"] if not args.cpu_time else res.get("cpu_steps_per_s", res["steps_per_s"]),
            res.get("cpu_steps_per_s", math.nan))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=4800)
    p.add_argument("--warmup", type=int, default=900)
    p.add_argument("--N", type=int, default=20)
    p.add_argument("--only", nargs="*", default=["ours", "ours-ens5", "ours-ens10", "ours-gym", "sb3", "sbx"])
    p.add_argument("--repeat", type=int, default=1, help="rounds (contenders interleaved); best of the rounds counts")
    p.add_argument("--baseline-tree", metavar="PATH", help="also run the risjam contenders with PYTHONPATH=PATH "
                   "(interleaved) and print new/old")
    p.add_argument("--cpu-time", action="store_true", help="rate per CPU-second of the worker (risjam contenders) "
                   "instead of per wall-clock second: on a machine shared with other work")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        print(json.dumps(_worker(args.worker, args.steps, args.warmup, args.N)))
        return
    from risjam.scenario import load_scenario
    from risjam.sim.batch import BatchSim
    from risjam.systems.td3 import TD3Config

    sim = BatchSim(load_scenario({"N": args.N}))
    flops = flops_per_seed_step(sim.obs_dim, sim.action_dim, TD3Config())
    rate = gemm_rate(time.process_time if args.cpu_time else time.perf_counter)
    res: dict[str, float] = {}
    old: dict[str, float] = {}
    cpu: dict[str, float] = {}
    for rnd in range(args.repeat):
        for kind in args.only:
            runs = [(None, res)] + ([(args.baseline_tree, old)] if args.baseline_tree and kind.startswith("ours") else [])
            for tree, into in runs:
                got = _run(kind, args, tree)
                if got is None:
                    continue
                v, c = got
                into[kind] = max(v, into.get(kind, 0.0))
                if tree is None:
                    cpu[kind] = max(c, cpu.get(kind, 0.0))
                print(f"round {rnd + 1}: {kind:10s}{' (old)' if tree else '      '} {v:8.0f} seed-steps/s"
                      f"  ({c:.0f} per CPU-second)", flush=True)
    print(f"\nversions: {_versions()}  (N={args.N}, {args.steps} timed steps after {args.warmup} warm-up + 1 episode, "
          f"best of {args.repeat}{', per CPU-second' if args.cpu_time else ''}); learner {flops / 1e6:.1f} MFLOP per seed-step, dense GEMM {rate / 1e9:.1f} GFLOP/s "
          f"-> floor {rate / flops:.0f} seed-steps/s" + (f"; old = {args.baseline_tree}" if args.baseline_tree else ""))
    print(f"{'contender':10s} {'steps/s':>8s} {'x SB3':>7s} {'x SBX':>7s} {'floor':>6s} {'old':>8s} {'new/old':>7s} "
          f"{'per CPU-s':>9s}")
    for kind, v in res.items():
        r_sb3 = f"{v / res['sb3']:7.2f}" if "sb3" in res else "      -"
        r_sbx = f"{v / res['sbx']:7.2f}" if "sbx" in res else "      -"
        floor = f"{v * flops / rate:6.2f}" if kind.startswith("ours") else "     -"
        o = f"{old[kind]:8.0f} {v / old[kind]:7.2f}" if kind in old else "       -       -"
        print(f"{kind:10s} {v:8.0f} {r_sb3} {r_sbx} {floor} {o} {cpu.get(kind, math.nan):9.0f}")


if __name__ == "__main__":
    main()
