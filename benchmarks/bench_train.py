"""Training throughput: risjam's TD3 vs Stable-Baselines3 TD3 vs SBX (JAX) TD3 on the same env, one thread each.

    python benchmarks/bench_train.py [--steps 4800] [--warmup 900] [--N 20]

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
                and ours-ens8: total env steps/s over all seeds, on the one core
* sb3, sbx    : Stable-Baselines3 / SBX TD3 ``learn()`` on the Gymnasium env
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
        e, t0 = 0, None
        with torch.no_grad():
            while st.global_step < stop:
                if st.global_step == start:
                    t0 = time.perf_counter()
                e += 1
                run_episode(agent, sim, e, sc.n_steps, warmup, st)
        dt = time.perf_counter() - t0
        return {"kind": kind, "steps_per_s": len(seeds) * steps / dt, "seeds": len(seeds)}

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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=4800)
    p.add_argument("--warmup", type=int, default=900)
    p.add_argument("--N", type=int, default=20)
    p.add_argument("--only", nargs="*", default=["ours", "ours-ens5", "ours-ens8", "ours-gym", "sb3", "sbx"])
    p.add_argument("--repeat", type=int, default=1, help="rounds (contenders interleaved); best of the rounds counts")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        print(json.dumps(_worker(args.worker, args.steps, args.warmup, args.N)))
        return
    res: dict[str, float] = {}
    for rnd in range(args.repeat):
        for kind in args.only:
            cmd = [sys.executable, __file__, "--worker", kind, "--steps", str(args.steps), "--warmup",
                   str(args.warmup), "--N", str(args.N)]
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{kind}: failed\n{out.stderr[-2000:]}")
                continue
            v = json.loads(out.stdout.strip().splitlines()[-1])["steps_per_s"]
            res[kind] = max(v, res.get(kind, 0.0))
            print(f"round {rnd + 1}: {kind:10s} {v:8.0f} env steps/s", flush=True)
    print(f"\nversions: {_versions()}  (N={args.N}, {args.steps} timed steps after {args.warmup} warm-up + 1 episode, "
          f"best of {args.repeat})")
    print(f"{'contender':10s} {'steps/s':>8s} {'x SB3':>7s} {'x SBX':>7s}")
    for kind, v in res.items():
        r_sb3 = f"{v / res['sb3']:7.2f}" if "sb3" in res else "      -"
        r_sbx = f"{v / res['sbx']:7.2f}" if "sbx" in res else "      -"
        print(f"{kind:10s} {v:8.0f} {r_sb3} {r_sbx}")


if __name__ == "__main__":
    main()
