"""Non-learning reference flights: fly straight to q_F so as to arrive at T, with three RIS settings.

These are the yardsticks a learned system has to beat (issue "A reproduction you can trust").  All three fly the
same flight; they differ only in the RIS phases:

* ``straight``: θ = 0 (the action's first N entries are 0);
* ``straight-cophase``: the RIS co-phased to the BS path with the *previous* slot's channels (:class:`CoPhaseSolver`),
  i.e. delayed CSI of the B-U, B-R and R-U links, no knowledge of the jammer;
* ``straight-dinkelbach``: Baseline 2's per-slot Dinkelbach phases under perfect, instantaneous CSI
  (``risjam.systems.dinkelbach.dinkelbach_solver``).

**The flight** (:func:`straight_acceleration`, a feedback law on the remaining displacement and the remaining time).
With constant acceleration a_j in slot j, (1a)/(1c) give the position after the k remaining slots exactly::

    q_k = q + k δ V + δ² Σ_{j<k} (k - j - 1/2) a_j .

The displacement still missing when coasting is e = q_F - q - k δ V.  The plan that closes it with the smallest peak
speed accelerates as hard as (1d) allows along e first and then cruises: a_j = f_j a_lim(ê) ê with f_j = 1 for the
first slots and one fractional slot, where a_lim(ê) = A_max / max_i |ê_i| is the largest acceleration along ê with
every axis within A_max.  Only the first slot of the plan is applied, f_0 = min(1, ||e|| / (δ² a_lim (k - 1/2))),
and the plan is recomputed from the observed state every slot (receding horizon).  From V_0 (the scenario's
``v_start_speed`` towards q_F) this is "accelerate along the line to q_F, then cruise", arriving at q_F after exactly
the n_steps slots of the scenario (δ = T/300 in the paper's test protocol).  When q_F is out of reach in T, e keeps
pointing at q_F, every slot accelerates at a_lim and the mobility model caps the speed at V_max: the fastest feasible
straight flight, ending short of q_F (:func:`max_straight_distance` says how short).  (1e)-(1f) and the altitude
floor are enforced by ``risjam.sim.mobility.step`` as for every system; on the default geometry (pitch of the line
7.5°, climbing, speed from 2 m/s upwards) they never bind except V_max on unreachable flights.  On the default
scenario q_F (343 m away) is reachable for T ≥ 16.5 s (within the 10 m goal radius for T ≥ 16.2 s): at T = 5, 10, 15 s
the fastest flight ends 304, 209 and 56 m short.

Run directories of the references (``config.json``, no ``train.csv``, no policy) are written by
``risjam.systems.untrained.reference_run``; ``evaluate`` then flies the test protocol on them like on any run.
"""

from __future__ import annotations

import numpy as np

from risjam.scenario import Scenario
from risjam.sim.batch import OBS_DIM, POS_SCALE_M, wrap_phase

ALGOS = ("straight", "straight-cophase", "straight-dinkelbach")
DESCRIPTIONS = {
    "straight": "straight flight to q_F arriving at T (accelerate along the line, then cruise); RIS phases 0",
    "straight-cophase": "the same flight; RIS co-phased to the BS path from the previous slot's B-U, B-R, R-U channels",
    "straight-dinkelbach": "the same flight; Baseline 2's per-slot Dinkelbach phases under perfect instantaneous CSI",
}


