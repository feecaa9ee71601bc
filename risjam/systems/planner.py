"""Baseline 3: model-based joint trajectory and RIS optimisation of problem (P1) (eq. prob1), the model known.

It must not be tuned per test episode with knowledge of that episode's future fading: it plans on the channel
statistics (its own K draws), like an operator who knows the model, and gets the slot's perfect CSI only for its
phases.

Problem.  For one mission (duration T, T_w slots of δ = T/T_w, the test scenario of ``scenario_for_test``) maximise
the expected sum rate  Σ_t E[R_U^t]  over the requested accelerations A_1..A_{T_w} (decision variables, (T_w, 3)),
subject to the dynamics (1a), (1c), the box (1d) |A_i| <= A_max, (1e) V_min <= ||V_t|| <= V_max, (1f)
|V_z| <= sin ϑ ||V_t||, the altitude floor in the mobility model's form (the safe set
z_t - z_min >= ``mobility.descent_margin(V_t)``) and the destination constraint (1b), relaxed to the reporting
radius: ||q_{T_w} - q_F|| <= ``goal_radius_m``.  E is the sample average over K fading draws (``draws``), generated
by :class:`~risjam.sim.batch.BatchSim` itself for the training-style episode keys ``(seed, 1..K)`` and held fixed
during the optimisation (common random numbers); the test keys ``(TEST_STREAM, e)`` are never used.

RIS phases.  At test time the phases are Dinkelbach's per-slot optimum under that slot's perfect CSI (Baseline 2's
solver, ``registry.phase_solver_for("baseline3")``).  Inside the optimisation loop the per-slot optimal SINR is
replaced by a closed-form surrogate, its triangle-inequality upper bound

    γ̄ = P_t (|h_BU| + Σ_n |h_RU,n h_BR,n|)² / (P_J max(|h_JU| - Σ_n |h_RU,n h_JR,n|, 0)² + σ²),

i.e. the SINR of "phases that co-phase every BS path and null the jammer at once".  It is exact without a RIS, and
1-1.3 bit/s/Hz above the Dinkelbach optimum 3-5 m from the RIS, < 0.7 bit/s/Hz elsewhere (measured on the default
scenario, N = 20).  Since |h_RU,n| = sqrt(ρ)/d_RU, it depends on the trajectory only through |h_BU|, |h_JU| and d_RU,
so it is smooth in q and its gradient costs as little as the no-RIS rate.  (A bound is the max over a relaxed phase
set, so its gradient *is* the envelope-theorem gradient of that relaxed problem.)  The final plan is scored with the
Dinkelbach phases on the same K draws by flying it through BatchSim (``objective_dinkelbach``), and the test protocol
scores it on the test episodes.

Method.  Augmented Lagrangian (Powell-Hestenes-Rockafellar) over the inequality constraints g(A) <= 0 of (1e), (1f),
the floor, (1b) and a stand-off from the BS, jammer and RIS points (``standoff_m``, below), each tightened by a small
margin (``margin_*``) so that the replay through ``mobility.step`` applies the plan unscaled (no scaling, no pull-up);
the box (1d) is kept exactly, as bounds.  Each round minimises the merit -J + penalty over the box, by default with
L-BFGS-B (scipy, ``method = "lbfgs"``; gradient by torch autograd in float64 through the differentiable dynamics
(1a), (1c), written as prefix sums); ``method = "newton"`` is a projected Newton method with Levenberg-Marquardt
damping instead (:func:`solve`: the merit is a sum of per-slot functions of (q_t, V_t), affine in A, so its exact
Hessian comes from six Hessian-vector products in O(T_w²)); it converges faster to the *nearest* local optimum and
so finds worse ones here (T = 30 s, via-ris start, null_smoothing 0.05: 5.1 against L-BFGS-B's 6.7 bit/s/Hz),
which is why it is not the default.  After a round, λ <- max(0, λ + μ g) and μ <- 10 μ unless the violation fell
below a quarter.
Convergence: max violation of the tightened constraints <= ``feas_tol`` and a relative change of the mean-rate
objective <= ``rtol`` over the last round, or ``rounds`` rounds (``converged`` records which); the objective after
every inner iteration is kept (``history``).  The surrogate has sharp (smoothed) jammer-null thresholds, one per
draw and slot, so the last digits converge slowly: ``rtol`` = 1e-4 is the precision claimed.  Starts (each
optimised, the best surrogate objective wins): ``straight`` (guidance to q_F), ``via-bs`` and ``via-ris`` (guidance
to a point 2 m above the BS / 1 m above the RIS, orbit there, leave at the latest slot that still reaches q_F); the
guidance is a saturated velocity-tracking law flown through ``mobility.step``, so every start is feasible.

Stand-off.  The model's path loss grows without bound as the UAV approaches a node (|h_RU| = sqrt(ρ)/d_RU), and an
unconstrained optimiser parks a slot on the RIS point (d_RU -> 1e-11 m, a rate of ~100 bit/s/Hz for that slot).  The
planner keeps d >= ``standoff_m`` = 1 m, the reference distance of ρ (the far-field model is not meant for less); the
paper's problem has no such constraint and the learners are not held to it (0 turns it off).  ``ris_standoff_m``
raises the RIS's alone (d_RU >= max(standoff_m, ris_standoff_m) at every slot, a constraint of the augmented
Lagrangian like the others).  The default is :data:`FAR_FIELD_STANDOFF_M` = 10 m, the admissible plan the learners
are measured against (``--hp ris_standoff_m=0`` gives the 1 m plan of the paper's unbounded model, whose optimum is
earned where that model is not valid).  10 m covers the deep-null zone next to the RIS, where
Dinkelbach cancels the jammer by 85-110 dB (about 3 m for N = 20, 5-6 m for N = 40), and N = 20's far-field distance
2D²/λ = 20.5 λ = 8.2 m at ≈ 755 MHz (the carrier at which ρ = -30 dB at 1 m is the free-space loss): at T = 30 s the
unbounded plan passes 1.4 m from q_R and earns 80-83 % of its rate within 10 m of it.

Physical-model bounds.  The surrogate uses the scenario's R-U distance bound (``channels.ris_uav_distance``:
d_RU -> max(d_RU, ``ris_min_distance_m``)) and its SINR formula with the EVM distortion noise
(``channels.sinr_from_powers``: γ̄ = S̄ / (J̄ + σ² + 2κ²(S̄ + J̄)), still an upper bound, being increasing in S̄ and
decreasing in J̄), so it plans on the model the simulator evaluates.  The B-U and J-U bounds
(``bs_min_distance_m``, ``jammer_min_distance_m``, ``channels.direct_distance``) enter its direct gains alike, and
every bound is also a stand-off: the plan keeps d >= the bound of that node's link (``planner_solver.standoffs``).

Surrogate smoothing.  The bound jumps from jammer-limited to noise-limited where the reflected jammer amplitude
reaches |h_JU| (a relative width ~1e-5: a cliff for any local optimiser).  The loop therefore uses
max(|h_JU| - Σ|h_RU,n h_JR,n|, 0) smoothed by a softplus of width ``null_smoothing`` x |h_JU| (0.02); this only lowers
the surrogate.

Destination.  (1b) is a hard constraint (penalised, then checked on replay) when some start or a phase-1 solve
(minimise ||q_T - q_F|| under the other constraints) reaches it; for a T too short to reach q_F (T = 5, 10 s here)
the plan keeps ||q_T - q_F|| <= d_min + ``goal_slack_m`` instead and records ``reachable = False``.

Objective "return" (``--hp objective=return``; issue #30).  The learners do not maximise (P1): they maximise the
discounted return of eq-reward from q_0, Σ_t γ^{t-1} (R_U^t + ζ (d_{t-1} - d_t)) at γ = 0.99 (``gamma``), whose
shaping hides a per-slot penalty ζ (1 - γ) d_t.  With ``objective = "return"`` the planner maximises that return
instead (:meth:`Model.mission_return`: the surrogate rate above in ``batch.slot_reward``, the one reward definition,
averaged over the K draws), under the same (1a), (1c)-(1f), floor, stand-offs and phase model but without (1b) (the
learners have none); ``objective`` and ``objective_dinkelbach`` of the plan are then returns.  Its starts add
``learned``: the committed learned flight of the largest return (of results directory ``learned_from``, chosen and
reconstructed by ``untrained.learned_start``), because the problem has many local optima; its accelerations are
reconstructed from its positions (:func:`accelerations_from_positions`, exact up to the CSV's rounding) rather than
its positions taken as a start, since the decision variables are accelerations and the replay through
``mobility.step`` then keeps the start feasible.  A plan or run recorded without ``objective`` is a "rate" plan.
``reward = "aligned"`` (``--hp reward=aligned``, with ``--hp gamma=0.997``, the aligned learners' γ) maximises the
return of the rate-aligned reward the learners now train on instead (``planner_solver.reward_options``: potential
shaping ζ (d_{t-1} - γ d_t) and the terminal penalty -w d_{T_w}, w = ζ; its return is Σ_t γ^{t-1} R_U^t + ζ d_0 -
γ^{T_w-1} (γ ζ + w) d_{T_w}), and the start ``learned`` is then ranked by that return; a plan recorded without
``reward`` is a "paper" one.

Replay.  The plan stored is the acceleration schedule *applied* by ``mobility.step`` when the optimised requests are
flown from q_0 (identical to the requests whenever the margins held, which ``scaled_slots`` counts); so the replay
through BatchSim reproduces the planned positions (float32 actions: < 1e-5 m) and satisfies (1a)-(1f) and the floor
by the mobility model's guarantee.

Without a RIS (N = 0; issue #31).  With ``ris = false`` (the scenario of Baseline 1: h_RU = 0, no phases) the
planner plans the same problem on the physics the simulator evaluates for that scenario: :meth:`Model.rates` is then
the simulator's rate itself (eqs. (eq.snrsnr), (eq.everate) on the direct links, with the scenario's link bounds and
EVM; no surrogate), there is no stand-off from q_R (no RIS is there; ``standoffs``), the starts and settings are the
same, and the plan is flown through BatchSim without a phase solver.  Its run is ``baseline3-N0`` (n_elements 0), so
planner(N) - planner(0) is the RIS gain of the optimal flight (``risjam.stats.ris_gain``).

Moving jammer.  With ``jammer_motion`` other than "static" the planner plans for the jammer at its nominal position
q_jammer (it knows the model's statistics, not the track); the phases still see the slot's true channels.

Plans for the test protocol.  A plan is made for :func:`planning_scenario` of the test scenario (phase resolution
and jammer motion at their static, continuous values), so one plan per mission duration serves every test-time
variant.  The plan cache and the run directory (``risjam baseline planner``, ``reproduce-all``'s ``baseline3-N20``)
are written by ``risjam.systems.untrained``; this module holds no files (:meth:`Plan.to_bytes`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, fields
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from risjam.errors import RisjamError, did_you_mean
from risjam.scenario import Scenario
from risjam.sim import mobility
from risjam.systems.planner_solver import REWARDS, Model, discounted_return, reward_options, solve

ALGO = "baseline3"
STARTS = ("straight", "via-bs", "via-ris")
#: the start of the best committed learned flight (objective "return"; its schedule comes from the caller,
#: ``untrained.learned_start``, which reads it from the committed test steps of ``learned_from``)
LEARNED_START = "learned"
OBJECTIVES = ("rate", "return")
PAPER_GAMMA = 0.99  # the learners' discount (Table II)
#: a RIS stand-off (``ris_standoff_m``) that keeps the plan out of the deep-null and near-field zone (module docstring)
FAR_FIELD_STANDOFF_M = 10.0
#: settings added after plans were first recorded, with the value those plans were made with: recorded (to_dict)
#: only when set otherwise, so every earlier plan cache and config.json still matches its settings
_LATER_SETTINGS = {"ris_standoff_m": 0.0, "objective": "rate", "gamma": PAPER_GAMMA, "learned_from": "results",
                   "reward": "paper"}
#: settings of the "return" objective (and of the learned start): always recorded when they are in use
_RETURN_SETTINGS = ("gamma",)


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of the planner (its "hyperparameters"; recorded in config.json under "planner")."""

    draws: int = 16  # K fading draws of the sample average (training-style keys (seed, 1..K))
    seed: int = 0  # first entry of the planning keys
    starts: tuple[str, ...] = STARTS
    max_iter: int = 600  # inner-solver iterations per augmented-Lagrangian round
    rounds: int = 10  # augmented-Lagrangian rounds at most
    mu0: float = 10.0  # initial penalty weight (per (m/s)² or m² of violation, against a mean rate in bit/s/Hz)
    feas_tol: float = 1e-4  # max violation of the tightened constraints at convergence (m/s, m)
    rtol: float = 1e-4  # relative change of the objective over a round at convergence
    gtol: float = 1e-7  # Newton: largest projected-gradient entry at which a round stops
    method: str = "lbfgs"  # inner solver of a round: "lbfgs" (L-BFGS-B, scipy) or "newton" (projected Newton)
    margin_speed: float = 0.01  # m/s inside (1e)
    margin_pitch: float = 1e-3  # inside sin ϑ of (1f)
    margin_floor_m: float = 0.01  # m above the floor's safe set
    margin_goal_m: float = 0.5  # m inside goal_radius_m
    goal_slack_m: float = 1.0  # unreachable q_F: allowed excess over the closest reachable distance
    null_smoothing: float = 0.02  # softplus width of the surrogate's jammer-null threshold, relative to |h_JU|
    objective_scale: float = 1.0  # merit = -scale * mean rate + penalties
    standoff_m: float = 1.0  # keep ||q_t - q_X|| >= this for X = BS, jammer, RIS (0: off; see the module docstring)
    ris_standoff_m: float = FAR_FIELD_STANDOFF_M  # keep ||q_t - q_R|| >= max(standoff_m, this) at every slot
    evaluate_dinkelbach: bool = True  # score the chosen plan with Dinkelbach phases on the K planning draws
    objective: str = "rate"  # "rate": (P1)'s mean rate with (1b); "return": the learners' return, no (1b)
    gamma: float = PAPER_GAMMA  # "return": the discount γ of the return (the learners')
    reward: str = "paper"  # "return": "paper" (eq-reward) or "aligned" (the aligned learners'; use gamma = 0.997)
    learned_from: str = "results"  # start "learned": the results directory of the committed flights (relative path)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["starts"] = list(self.starts)
        keep = {"learned_from"} if LEARNED_START in self.starts else set()
        keep |= set(_RETURN_SETTINGS) if self.objective == "return" else set()
        for key, legacy in _LATER_SETTINGS.items():
            if d[key] == legacy and key not in keep:
                del d[key]
        return d

    def reward_options(self, zeta: float):
        """The ``batch.RewardOptions`` of the return (and of the learned start's ranking) at the scenario's ζ."""
        return reward_options(self.reward, self.gamma, zeta)

    @property
    def ris_distance_m(self) -> float:
        """The stand-off from q_R the plan keeps: max(standoff_m, ris_standoff_m) (0: none)."""
        return max(self.standoff_m, self.ris_standoff_m)


