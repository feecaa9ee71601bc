"""Train a Stable-Baselines3 TD3 on the public env ``risjam/RisUav-v0`` (the paper's state, B = 1): the peer agent.

Hyperparameters follow risjam's TD3 (Table II) where SB3 has the knob: net sizes, gamma, tau, batch, buffer, the
exploration and target-smoothing noise, the warm-up.  SB3 has one learning rate for actor and critic; ``--lr``
defaults to risjam's critic rate 1e-3 (the table that reports this agent states it).  An episode is the env's 300
slots (it ends by ``truncated`` at T; SB3 bootstraps through a truncation, as risjam's TD3 does).  One model per seed, saved as ``OUT/seed-<s>.zip``; scored later by ``risjam test --sb3``.

    python examples/train_sb3_td3.py --seeds 0,1,2 --episodes 200 --out runs/sb3-td3
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import risjam  # noqa: F401  (registers risjam/RisUav-v0)


def train_one(seed: int, episodes: int, out: Path, n: int, lr: float, warmup: int) -> dict:
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    env = gym.make("risjam/RisUav-v0", N=n)
    n_act = env.action_space.shape[0]
    steps_per_episode = env.unwrapped.scenario.n_steps
    model = TD3(
        "MlpPolicy", env, learning_rate=lr, buffer_size=100_000, learning_starts=warmup, batch_size=128, tau=5e-3,
        gamma=0.99, train_freq=1, gradient_steps=1, policy_delay=2, target_policy_noise=float(np.sqrt(0.2)),
        target_noise_clip=0.5, action_noise=NormalActionNoise(np.zeros(n_act), np.full(n_act, np.sqrt(0.2))),
        policy_kwargs={"net_arch": {"pi": [64, 128, 64], "qf": [64, 128]}}, seed=seed, device="cpu", verbose=0,
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=episodes * steps_per_episode)
    wall = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / f"seed-{seed}.zip")
    return {"seed": seed, "episodes": episodes, "steps": episodes * steps_per_episode, "wall_s": round(wall, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--N", type=int, default=20)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--warmup", type=int, default=3000)
    ap.add_argument("--out", type=Path, default=Path("runs/sb3-td3"))
    a = ap.parse_args()
    torch.set_num_threads(1)
    rows = [train_one(int(s), a.episodes, a.out, a.N, a.lr, a.warmup) for s in a.seeds.split(",")]
    (a.out / "training.json").write_text(json.dumps({"N": a.N, "lr": a.lr, "warmup": a.warmup, "runs": rows}, indent=1))
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
