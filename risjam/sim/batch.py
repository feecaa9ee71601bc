"""The batch simulator: B independent UAV episodes stepped together (training, testing and Baseline 2 use it).

One slot of :meth:`BatchSim.step`: apply the acceleration under (1a)-(1f) and the altitude floor -> draw the slot's
fading at the new position -> set the RIS phases (the action's θ = π a, or Baseline 2's solver under perfect CSI),
quantised to ``phase_bits`` -> SINR (eq.snrsnr), rate (eq.everate) and reward r_t = R_U^t + ζ (d_F^{t-1} - d_F^t)
(eq-reward), or the learner's variant of it (:class:`RewardOptions`, computed by :func:`slot_reward` only).

Randomness: every fading link of episode i has its own stream ``default_rng((*keys[i], STREAM_TAG, link))``
(B-U, J-U, B-R, J-R; the start jitter has link 0), consumed in fixed-size chunks.  So a link's draws depend only on
the episode key and the link -- not on the batch, on N, or on whether the system has a RIS: Baseline 1, N = 20 and
N = 40 see the same direct-link fading in the same episode (common random numbers).  With ``ris_fading = "episode"``
the NLoS parts of h_BR, h_JR are drawn once at reset and held for the episode.

A moving jammer (``jammer_motion`` other than ``"static"``) follows :func:`channels.jammer_track`, drawn at reset from
its own stream (link ``"jammer"``); J-U and J-R follow it every slot.  ``"static"`` takes none of these code paths (the
fixed-jammer results are unchanged bit for bit).  Link ``"csi"`` is reserved for phase solvers that draw CSI errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from risjam.errors import RisjamError
from risjam.scenario import Scenario
from risjam.sim import channels as ch
from risjam.sim import mobility

OBS_DIM = 7
POS_SCALE_M = 100.0  # observation scale of q_t - q_F
LOG_SINR_CLIP = 10.0  # observation carries log10(γ) clipped to ±10
FADING_CHUNK = 64  # slots of fading drawn per link and episode at a time (fixed: part of the random stream's definition)
STREAM_TAG = 0x5EED  # separates the per-link streams (*key, STREAM_TAG, link) from any other use of an episode key
LINK_IDS = {"start": 0, "bu": 1, "ju": 2, "br": 3, "jr": 4, "jammer": 5, "csi": 6}


def episode_streams(key: int | Sequence[int], links: Sequence[str]) -> dict[str, np.random.Generator]:
    """One generator per link of an episode key (an int or a tuple of ints)."""
    base = (key,) if isinstance(key, (int, np.integer)) else tuple(key)
    return {link: np.random.default_rng((*map(int, base), STREAM_TAG, LINK_IDS[link])) for link in links}


def cscg(gens: Sequence[np.random.Generator], shape: tuple[int, ...]) -> np.ndarray:
    """CSCG(0, 1) draws (len(gens), *shape), row i from gens[i] (re/im interleaved, in a fixed order)."""
    draws = np.empty((len(gens), *shape, 2))
    for i, g in enumerate(gens):
        g.standard_normal(out=draws[i])
    draws *= np.sqrt(0.5)
    return draws.view(np.complex128)[..., 0]

SHAPINGS = ("paper", "potential")


@dataclass(frozen=True)
class RewardOptions:
    """The learner's options of eq-reward (none in the paper; the defaults are the paper's reward).

    Why: (P1) maximises the undiscounted sum rate with q_F reached at T (1b), but the learners maximise the
    discounted return of eq-reward, whose shaping sums to
    ζ d_0 - ζ (1 - γ) Σ_{t=1}^{T_w-1} γ^{t-1} d_t - ζ γ^{T_w-1} d_{T_w}: a hidden per-slot penalty ζ (1 - γ) d_t
    (0.3 d_t at ζ = 30, γ = 0.99) that rewards early progress and punishes any detour for rate.

    * ``shaping``: ``"paper"``, r_t = R_U^t + ζ (d_{t-1} - d_t) (eq-reward); ``"potential"``,
      r_t = R_U^t + ζ (d_{t-1} - γ d_t) = R_U^t + γ Φ(q_t) - Φ(q_{t-1}) with Φ = -ζ d, the potential-based shaping of
      Ng, Harada & Russell (ICML 1999), which leaves the optimal policy unchanged.  Its discounted sum telescopes to
      ζ d_0 - γ^{T_w} ζ d_{T_w}: a constant and a pull toward q_F at the end of the mission (Φ there is not 0), no
      per-slot penalty; with γ = 1 it is the paper's shaping.
    * ``gamma``: γ of the potential; it must be the discount of the learner that trains on the reward (the learner
      passes its own; a Gymnasium user passes theirs).  Unused by ``"paper"``.
    * ``terminal_penalty`` w >= 0: the reward of the last slot t = T_w gains -w d_{T_w}, so that (1b), q_F reached at
      T, is part of the return (a soft form of the constraint).  0: none.
    """

    shaping: str = "paper"
    gamma: float = 0.99
    terminal_penalty: float = 0.0

    def __post_init__(self) -> None:
        for key in ("gamma", "terminal_penalty"):
            try:
                object.__setattr__(self, key, float(getattr(self, key)))
            except (TypeError, ValueError):
                raise RisjamError(f"{key} must be a number, got {getattr(self, key)!r}") from None
        if self.shaping not in SHAPINGS:
            raise RisjamError(f"shaping must be one of {', '.join(SHAPINGS)}, got {self.shaping!r}")
        if not 0.0 <= self.gamma <= 1.0:
            raise RisjamError(f"gamma must lie in [0, 1], got {self.gamma}")
        if not math.isfinite(self.terminal_penalty) or self.terminal_penalty < 0:
            raise RisjamError(f"terminal_penalty must be a number >= 0, got {self.terminal_penalty}")


#: the paper's reward, eq-reward
PAPER_REWARD = RewardOptions()
#: the aligned reward's terminal penalty w, in units of ζ (a metre short of q_F at T costs what a metre of progress
#: earns); with ``shaping = "potential"`` it is the rate-aligned reward of the learners (``risjam.stats.returns``)
ALIGNED_PENALTY_PER_ZETA = 1.0


def slot_reward(rate: np.ndarray, d_prev: np.ndarray, d: np.ndarray, zeta: float,
                options: RewardOptions = PAPER_REWARD, last: bool | np.ndarray = False) -> np.ndarray:
    """r_t of eq-reward, or its variant under ``options``: the one place the reward is computed.

    rate R_U^t, d_prev = ||q_{t-1} - q_F||, d = ||q_t - q_F||: arrays of one shape (or broadcasting); ``last``: slot
    t is the last, T_w (a bool, or a bool array of that shape).  Arithmetic only, so numpy arrays and torch tensors
    (with ``last`` a bool tensor; differentiable, the planner's) alike.  The paper's reward is evaluated as
    ``rate + ζ (d_prev - d)`` with no other operation, so its numbers are unchanged bit for bit; the terminal
    penalty is subtracted as ``w d last`` (exactly w d at the last slot, exactly 0 elsewhere).
    """
    if options.shaping == "paper":
        r = rate + zeta * (d_prev - d)
    else:  # "potential": ζ (d_{t-1} - γ d_t)
        r = rate + zeta * (d_prev - options.gamma * d)
    if options.terminal_penalty:
        r = r - options.terminal_penalty * d * last
    return r


PhaseSolver = Callable[[dict, np.ndarray], np.ndarray]  # (channels, theta_prev (B, N)) -> theta (B, N)
# Optional solver methods, called by reset in this order: bind(sim, keys) (a solver that reads the slot's geometry,
# sim.q / sim.jammer_position, or draws per-episode randomness from the keys), then reset(initial channels).


@dataclass
class StepResult:
    """One slot for the whole batch; arrays have leading dimension B."""

    obs: np.ndarray  # (B, 7) float32; (B, 8) with the clock
    reward: np.ndarray  # (B,)
    rate: np.ndarray  # (B,) bit/s/Hz
    sinr: np.ndarray  # (B,) linear
    distance: np.ndarray  # (B,) ||q_t - q_F||
    position: np.ndarray  # (B, 3)
    velocity: np.ndarray  # (B, 3)
    acceleration: np.ndarray  # (B, 3) applied
    theta: np.ndarray  # (B, N) applied phases in [-π, π)
    channels: dict  # h_bu, h_ju (B,), h_br, h_jr, h_ru (B, N)
    done: bool  # the horizon T_w is reached (a time limit, not a terminal state)
    jammer_position: np.ndarray | None = None  # (B, 3) where the jammer is in this slot


def observation(q: np.ndarray, v: np.ndarray, gamma: np.ndarray, sc: Scenario,
                remaining: float | None = None) -> np.ndarray:
    """s_t = {q_t - q_F, V_t, γ_U^t} scaled to O(1): (q - q_F)/100 m, V/V_max, clip(log10 γ, ±10); float32 (B, 7).

    ``remaining`` given (the learner's clock option, not in the paper): a last column (T - t)/T, (B, 8).
    """
    log_g = np.clip(np.log10(np.maximum(gamma, 1e-300)), -LOG_SINR_CLIP, LOG_SINR_CLIP)
    cols = [(q - sc.q_goal) / POS_SCALE_M, v / sc.v_max, log_g[:, None]]
    if remaining is not None:
        cols.append(np.full((len(q), 1), remaining))
    return np.concatenate(cols, axis=1).astype(np.float32)


def wrap_phase(theta: np.ndarray) -> np.ndarray:
    """Map phases to [-π, π)."""
    return (theta + np.pi) % (2 * np.pi) - np.pi


class BatchSim:
    """Vectorised simulator of B episodes; see the module docstring for the order of events in a slot."""

    def __init__(self, scenario: Scenario, phase_solver: PhaseSolver | None = None, clock: bool = False,
                 reward: RewardOptions | None = None):
        """``clock``: observations carry the remaining mission time (T - t)/T as an 8th entry (1 at reset, 0 after the
        last slot; the learner's ``clock`` option, not in the paper).  ``reward``: the learner's reward options
        (:class:`RewardOptions`; None: the paper's eq-reward)."""
        self.sc = scenario
        self.clock = bool(clock)
        self.reward_options = PAPER_REWARD if reward is None else reward
        lowest = scenario.q_start - [0.0, 0.0, scenario.start_jitter_m]
        if not mobility.safe(lowest[None, :], scenario.v_start[None, :], scenario)[0]:
            raise RisjamError("scenario key 'q_start': too low to level out above z_min_m from the initial descent")
        self.phase_solver = phase_solver if scenario.ris else None
        self.n = scenario.n_elements if scenario.ris else 0
        self.obs_dim = OBS_DIM + int(self.clock)
        self.action_dim = 3 if (self.n == 0 or self.phase_solver is not None) else self.n + 3
        self._widths = ch.link_widths(scenario)
        self._per_slot = [k for k in ch.LINKS if self._widths[k] and (k in ("bu", "ju") or scenario.ris_fading == "slot")]
        self._static = ch.ris_static(scenario) if scenario.ris else None
        self._moving = scenario.jammer_motion != "static"
        self._jammer_track: np.ndarray | None = None
        self.t = 0
        self.batch_size = 0

    # --- randomness ---
    def _refill(self) -> None:
        self._fading = {k: cscg(self._rngs[k], (FADING_CHUNK, self._widths[k])) for k in self._per_slot}
        self._chunk_pos = 0

    def _draw(self) -> dict[str, np.ndarray]:
        """This slot's CSCG draws per link (B, width); per-episode links repeat their reset draw."""
        if self._chunk_pos == FADING_CHUNK:
            self._refill()
        w = dict(self._held)
        w.update({k: f[:, self._chunk_pos] for k, f in self._fading.items()})
        self._chunk_pos += 1
        return w

    # --- episode API ---
    def reset(self, keys: Sequence[int | Sequence[int]]) -> np.ndarray:
        """Start one episode per key; returns the initial observations (B, 7).

        The initial SINR uses θ = 0 and the first slot's fading at q_0 (that draw is consumed).
        """
        if len(keys) == 0:
            raise RisjamError("BatchSim.reset needs at least one episode key")
        sc = self.sc
        links = ("start", *ch.LINKS, "jammer") if self._moving else ("start", *ch.LINKS)
        streams = [episode_streams(k, links) for k in keys]
        self._rngs = {link: [st[link] for st in streams] for link in links}
        self.batch_size = b = len(keys)
        jitter = np.zeros((b, 3))
        if sc.start_jitter_m > 0:
            jitter = np.stack([g.uniform(-sc.start_jitter_m, sc.start_jitter_m, 3) for g in self._rngs["start"]])
        self.q = np.broadcast_to(sc.q_start, (b, 3)) + jitter
        self.v = np.broadcast_to(sc.v_start, (b, 3)).copy()
        self.theta = np.zeros((b, self.n))
        self.t = 0
        self._held = {k: cscg(self._rngs[k], (self._widths[k],)) for k in ch.LINKS if k not in self._per_slot}
        self._refill()
        self._jammer_track = ch.jammer_track(sc, self._rngs["jammer"], sc.n_steps) if self._moving else None
        channels = ch.channels_from_draws(self.q, sc, self._draw(), self._static, self._jammer_at(0))
        gamma = ch.sinr(channels, self.theta, sc.p_bs_w, sc.p_jam_w, sc.noise_w, sc.evm)
        self.last_channels, self.last_sinr = channels, gamma  # the initial slot (the Gymnasium reset info)
        if self.phase_solver is not None and hasattr(self.phase_solver, "bind"):
            self.phase_solver.bind(self, keys)  # solvers that read the geometry (self.q, jammer_position) or the keys
        if self.phase_solver is not None and hasattr(self.phase_solver, "reset"):
            self.phase_solver.reset(channels)  # stateful solvers (e.g. CSI of the previous slot) start per episode
        return observation(self.q, self.v, gamma, sc, self._remaining())

    def _remaining(self) -> float | None:
        """(T - t)/T = (T_w - t)/T_w after slot t, or None without the clock."""
        return (self.sc.n_steps - self.t) / self.sc.n_steps if self.clock else None

    def _jammer_at(self, t: int) -> np.ndarray | None:
        """(B, 3) jammer positions of slot t of a moving jammer; None for the static one."""
        return None if self._jammer_track is None else self._jammer_track[:, t]

    @property
    def jammer_position(self) -> np.ndarray:
        """(B, 3) where the jammer is in the current slot."""
        qj = self._jammer_at(self.t)
        return np.broadcast_to(self.sc.q_jammer, (self.batch_size, 3)).copy() if qj is None else qj.copy()

    def phases_from_action(self, action: np.ndarray) -> np.ndarray:
        """θ = π a for the first N action entries, wrapped to [-π, π)."""
        return wrap_phase(np.pi * action[:, : self.n])

    def step(self, action: np.ndarray) -> StepResult:
        """Advance every episode by one slot. action: (B, action_dim) in [-1, 1] (clipped)."""
        sc = self.sc
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.batch_size, self.action_dim):
            raise ValueError(f"action shape {action.shape}, expected {(self.batch_size, self.action_dim)}")
        if self.t >= sc.n_steps:
            raise RuntimeError("episode is over: call reset()")
        action = np.clip(action, -1.0, 1.0)
        d_prev = np.linalg.norm(self.q - sc.q_goal, axis=-1)
        self.q, self.v, acc = mobility.step(self.q, self.v, sc.a_max * action[:, -3:], sc)
        self.t += 1  # the new slot: self.q, jammer_position and the channels below are this slot's
        channels = ch.channels_from_draws(self.q, sc, self._draw(), self._static, self._jammer_at(self.t))
        if self.phase_solver is not None:
            theta = wrap_phase(np.asarray(self.phase_solver(channels, self.theta), dtype=np.float64))
        else:
            theta = self.phases_from_action(action)
        theta = ch.quantise_phases(theta, sc.phase_bits)  # the RIS hardware applies its nearest level
        self.theta = theta
        gamma = ch.sinr(channels, theta, sc.p_bs_w, sc.p_jam_w, sc.noise_w, sc.evm)
        r = ch.rate(gamma)
        d = np.linalg.norm(self.q - sc.q_goal, axis=-1)
        self.last_channels, self.last_sinr = channels, gamma
        reward = slot_reward(r, d_prev, d, sc.zeta, self.reward_options, last=self.t >= sc.n_steps)  # eq-reward
        return StepResult(
            obs=observation(self.q, self.v, gamma, sc, self._remaining()), reward=reward, rate=r, sinr=gamma,
            distance=d, position=self.q.copy(), velocity=self.v.copy(), acceleration=acc, theta=theta,
            channels=channels, done=self.t >= sc.n_steps, jammer_position=self.jammer_position,
        )