def recorded_planner_config(record: Mapping[str, Any]) -> PlannerConfig:
    """The settings a plan or run was made with, from its record (``config.json`` "planner"): a setting added later
    and not recorded takes the value of :data:`_LATER_SETTINGS` (the one it was made with), not today's default."""
    return planner_config({**_LATER_SETTINGS, **dict(record)})


def planner_config(overrides: Mapping[str, Any] | None = None, base: PlannerConfig | None = None) -> PlannerConfig:
    """A validated PlannerConfig from ``key=value`` overrides (strings parsed to the field's type).  ``objective =
    return`` without ``starts`` among the overrides adds the start ``learned`` to the base's starts."""
    base = base or PlannerConfig()
    kinds = {f.name: type(getattr(base, f.name)) for f in fields(base)}
    values: dict[str, Any] = {}
    for key, raw in (overrides or {}).items():
        if key not in kinds:
            raise RisjamError(f"unknown planner setting {key!r}{did_you_mean(key, kinds)}; known: {', '.join(kinds)}")
        kind = kinds[key]
        try:
            if kind is tuple:
                items = raw if isinstance(raw, (list, tuple)) else [s.strip() for s in str(raw).split(",")]
                value: Any = tuple(str(s).strip() for s in items if str(s).strip())
            elif kind is bool:
                low = str(raw).strip().lower()
                if low not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(raw)
                value = low in ("true", "1", "yes")
            elif kind is str:
                value = str(raw).strip()
            elif kind is int:
                if float(raw) != int(float(raw)):
                    raise ValueError(raw)
                value = int(float(raw))
            else:
                value = float(raw)
        except (TypeError, ValueError):
            raise RisjamError(f"planner setting {key!r}: expected {kind.__name__}, got {raw!r}") from None
        values[key] = value
    if values.get("objective") == "return" and "starts" not in values and LEARNED_START not in base.starts:
        values["starts"] = (*base.starts, LEARNED_START)
    cfg = PlannerConfig(**{**asdict(base), **values})
    if cfg.objective not in OBJECTIVES:
        raise RisjamError(f"planner setting 'objective': choose {' or '.join(OBJECTIVES)} (got {cfg.objective!r})")
    if cfg.reward not in REWARDS:
        raise RisjamError(f"planner setting 'reward': choose {' or '.join(REWARDS)} (got {cfg.reward!r})")
    if not 0.0 < cfg.gamma <= 1.0:
        raise RisjamError(f"planner setting 'gamma' must lie in (0, 1] (got {cfg.gamma})")
    if LEARNED_START in cfg.starts and not cfg.learned_from:
        raise RisjamError("planner setting 'learned_from': the start 'learned' needs a results directory")
    bad = [s for s in cfg.starts if s not in (*STARTS, LEARNED_START)]
    if bad or not cfg.starts:
        raise RisjamError(f"planner setting 'starts': choose from {', '.join((*STARTS, LEARNED_START))} "
                          f"(got {list(cfg.starts)})")
    if cfg.method not in ("lbfgs", "newton"):
        raise RisjamError(f"planner setting 'method': choose lbfgs or newton (got {cfg.method!r})")
    if cfg.draws < 1 or cfg.max_iter < 1 or cfg.rounds < 1:
        raise RisjamError("planner settings 'draws', 'max_iter', 'rounds' must be >= 1")
    for key in ("mu0", "feas_tol", "rtol", "gtol", "objective_scale"):
        if not getattr(cfg, key) > 0:
            raise RisjamError(f"planner setting {key!r} must be > 0")
    for key in ("margin_speed", "margin_pitch", "margin_floor_m", "margin_goal_m", "goal_slack_m", "standoff_m",
                "ris_standoff_m", "null_smoothing"):
        if not getattr(cfg, key) >= 0:
            raise RisjamError(f"planner setting {key!r} must be >= 0")
    return cfg


