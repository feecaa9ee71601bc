"""Gymnasium view (B = 1) of the batch simulator: ``gymnasium.make("risjam/RisUav-v0", N=40)``.

Action: Box([-1, 1]^(N+3)): the first N entries give the RIS phases θ = π a, the last 3 the accelerations A_max a
(Baseline 1, ``ris=False``: 3 entries).  Observation: the paper's state {q_t - q_F, V_t, γ_U^t} scaled as in
:func:`risjam.sim.batch.observation`.  Episodes end by truncation after T_w = T/δ slots (no terminal state).
``clock=True`` (``gymnasium.make("risjam/RisUav-v0", clock=True)``; the learner's clock option, not in the paper)
appends the remaining mission time (T - t)/T to the observation, bounds [0, 1]: 1.0 at reset, 0.0 after the last slot.
The reward is eq-reward; a user's own agent can train on the learner's reward options instead
(:class:`risjam.sim.batch.RewardOptions`, beyond the paper): ``shaping="potential"`` with the agent's discount
``gamma`` (potential-based shaping ζ (d_{t-1} - γ d_t), Ng, Harada & Russell 1999) and ``terminal_penalty=w`` (-w d_{T_w}
at the last slot; needs ``terminal=True``, which needs ``clock=True``: the end of the mission is then reported as
``terminated``, a true terminal state, instead of ``truncated``), e.g. the aligned reward of ``risjam.stats.returns``:
``gymnasium.make("risjam/RisUav-v0", shaping="potential", gamma=0.997, terminal_penalty=30, terminal=True, clock=True)``.
``info`` of every step: position, velocity, acceleration (applied), theta (applied), sinr, rate, distance_to_goal and
channels (h_bu, h_ju complex scalars; h_br, h_jr, h_ru length-N arrays) of that slot, drawn at ``info["position"]``.
``reset`` gives the same keys for the initial slot: the initial state, zero acceleration, θ = 0 and that slot's
channels, SINR and rate (the ones behind the initial observation).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from risjam.scenario import Scenario, load_scenario
from risjam.sim import channels as ch
from risjam.errors import RisjamError
from risjam.sim.batch import LOG_SINR_CLIP, OBS_DIM, POS_SCALE_M, BatchSim, RewardOptions

ENV_ID = "risjam/RisUav-v0"


class RisUavEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | None = None, clock: bool = False, terminal: bool = False,
                 shaping: str = "paper", gamma: float = 0.99, terminal_penalty: float = 0.0, **overrides: Any):
        """Any scenario key as a keyword (``overrides``); ``clock``, ``terminal`` and the reward options: see the module
        docstring (all off by default: the paper's state, time limit and reward)."""
        if terminal and not clock:
            raise RisjamError(f"{ENV_ID}: terminal=True needs clock=True: without the remaining time in the "
                              "observation the last slot looks like any other")
        if terminal_penalty and not terminal:
            raise RisjamError(f"{ENV_ID}: terminal_penalty needs terminal=True (and clock=True): the penalty is paid "
                              "at the last slot, which an agent tells apart only as a terminal state with the clock")
        try:
            reward = RewardOptions(shaping, gamma, terminal_penalty)
        except RisjamError as exc:
            raise RisjamError(f"{ENV_ID}: {exc}") from None
        self.terminal = bool(terminal)
        self.scenario = scenario.replace(**overrides) if scenario is not None else load_scenario(overrides)
        self.sim = BatchSim(self.scenario, clock=clock, reward=reward)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.sim.action_dim,), dtype=np.float32)
        sc = self.scenario
        reach = (np.linalg.norm(sc.q_start - sc.q_goal) + np.sqrt(3) * sc.start_jitter_m + sc.v_max * sc.horizon_s)
        high = np.array([reach / POS_SCALE_M] * 3 + [1.0] * 3 + [LOG_SINR_CLIP], dtype=np.float32)
        low = -high
        if clock:  # remaining time (T - t)/T in [0, 1]
            high, low = np.append(high, np.float32(1.0)), np.append(low, np.float32(0.0))
        self.observation_space = gym.spaces.Box(low, high, (OBS_DIM + int(clock),), dtype=np.float32)  # reachable

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Episode key = ``seed`` when given (so ``reset(seed=k)`` == ``BatchSim.reset([k])``), else drawn from np_random."""
        super().reset(seed=seed)
        key = seed if seed is not None else int(self.np_random.integers(0, 2**63 - 1))
        sim = self.sim
        obs = sim.reset([key])
        q, gamma = sim.q.copy(), sim.last_sinr
        info = _info(q, sim.v.copy(), np.zeros_like(q), sim.theta.copy(), gamma, ch.rate(gamma),
                     np.linalg.norm(q - self.scenario.q_goal, axis=-1), sim.last_channels)
        return obs[0], info

    def step(self, action):
        res = self.sim.step(np.asarray(action, dtype=np.float64).reshape(1, -1))
        info = _info(res.position, res.velocity, res.acceleration, res.theta, res.sinr, res.rate, res.distance,
                     res.channels)
        end = bool(res.done)  # the mission's end: terminated with the terminal option, else truncated (a time limit)
        return res.obs[0], float(res.reward[0]), end and self.terminal, end and not self.terminal, info


def _info(position, velocity, acceleration, theta, sinr, rate, distance, channels) -> dict[str, Any]:
    """``info`` of the env's single episode from batch arrays (B = 1); one builder so reset and step share the keys."""
    return {
        "position": position[0], "velocity": velocity[0], "acceleration": acceleration[0], "theta": theta[0],
        "sinr": float(sinr[0]), "rate": float(rate[0]), "distance_to_goal": float(distance[0]),
        "channels": {k: (v[0] if v.ndim == 1 else v[0].copy()) for k, v in channels.items()},
    }


def register() -> None:
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="risjam.sim.env:RisUavEnv")