# ----------------------------------------------------------------------------------------------------------- flight
def straight_acceleration(rel_goal: np.ndarray, velocity: np.ndarray, slots_left: int, delta: float,
                          a_max: float) -> np.ndarray:
    """The first slot's acceleration (..., 3) of the plan that reaches q_F after ``slots_left`` slots (module doc).

    rel_goal: q - q_F (..., 3) m; velocity: V (..., 3) m/s.  Returns accelerations with every |a_i| <= a_max.
    """
    k = max(int(slots_left), 1)
    e = -(np.asarray(rel_goal, dtype=np.float64) + k * delta * np.asarray(velocity, dtype=np.float64))
    norm = np.linalg.norm(e, axis=-1, keepdims=True)
    biggest = np.max(np.abs(e), axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        direction = np.where(norm > 0, e / np.where(norm > 0, norm, 1.0), 0.0)
        a_lim = np.where(biggest > 0, a_max * norm / np.where(biggest > 0, biggest, 1.0), 0.0)  # a_max / max|ê_i|
        frac = np.where(a_lim > 0, np.minimum(1.0, norm / (delta**2 * np.where(a_lim > 0, a_lim, 1.0) * (k - 0.5))),
                        0.0)
    a = frac * a_lim * direction
    return np.clip(a, -a_max, a_max)


class StraightPolicy:
    """Flight policy of the references: ``act(obs (S, B, 7)) -> (S, B, n_phases + 3)`` float32 in [-1, 1].

    Stateful (a slot counter for the remaining time): build a fresh one per rollout (``straight_policy``).  The phases
    (``with_phases``: the action carries N phase entries) are 0, i.e. θ = 0; otherwise a phase solver sets them.
    """

    seeds = (0,)
    obs_dim = OBS_DIM

    def __init__(self, scenario: Scenario, with_phases: bool):
        self.sc = scenario
        self.n_phases = scenario.n_elements if (with_phases and scenario.ris) else 0
        self.act_dim = self.n_phases + 3
        self.t = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        sc = self.sc
        rel_goal = obs[..., 0:3] * POS_SCALE_M
        velocity = obs[..., 3:6] * sc.v_max
        a = straight_acceleration(rel_goal, velocity, sc.n_steps - self.t, sc.delta, sc.a_max)
        self.t += 1
        phases = np.zeros(obs.shape[:-1] + (self.n_phases,))
        return np.clip(np.concatenate([phases, a / sc.a_max], axis=-1), -1.0, 1.0).astype(np.float32)


def straight_policy(scenario: Scenario, with_phases: bool) -> StraightPolicy:
    """A fresh reference flight policy for one test rollout on ``scenario`` (its δ and n_steps set the plan)."""
    return StraightPolicy(scenario, with_phases)


def line_acceleration_limit(scenario: Scenario) -> float:
    """a_lim = A_max / max_i |u_i|: the largest acceleration along the unit vector u from q_0 to q_F under (1d)."""
    u = scenario.q_goal - scenario.q_start
    u = u / np.linalg.norm(u)
    return float(scenario.a_max / np.max(np.abs(u)))


def max_straight_distance(scenario: Scenario) -> float:
    """The farthest a straight flight from V_0 = ``v_start_speed`` gets along the line in T = ``horizon_s``:
    accelerate at :func:`line_acceleration_limit` until V_max, then cruise (continuous time; the slotted flight
    gets the same up to A_max δ² for the slot in which V_max is reached)."""
    a, v0, vmax, t = line_acceleration_limit(scenario), scenario.v_start_speed, scenario.v_max, scenario.horizon_s
    t_acc = min(t, (vmax - v0) / a)
    return float(v0 * t_acc + 0.5 * a * t_acc**2 + vmax * (t - t_acc))


def reachable(scenario: Scenario) -> bool:
    """Whether a straight flight can end within the goal radius of q_F at T (:func:`max_straight_distance`)."""
    dist = float(np.linalg.norm(scenario.q_goal - scenario.q_start))
    return max_straight_distance(scenario) >= dist - scenario.goal_radius_m


# ----------------------------------------------------------------------------------------------------------- phases
def cophase(channels: dict) -> np.ndarray:
    """θ_n = arg(h_BU) - arg(conj(h_RU,n) h_BR,n), wrapped to [-π, π): every reflected BS term in phase with the
    direct one, which maximises |h_BU + h_RU^H Θ h_BR| (triangle inequality); (B, N) from h_bu (B,), h_br, h_ru (B, N)."""
    h_bu, h_br, h_ru = (np.asarray(channels[k]) for k in ("h_bu", "h_br", "h_ru"))
    return wrap_phase(np.angle(h_bu)[:, None] - np.angle(np.conj(h_ru) * h_br))


class CoPhaseSolver:
    """Phase solver of ``straight-cophase``: co-phasing (:func:`cophase`) with the *previous* slot's channels.

    ``BatchSim.reset`` calls :meth:`reset` with the initial slot's channels; every ``BatchSim.step`` calls the solver
    with the current slot's channels, and it returns the phases computed from the previous slot's, then remembers
    the current ones: one slot of CSI delay, as a real RIS controller would have.
    """

    _KEYS = ("h_bu", "h_br", "h_ru")

    def __init__(self) -> None:
        self._previous: dict | None = None

    def reset(self, channels: dict) -> None:
        self._previous = {k: np.array(channels[k], copy=True) for k in self._KEYS}

    def __call__(self, channels: dict, theta_prev: np.ndarray) -> np.ndarray:
        if self._previous is None:
            raise RuntimeError("CoPhaseSolver used before reset(channels)")
        theta = cophase(self._previous)
        self._previous = {k: np.array(channels[k], copy=True) for k in self._KEYS}
        return theta


__all__ = ["ALGOS", "CoPhaseSolver", "StraightPolicy", "cophase", "line_acceleration_limit", "max_straight_distance",
           "reachable", "straight_acceleration", "straight_policy"]