# ---------------------------------------------------------------------------------------------------------------------
# Fading draws and replay (through the one simulator)
# ---------------------------------------------------------------------------------------------------------------------


def planning_keys(cfg: PlannerConfig) -> list[tuple[int, int]]:
    """The planner's episode keys (seed, e), e = 1..K: training-style, disjoint from the test keys (TEST_STREAM, e)."""
    return [(int(cfg.seed), e) for e in range(1, cfg.draws + 1)]


def planning_draws(sc: Scenario, keys: Sequence[tuple[int, int]]) -> dict[str, np.ndarray]:
    """The CSCG draws of slots 1..T_w of episodes ``keys``, exactly as BatchSim consumes them: link -> (K, T_w, width).

    Taken from a BatchSim (reset, then one draw per slot) so that there is one definition of the random streams.
    """
    from risjam.sim.batch import BatchSim

    sim = BatchSim(sc)
    sim.reset(list(keys))
    slots = [sim._draw() for _ in range(sc.n_steps)]  # noqa: SLF001 - the simulator's own per-slot draw order
    return {k: np.stack([s[k] for s in slots], axis=1) for k in slots[0]}


def fly(sc: Scenario, accelerations: np.ndarray, keys: Sequence, phase_solver: Callable | None = None) -> dict:
    """Fly the open-loop schedule ``accelerations`` (T_w, 3) through BatchSim for episodes ``keys``.

    Returns position, velocity, acceleration (applied) (B, T_w, 3) and rate (B, T_w).  ``phase_solver``: e.g.
    ``registry.phase_solver_for("baseline3", sc)``; None -> θ = 0.
    """
    from risjam.sim.batch import BatchSim

    sim = BatchSim(sc, phase_solver=phase_solver)
    sim.reset(list(keys))
    b, n = len(keys), sc.n_steps
    out = {k: np.zeros((b, n, 3)) for k in ("position", "velocity", "acceleration")}
    out["rate"] = np.zeros((b, n))
    extra = sim.action_dim - 3
    for t in range(n):
        act = np.concatenate([np.zeros((b, extra)), np.broadcast_to(accelerations[t] / sc.a_max, (b, 3))], axis=1)
        res = sim.step(act)
        out["position"][:, t], out["velocity"][:, t] = res.position, res.velocity
        out["acceleration"][:, t], out["rate"][:, t] = res.acceleration, res.rate
    return out


def replay_mobility(sc: Scenario, requested: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fly requests (T_w, 3) from (q_0, V_0) through ``mobility.step``: positions, velocities, applied (T_w, 3)."""
    q, v = sc.q_start[None, :].copy(), sc.v_start[None, :].copy()
    qs, vs, acc = (np.zeros_like(requested) for _ in range(3))
    for t in range(requested.shape[0]):
        q, v, a = mobility.step(q, v, requested[t][None, :], sc)
        qs[t], vs[t], acc[t] = q[0], v[0], a[0]
    return qs, vs, acc


# ---------------------------------------------------------------------------------------------------------------------
# Starts: a saturated velocity-tracking guidance flown through mobility.step (feasible by construction)
# ---------------------------------------------------------------------------------------------------------------------


def guided_flight(sc: Scenario, waypoint: np.ndarray, leave: np.ndarray, v_arrive: float | None = None,
                  tau_s: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Fly to ``waypoint`` and orbit it, then from slot ``leave[c]`` on to q_F; batched over candidates c.

    Desired velocity: towards the target at speed min(V_max - 1, sqrt(v_a² + 1.6 A_max d)) (braking at 0.8 A_max to
    arrive at v_a = V_min + 0.3), pitch limited to ϑ - 2°; within 2 r_o of the waypoint, a horizontal orbit of radius
    r_o = 1.3 v_a²/A_max at speed v_a (tangent plus a radial correction).  Acceleration (V_des - V)/τ, clipped to
    A_max, without a braking component once near V_min (``mobility.step`` would zero a turn that
    also brakes at V_min), flown through ``mobility.step``.  Returns the applied accelerations (C, T_w, 3) and the
    final distances to q_F (C,).
    """
    leave = np.asarray(leave, dtype=np.int64)
    c, n = leave.size, sc.n_steps
    v_arrive = sc.v_min + 0.3 if v_arrive is None else v_arrive
    r_orbit = 1.3 * v_arrive**2 / sc.a_max
    q = np.broadcast_to(sc.q_start, (c, 3)).copy()
    v = np.broadcast_to(sc.v_start, (c, 3)).copy()
    acc = np.zeros((c, n, 3))
    sin_p = math.sin(sc.pitch_max_rad - math.radians(2.0))
    for t in range(n):
        loiter = t < leave
        target = np.where(loiter[:, None], waypoint, sc.q_goal)
        e = target - q
        d = np.linalg.norm(e, axis=1)
        u = e / np.maximum(d, 1e-9)[:, None]
        speed = np.minimum(sc.v_max - 1.0, np.sqrt(v_arrive**2 + 1.6 * sc.a_max * d))
        orbit = loiter & (d < 2 * r_orbit)
        if orbit.any():
            tang = np.stack([-u[orbit, 1], u[orbit, 0], np.zeros(orbit.sum())], axis=1)
            tang /= np.maximum(np.linalg.norm(tang, axis=1), 1e-9)[:, None]
            w = tang + np.clip((d[orbit] - r_orbit) / r_orbit, -1.0, 1.0)[:, None] * u[orbit]
            u[orbit] = w / np.linalg.norm(w, axis=1)[:, None]
            speed[orbit] = v_arrive
        steep = np.abs(u[:, 2]) > sin_p
        if steep.any():
            h = np.linalg.norm(u[steep, :2], axis=1)
            xy = np.where(h[:, None] > 1e-9, u[steep, :2] / np.maximum(h, 1e-9)[:, None], [1.0, 0.0])
            u[steep] = np.concatenate([xy * math.sqrt(1 - sin_p**2), np.sign(u[steep, 2:3]) * sin_p], axis=1)
        a = np.clip((speed[:, None] * u - v) / tau_s, -sc.a_max, sc.a_max)
        slow = np.linalg.norm(v + a * sc.delta, axis=1) < sc.v_min + 0.05  # keep turning, not braking, near V_min
        if slow.any():
            vh = v[slow] / np.linalg.norm(v[slow], axis=1)[:, None]
            a[slow] -= np.minimum(np.sum(a[slow] * vh, axis=1), 0.0)[:, None] * vh
            a[slow] = np.clip(a[slow], -sc.a_max, sc.a_max)
        q, v, acc[:, t] = mobility.step(q, v, a, sc)
    return acc, np.linalg.norm(q - sc.q_goal, axis=1)


def start_schedule(sc: Scenario, name: str, goal_radius: float) -> tuple[np.ndarray, float]:
    """The start ``name``: accelerations (T_w, 3) and its final distance; via-* leave at the latest slot that reaches
    within ``goal_radius`` (or, if none does, the one that ends closest)."""
    n = sc.n_steps
    if name == "straight":
        acc, dist = guided_flight(sc, sc.q_goal, np.array([n]))
        return acc[0], float(dist[0])
    waypoint = sc.q_bs + [0.0, 0.0, 2.0] if name == "via-bs" else sc.q_ris + [0.0, 0.0, 1.0]
    waypoint = np.maximum(waypoint, [-np.inf, -np.inf, sc.z_min_m + 2.0])
    leave = np.unique(np.linspace(0, n, 61).round().astype(np.int64))
    acc, dist = guided_flight(sc, waypoint, leave)
    ok = np.flatnonzero(dist <= goal_radius)
    i = int(ok[-1]) if ok.size else int(np.argmin(dist))
    return acc[i], float(dist[i])


# ---------------------------------------------------------------------------------------------------------------------
# Planning one mission
# ---------------------------------------------------------------------------------------------------------------------


@dataclass
class Plan:
    """The planned flight of one mission (one test scenario), as cached in ``plans/T<T>.npz``."""

    accelerations: np.ndarray  # (T_w, 3) applied schedule, m/s²
    positions: np.ndarray  # (T_w, 3) q_1..q_{T_w} of the replay through mobility.step
    start: str  # the winning start
    objective: float  # surrogate mean rate of the plan on the K draws, bit/s/Hz
    objective_dinkelbach: float  # mean rate flown through BatchSim on the K draws with Dinkelbach phases (no RIS:
    #                              the simulator's rate, equal to ``objective``); NaN if not evaluated
    final_distance: float  # ||q_{T_w} - q_F|| on replay, m
    goal_radius: float  # the destination bound used (goal_radius_m - margin, or d_min + slack)
    reachable: bool  # q_F within goal_radius_m is reachable in T
    scaled_slots: int  # slots where mobility.step changed the optimised request (0 when the margins held)
    seconds: float  # wall time of planning (excluding the Dinkelbach scoring)
    seconds_dinkelbach: float
    starts: dict[str, dict[str, Any]]  # per start: objective, violation, seconds, converged, iterations
    history: dict[str, np.ndarray]  # per start: (iterations, 3) rows (iteration, objective, violation)
    scenario: dict[str, Any]
    planner: dict[str, Any]

    def to_bytes(self) -> bytes:
        """The plan as compressed ``.npz`` bytes (accelerations, positions, history arrays and a JSON ``meta``;
        compressed since the committed plans count against the results/ size budget: -37 %; a plan written
        uncompressed by an earlier version reads the same)."""
        import io

        meta = {k: getattr(self, k) for k in ("start", "objective", "objective_dinkelbach", "final_distance",
                                               "goal_radius", "reachable", "scaled_slots", "seconds",
                                               "seconds_dinkelbach", "starts", "scenario", "planner")}
        buf = io.BytesIO()
        np.savez_compressed(buf, accelerations=self.accelerations, positions=self.positions,
                 meta=np.array(json.dumps(meta, default=float)),
                 **{f"history_{k}": v for k, v in self.history.items()})
        return buf.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes, what: str = "plan") -> "Plan":
        """The plan of :meth:`to_bytes`; unreadable data is a RisjamError naming ``what``."""
        import io

        try:
            with np.load(io.BytesIO(data)) as z:
                meta = json.loads(str(z["meta"]))
                meta["scenario"] = _upgraded_record(meta["scenario"])
                hist = {k[len("history_"):]: z[k] for k in z.files if k.startswith("history_")}
                return cls(accelerations=z["accelerations"], positions=z["positions"], history=hist, **meta)
        except (OSError, KeyError, ValueError, TypeError, EOFError) as exc:
            raise RisjamError(f"corrupt plan file {what}: {exc}") from None


def _upgraded_record(record: dict[str, Any]) -> dict[str, Any]:
    """A plan's recorded scenario with the keys it predates at their ``scenario.LEGACY_VALUES`` (the model it was
    made on), so that a plan made before a key existed still matches a scenario with that key at its legacy value."""
    from risjam.scenario import LEGACY_VALUES

    return {**{k: v for k, v in LEGACY_VALUES.items() if k not in record}, **record}


def plan(sc: Scenario, cfg: PlannerConfig | None = None, log: Callable[[str], None] | None = None,
         learned: tuple[np.ndarray, Mapping[str, Any]] | None = None) -> Plan:
    """Plan the mission of scenario ``sc`` (its T_w slots of δ): the best of the starts, scored (module docstring).

    ``learned``: the start ``learned`` (when in ``cfg.starts``): its requested accelerations (T_w, 3) and what it is
    (recorded in the plan's ``starts``), e.g. from ``untrained.learned_start``.  With ``cfg.objective = "return"``
    the plan maximises the learners' objective (:meth:`Model.mission_return`) without (1b), and ``objective`` /
    ``objective_dinkelbach`` are returns instead of mean rates."""
    cfg = cfg or PlannerConfig()
    say = log or (lambda s: None)
    t0 = time.perf_counter()
    keys = planning_keys(cfg)
    model = Model(sc, planning_draws(sc, keys), cfg)
    radius = sc.goal_radius_m - cfg.margin_goal_m
    by_return = cfg.objective == "return"
    if LEARNED_START in cfg.starts and learned is None:
        raise RisjamError("planner start 'learned' needs the committed learned flight (untrained.learned_start)")
    starts = {name: start_schedule(sc, name, radius) for name in cfg.starts if name != LEARNED_START}
    if LEARNED_START in cfg.starts:
        a_l = np.clip(np.asarray(learned[0], dtype=np.float64), -sc.a_max, sc.a_max)
        if a_l.shape != (sc.n_steps, 3):
            raise RisjamError(f"learned start: {a_l.shape} accelerations, expected {(sc.n_steps, 3)}")
        q_l, _, a_l = replay_mobility(sc, a_l)
        starts[LEARNED_START] = (a_l, float(np.linalg.norm(q_l[-1] - sc.q_goal)))
    reachable = any(d <= radius for _, d in starts.values())
    if by_return:  # no (1b): the learners have none
        radius = None
    elif not reachable:  # phase 1: the closest reachable final distance under the other constraints
        a_s, _ = start_schedule(sc, "straight", radius)
        p1 = solve(model, a_s, None, cfg, "phase-1", objective="distance")
        d_min = -p1.objective
        reachable = d_min <= radius
        if not reachable:
            radius = d_min + cfg.goal_slack_m
        starts["straight"] = (p1.requested, d_min)
        say(f"T={sc.horizon_s:g}s: phase 1 closest final distance {d_min:.2f} m ({p1.seconds:.1f} s)")
    solves = []
    what = "return" if by_return else "mean rate"
    for name, (a0, _) in starts.items():
        s = solve(model, a0, radius, cfg, name, objective=cfg.objective)
        say(f"T={sc.horizon_s:g}s start {name}: surrogate {what} {s.history[0][1]:.3f} -> {s.objective:.3f}"
            f"{'' if by_return else ' bit/s/Hz'}, violation {s.violation:.1e}, {len(s.history) - 1} it, "
            f"{s.seconds:.1f} s")
        solves.append(s)
    feasible = [s for s in solves if s.violation <= cfg.feas_tol] or solves
    best = max(feasible, key=lambda s: s.objective)
    q, _, applied = replay_mobility(sc, best.requested)
    scaled = int(np.sum(np.any(np.abs(applied - best.requested) > 1e-12, axis=1)))
    seconds = time.perf_counter() - t0
    obj_dk, sec_dk = float("nan"), 0.0
    if cfg.evaluate_dinkelbach:  # the plan flown through BatchSim on the K draws: Dinkelbach's phases, or no RIS
        from risjam.systems.dinkelbach import dinkelbach_solver  # Baseline 3 flies Dinkelbach's phases (registry)

        t1 = time.perf_counter()
        flown = fly(sc, applied, keys, dinkelbach_solver(sc) if sc.ris else None)
        obj_dk = float((discounted_return(flown["rate"], flown["position"], sc, cfg.gamma,
                                          options=cfg.reward_options(sc.zeta)) if by_return
                        else flown["rate"]).mean())
        sec_dk = time.perf_counter() - t1
    final = float(np.linalg.norm(q[-1] - sc.q_goal))
    info = {s.name: {"objective": s.objective, "violation": s.violation, "seconds": s.seconds,
                     "converged": s.converged, "iterations": len(s.history) - 1} for s in solves}
    if LEARNED_START in info:
        info[LEARNED_START].update({"start_objective": float(history_start(solves, LEARNED_START)),
                                    **{k: v for k, v in dict(learned[1]).items()}})
    return Plan(
        accelerations=applied, positions=q, start=best.name, objective=best.objective, objective_dinkelbach=obj_dk,
        final_distance=final, goal_radius=float("inf") if radius is None else float(radius),
        reachable=bool(reachable), scaled_slots=scaled, seconds=seconds, seconds_dinkelbach=sec_dk, starts=info,
        history={s.name: np.array(s.history, dtype=np.float64) for s in solves},
        scenario=sc.to_dict(), planner=cfg.to_dict(),
    )


def history_start(solves: Sequence[Any], name: str) -> float:
    """The surrogate objective of start ``name`` before its optimisation (its history's first row)."""
    return next(s.history[0][1] for s in solves if s.name == name)


def accelerations_from_positions(sc: Scenario, positions: np.ndarray) -> np.ndarray:
    """The accelerations (T_w, 3) of a flight from q_0, V_0 through positions q_1..q_{T_w} (T_w, 3), inverting
    (1a), (1c) slot by slot: A_t = 2 (q_t - q_{t-1} - δ V_{t-1}) / δ², V_t = V_{t-1} + δ A_t.  Exact for the
    positions of a flight of the mobility model; a position error ε gives A errors ~ ε/δ² (CSV positions to 1e-7 m:
    < 1e-4 m/s²)."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != (sc.n_steps, 3):
        raise RisjamError(f"flight of {positions.shape} positions, expected {(sc.n_steps, 3)}")
    d = sc.delta
    q, v = sc.q_start.astype(np.float64), sc.v_start.astype(np.float64)
    acc = np.zeros_like(positions)
    for t in range(len(positions)):
        acc[t] = 2.0 * (positions[t] - q - d * v) / d**2
        v = v + d * acc[t]
        q = positions[t]
    return acc


# ---------------------------------------------------------------------------------------------------------------------
# The flight policy of the test protocol (the plan cache and run directory: risjam.systems.untrained)
# ---------------------------------------------------------------------------------------------------------------------


class PlannedPolicy:
    """Open-loop flight policy: slot t's planned acceleration / A_max, the same for every episode of the batch."""

    seeds = (0,)

    def __init__(self, accelerations: np.ndarray, a_max: float):
        self._actions = np.clip(np.asarray(accelerations, dtype=np.float64) / a_max, -1.0, 1.0).astype(np.float32)
        self.t = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        """obs (1, B, obs_dim) -> (1, B, 3) float32; advances the schedule by one slot per call."""
        obs = np.asarray(obs)
        if obs.ndim != 3 or obs.shape[0] != 1:
            raise ValueError(f"obs shape {obs.shape}, expected (1, B, obs_dim)")
        if self.t >= len(self._actions):
            raise RuntimeError("the planned schedule is over (one policy per test rollout)")
        a = self._actions[self.t]
        self.t += 1
        return np.broadcast_to(a, (1, obs.shape[1], 3)).copy()


def planning_scenario(sc: Scenario) -> Scenario:
    """The scenario a plan is made for: ``sc`` with the test-time hardware and jammer-motion keys at their static,
    continuous values (the planner plans for the jammer at q_jammer and with its continuous surrogate), so that a
    plan serves every phase resolution and jammer motion of the same mission."""
    return sc.replace(phase_bits=0, jammer_motion="static")
