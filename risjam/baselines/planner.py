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
solver, ``systems.phase_solver_for("baseline3")``).  Inside the optimisation loop the per-slot optimal SINR is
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
Lagrangian like the others; 0, the default, keeps the 1 m every committed plan was made with).
:data:`FAR_FIELD_STANDOFF_M` = 10 m (``--hp ris_standoff_m=10``) covers the deep-null zone next to the RIS, where
Dinkelbach cancels the jammer by 85-110 dB (about 3 m for N = 20, 5-6 m for N = 40), and N = 20's far-field distance
2D²/λ = 20.5 λ = 8.2 m at ≈ 755 MHz (the carrier at which ρ = -30 dB at 1 m is the free-space loss): at T = 30 s the
unbounded plan passes 1.4 m from q_R and earns 80-83 % of its rate within 10 m of it.

Physical-model bounds.  The surrogate uses the scenario's R-U distance bound (``channels.ris_uav_distance``:
d_RU -> max(d_RU, ``ris_min_distance_m``)) and its SINR formula with the EVM distortion noise
(``channels.sinr_from_powers``: γ̄ = S̄ / (J̄ + σ² + 2κ²(S̄ + J̄)), still an upper bound, being increasing in S̄ and
decreasing in J̄), so it plans on the model the simulator evaluates.

Surrogate smoothing.  The bound jumps from jammer-limited to noise-limited where the reflected jammer amplitude
reaches |h_JU| (a relative width ~1e-5: a cliff for any local optimiser).  The loop therefore uses
max(|h_JU| - Σ|h_RU,n h_JR,n|, 0) smoothed by a softplus of width ``null_smoothing`` x |h_JU| (0.02); this only lowers
the surrogate.

Destination.  (1b) is a hard constraint (penalised, then checked on replay) when some start or a phase-1 solve
(minimise ||q_T - q_F|| under the other constraints) reaches it; for a T too short to reach q_F (T = 5, 10 s here)
the plan keeps ||q_T - q_F|| <= d_min + ``goal_slack_m`` instead and records ``reachable = False``.

Replay.  The plan stored is the acceleration schedule *applied* by ``mobility.step`` when the optimised requests are
flown from q_0 (identical to the requests whenever the margins held, which ``scaled_slots`` counts); so the replay
through BatchSim reproduces the planned positions (float32 actions: < 1e-5 m) and satisfies (1a)-(1f) and the floor
by the mobility model's guarantee.

Moving jammer.  With ``jammer_motion`` other than "static" the planner plans for the jammer at its nominal position
q_jammer (it knows the model's statistics, not the track); the phases still see the slot's true channels.

Plans for the test protocol.  A plan is made for :func:`planning_scenario` of the test scenario (phase resolution
and jammer motion at their static, continuous values), so one plan per mission duration serves every test-time
variant.  The plan cache and the run directory (``risjam baseline planner``, ``reproduce-all``'s ``baseline3-N20``)
are written by ``risjam.experiments.systems_run``; this module holds no files (:meth:`Plan.to_bytes`).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from risjam.errors import RisjamError, did_you_mean
from risjam.scenario import Scenario
from risjam.sim import channels as ch
from risjam.sim import mobility

ALGO = "baseline3"
STARTS = ("straight", "via-bs", "via-ris")
#: a RIS stand-off (``ris_standoff_m``) that keeps the plan out of the deep-null and near-field zone (module docstring)
FAR_FIELD_STANDOFF_M = 10.0
#: settings added after plans were first recorded, with the value those plans were made with: recorded (to_dict)
#: only when set otherwise, so every earlier plan cache and config.json still matches its settings
_LATER_SETTINGS = {"ris_standoff_m": 0.0}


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
    ris_standoff_m: float = 0.0  # keep ||q_t - q_R|| >= max(standoff_m, this) at every slot (FAR_FIELD_STANDOFF_M)
    evaluate_dinkelbach: bool = True  # score the chosen plan with Dinkelbach phases on the K planning draws

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["starts"] = list(self.starts)
        for key, legacy in _LATER_SETTINGS.items():
            if d[key] == legacy:
                del d[key]
        return d

    @property
    def ris_distance_m(self) -> float:
        """The stand-off from q_R the plan keeps: max(standoff_m, ris_standoff_m) (0: none)."""
        return max(self.standoff_m, self.ris_standoff_m)


def planner_config(overrides: Mapping[str, Any] | None = None, base: PlannerConfig | None = None) -> PlannerConfig:
    """A validated PlannerConfig from ``key=value`` overrides (strings parsed to the field's type)."""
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
    cfg = PlannerConfig(**{**asdict(base), **values})
    bad = [s for s in cfg.starts if s not in STARTS]
    if bad or not cfg.starts:
        raise RisjamError(f"planner setting 'starts': choose from {', '.join(STARTS)} (got {list(cfg.starts)})")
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
    ``systems.phase_solver_for("baseline3", sc)``; None -> θ = 0.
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
# The differentiable model (torch, float64): dynamics, surrogate rate, constraints
# ---------------------------------------------------------------------------------------------------------------------


class Model:
    """Dynamics (1a), (1c), the surrogate rate and the constraint functions of one mission, in torch float64.

    Differentiable mirrors of the numpy physics, checked against it in tests/test_planner.py: :meth:`trajectory` =
    (1a), (1c) as prefix sums; :meth:`direct_gains` = |``channels.direct_links``|²; :meth:`floor_need` =
    ``mobility.descent_margin`` (made continuous).  Σ|h_BR|, Σ|h_JR| come from ``channels.ris_incident_links`` itself.
    """

    def __init__(self, sc: Scenario, draws: Mapping[str, np.ndarray], cfg: PlannerConfig):
        import torch

        self.torch, self.sc, self.cfg = torch, sc, cfg
        t64 = dict(dtype=torch.float64)
        self.q0 = torch.tensor(sc.q_start, **t64)
        self.v0 = torch.tensor(sc.v_start, **t64)
        self.w_bu = (torch.tensor(draws["bu"][..., 0].real, **t64), torch.tensor(draws["bu"][..., 0].imag, **t64))
        self.w_ju = (torch.tensor(draws["ju"][..., 0].real, **t64), torch.tensor(draws["ju"][..., 0].imag, **t64))
        k, t = draws["bu"].shape[:2]
        if sc.ris:  # Σ_n |h_BR,n|, Σ_n |h_JR,n| (K, T_w): position-free, from the simulator's own link function
            h_br, h_jr = ch.ris_incident_links(sc, draws["br"], draws["jr"])
            self.sum_br = torch.tensor(np.abs(h_br).sum(-1) * math.sqrt(sc.rho), **t64)
            self.sum_jr = torch.tensor(np.abs(h_jr).sum(-1) * math.sqrt(sc.rho), **t64)
        else:
            self.sum_br = self.sum_jr = torch.zeros((k, t), **t64)
        self.snr_bs, self.snr_jam = sc.p_bs_w / sc.noise_w, sc.p_jam_w / sc.noise_w

    # --- (1a), (1c) ---
    def trajectory(self, a):
        """a (T_w, 3) -> q_1..q_{T_w}, V_1..V_{T_w} (T_w, 3) each."""
        torch, d = self.torch, self.sc.delta
        v = self.v0 + d * torch.cumsum(a, 0)
        v_prev = torch.cat([self.v0[None, :], v[:-1]], 0)
        q = self.q0 + torch.cumsum(v_prev * d + 0.5 * d * d * a, 0)
        return q, v

    # --- channels ---
    def _beta(self, q, origin):
        torch, sc = self.torch, self.sc
        rel = q - torch.tensor(origin, dtype=torch.float64)
        dist = torch.linalg.norm(rel, dim=-1)
        sin_el = torch.clamp(rel[:, 2] / dist, -1.0 + 1e-12, 1.0 - 1e-12)
        return sc.xi1 * torch.exp(sc.xi2 * torch.asin(sin_el)), dist

    def direct_gains(self, q):
        """|h_BU|², |h_JU|² (K, T_w) at positions q (T_w, 3): Rician with LoS g = 1 (``channels.direct_links``)."""
        torch, sc = self.torch, self.sc
        beta_t, d_bu = self._beta(q, sc.q_bs)
        beta_ju, d_ju = self._beta(q, sc.q_jammer)
        if sc.ju_rician == "bs":
            beta_ju = beta_t

        def gain(beta, dist, w):
            los, nlos = torch.sqrt(beta / (1 + beta)), torch.sqrt(1 / (1 + beta))
            return sc.rho * dist ** (-sc.kappa1) * ((los + nlos * w[0]) ** 2 + (nlos * w[1]) ** 2)

        return gain(beta_t, d_bu, self.w_bu), gain(beta_ju, d_ju, self.w_ju)

    def rates(self, q):
        """Surrogate rate log2(1 + γ̄) (K, T_w) at positions q (module docstring)."""
        torch, sc = self.torch, self.sc
        g_bu, g_ju = self.direct_gains(q)
        d_ru = ch.ris_uav_distance(torch.linalg.norm(q - torch.tensor(sc.q_ris, dtype=torch.float64), dim=-1), sc)
        inv_d_ru = 1.0 / d_ru
        sig = torch.sqrt(g_bu) + self.sum_br * inv_d_ru
        amp_ju = torch.sqrt(g_ju)
        resid = amp_ju - self.sum_jr * inv_d_ru
        if self.cfg.null_smoothing > 0:
            width = self.cfg.null_smoothing * amp_ju
            jam = width * torch.nn.functional.softplus(resid / width)
        else:
            jam = torch.relu(resid)
        gamma = ch.sinr_from_powers(self.snr_bs * sig**2, self.snr_jam * jam**2, 1.0, sc.evm)
        return torch.log2(1.0 + gamma)

    # --- constraints ---
    def floor_need(self, v):
        """``mobility.descent_margin`` in torch, made continuous: its slot constant A_max δ²/2 also when not descending
        (so the penalty has no jump at V_z = 0; conservative by A_max δ²/2 <= 1 cm); (T_w, 3) -> (T_w,)."""
        torch, sc = self.torch, self.sc
        speed = torch.linalg.norm(v, dim=-1)
        horiz = torch.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2)
        turn = torch.where(v[:, 2] < 0, speed * (speed - horiz) / sc.a_max, torch.zeros_like(speed))
        return turn + 0.5 * sc.a_max * sc.delta**2

    def constraints(self, q, v, goal_radius: float | None):
        """g (M,) <= 0 for (1e), (1f), the floor, the stand-offs and (1b), tightened by the margins; goal_radius
        None: no (1b).  The RIS's stand-off is ``cfg.ris_distance_m`` (module docstring, "Stand-off")."""
        torch, sc, c = self.torch, self.sc, self.cfg
        speed = torch.linalg.norm(v, dim=-1)
        parts = [
            (sc.v_min + c.margin_speed) - speed,
            speed - (sc.v_max - c.margin_speed),
            torch.abs(v[:, 2]) - (math.sin(sc.pitch_max_rad) - c.margin_pitch) * speed,
            self.floor_need(v) + c.margin_floor_m - (q[:, 2] - sc.z_min_m),
        ]
        for node, keep in ((sc.q_bs, c.standoff_m), (sc.q_jammer, c.standoff_m), (sc.q_ris, c.ris_distance_m)):
            if keep > 0:
                parts.append(keep - torch.linalg.norm(q - torch.tensor(node, dtype=torch.float64), dim=-1))
        if goal_radius is not None:
            goal = torch.tensor(sc.q_goal, dtype=torch.float64)
            parts.append((torch.linalg.norm(q[-1] - goal) - goal_radius).reshape(1))
        return torch.cat(parts)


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
# Augmented-Lagrangian solve
# ---------------------------------------------------------------------------------------------------------------------


@dataclass
class Solve:
    """One optimised start: schedule, surrogate mean rate, max violation and the per-iteration history."""

    name: str
    requested: np.ndarray  # (T_w, 3)
    objective: float  # surrogate mean rate over (K, T_w), bit/s/Hz (or -distance for phase 1)
    violation: float  # max tightened-constraint violation
    history: list[tuple[int, float, float]] = field(default_factory=list)  # (iteration, objective, violation)
    seconds: float = 0.0
    converged: bool = False


def _sensitivities(n: int, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """dq_k/da_r = δ²(k - r + 1/2) and dV_k/da_r = δ for r <= k (0 above): the affine map (1a), (1c), (n, n) each."""
    k, r = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    lower = r <= k
    return np.where(lower, delta**2 * (k - r + 0.5), 0.0), np.where(lower, delta, 0.0)


class _HessianMap:
    """Jᵀ blockdiag(B_t) J for the affine map a -> (q, V) of (1a), (1c), in O(T²) per block pair.

    With m = max(s, r) and reverse cumulative sums R_p[m] = Σ_{t>=m} b_t (t + 1/2)^p of one block entry b_t:
    (L_Vᵀ b L_V)[s, r] = δ² R_0[m],  (L_Vᵀ b L_q)[s, r] = δ³ (R_1[m] - r R_0[m]),
    (L_qᵀ b L_q)[s, r] = δ⁴ (R_2[m] - (s + r) R_1[m] + s r R_0[m])  (``_sensitivities`` gives L_q, L_V).
    """

    def __init__(self, n: int, delta: float):
        import torch

        self.torch, self.n, self.delta = torch, n, delta
        idx = torch.arange(n, dtype=torch.float64)
        self.s, self.r = idx[:, None], idx[None, :]
        self.ge = self.s >= self.r
        self.tp = idx + 0.5

    def __call__(self, blocks):
        """blocks (T, 6, 6) of ∇²_y φ_t, y = (q, V) -> Hessian (3T, 3T) in the (slot, axis) order of a.reshape(-1)."""
        torch, n, d = self.torch, self.n, self.delta
        rev = lambda x: torch.flip(torch.cumsum(torch.flip(x, [0]), 0), [0])  # noqa: E731
        r0 = rev(blocks)
        r1 = rev(blocks * self.tp[:, None, None])
        r2 = rev(blocks * (self.tp**2)[:, None, None])
        s, r, ge = self.s, self.r, self.ge
        at_max = lambda x: torch.where(ge, x[:, None], x[None, :])  # noqa: E731  x (T,) -> x[max(s, r)] (T, T)
        hess = torch.empty((n, 3, n, 3), dtype=torch.float64)
        for i in range(3):
            for k in range(i, 3):
                a0, a1, a2 = at_max(r0[:, i, k]), at_max(r1[:, i, k]), at_max(r2[:, i, k])
                h = d**4 * (a2 - (s + r) * a1 + s * r * a0)
                h += d**3 * (at_max(r1[:, i, 3 + k]) - s * at_max(r0[:, i, 3 + k]))  # s on the q side
                h += d**3 * (at_max(r1[:, 3 + i, k]) - r * at_max(r0[:, 3 + i, k]))  # r on the q side
                h += d**2 * at_max(r0[:, 3 + i, 3 + k])
                hess[:, i, :, k] = h
                if k != i:
                    hess[:, k, :, i] = h.T
        return hess.reshape(3 * n, 3 * n)


def solve(model: Model, a0: np.ndarray, goal_radius: float | None, cfg: PlannerConfig, name: str = "",
          objective: str = "rate") -> Solve:
    """Maximise the surrogate mean rate (``objective="rate"``) or -||q_T - q_F|| (``"distance"``, phase 1) from a0.

    Augmented-Lagrangian rounds; each round minimises the merit φ(A) = -J + PHR penalty over the box (1d), with
    L-BFGS-B (``cfg.method = "lbfgs"``, at most ``max_iter`` iterations) or (``"newton"``) a projected Newton method
    with Levenberg-Marquardt damping.  φ is a sum of per-slot terms of y_t = (q_t, V_t) and
    y is affine in A, so the exact Hessian is Jᵀ blockdiag(∇²φ_t) J with the 6 x 6 blocks from six Hessian-vector
    products (autograd) and J the constant sensitivity matrices (:class:`_HessianMap`).  Variables within ε of a
    bound whose gradient points outwards (ε = min(0.01 A_max, projected gradient), Bertsekas) take a diagonal step;
    the others solve (H_FF + λ s I) d = -g_F (s = max |diag H_FF|); the step is projected onto the box and accepted
    if the actual decrease exceeds 1e-4 of the predicted one (λ / 3 above 0.75, λ x 4 below 0.25 or if rejected).
    A Newton round ends when the projected gradient's largest entry is <= ``gtol``, the merit decreased by < 1e-12
    (relative), no step is accepted, or after ``max_iter`` iterations.
    """
    import torch

    sc = model.sc
    n = a0.shape[0]
    mu = cfg.mu0
    t_start = time.perf_counter()
    out = Solve(name, a0.copy(), -np.inf, np.inf)
    goal = torch.tensor(sc.q_goal, dtype=torch.float64)
    lq, lv = (torch.tensor(m, dtype=torch.float64) for m in _sensitivities(n, sc.delta))
    hessian_map = _HessianMap(n, sc.delta)
    lo, hi = -sc.a_max, sc.a_max
    t64 = torch.float64

    def objective_and_g(q, v):
        j = model.rates(q).mean() if objective == "rate" else -torch.linalg.norm(q[-1] - goal)
        return j, model.constraints(q, v, goal_radius)

    def merit_y(q, v, lam, mu):
        j, g = objective_and_g(q, v)
        return -cfg.objective_scale * j + (torch.relu(lam + mu * g) ** 2 - lam**2).sum() / (2 * mu), j, g

    def evaluate(a, lam, mu, second: bool = False):
        """merit, J, max violation, g (constraints) and, if ``second``, the gradient (n, 3) and Hessian (3n, 3n)."""
        with torch.no_grad():
            q0, v0 = model.trajectory(a)
        if not second:
            with torch.no_grad():
                m, j, g = merit_y(q0, v0, lam, mu)
            return m.item(), j.item(), torch.relu(g).max().item(), g, None, None
        y = torch.cat([q0, v0], 1).requires_grad_(True)  # (n, 6)
        m, j, g = merit_y(y[:, :3], y[:, 3:], lam, mu)
        (gy,) = torch.autograd.grad(m, y, create_graph=True)
        blocks = torch.empty((n, 6, 6), dtype=t64)
        for c in range(6):
            seed = torch.zeros_like(y)
            seed[:, c] = 1.0
            (col,) = torch.autograd.grad(gy, y, seed, retain_graph=c < 5)
            blocks[:, :, c] = col
        gy = gy.detach()
        blocks = 0.5 * (blocks + blocks.transpose(1, 2))
        grad = torch.stack([lq.T @ gy[:, i] + lv.T @ gy[:, 3 + i] for i in range(3)], 1)  # (n, 3)
        hess = hessian_map(blocks)
        return m.item(), j.item(), torch.relu(g).max().item(), g.detach(), grad, hess

    x = torch.clamp(torch.tensor(a0, dtype=t64), lo, hi)
    with torch.no_grad():
        j0, g0 = objective_and_g(*model.trajectory(x))
    lam = torch.zeros_like(g0)
    viol_prev, j_prev = torch.relu(g0).max().item(), j0.item()
    out.history.append((0, j_prev, viol_prev))
    damping = 1e-3
    done = False

    def newton_round(x, lam, mu):
        nonlocal damping
        m_val, jv, viol, g, grad, hess = evaluate(x, lam, mu, second=True)
        for _it in range(cfg.max_iter):
            flat_x, flat_g = x.reshape(-1), grad.reshape(-1)
            pg = torch.clamp(flat_x - flat_g, lo, hi) - flat_x
            pg_max = pg.abs().max().item()
            if pg_max <= cfg.gtol:
                break
            eps = min(0.01 * sc.a_max, pg_max)  # ε-active bounds (Bertsekas' projected Newton)
            at_lo, at_hi = (flat_x <= lo + eps) & (flat_g > 0), (flat_x >= hi - eps) & (flat_g < 0)
            free = torch.nonzero(~(at_lo | at_hi)).squeeze(1)
            h_ff, g_f = hess[free][:, free], flat_g[free]
            scale = max(1e-12, h_ff.diagonal().abs().max().item())
            eye = torch.eye(free.numel(), dtype=t64)
            accepted = False
            for _try in range(30):
                chol, info = torch.linalg.cholesky_ex(h_ff + damping * scale * eye)
                if info.item() != 0:
                    damping *= 4.0
                    continue
                d = -flat_g / (hess.diagonal().abs() + damping * scale)  # ε-active: a diagonal step, projected
                d[free] = -torch.cholesky_solve(g_f[:, None], chol)[:, 0]
                step = torch.clamp(flat_x + d, lo, hi) - flat_x
                pred = -(flat_g @ step + 0.5 * step @ (hess @ step)).item()
                x_new = (flat_x + step).reshape(n, 3)
                m_new, _, _, _, _, _ = evaluate(x_new, lam, mu)
                ratio = (m_val - m_new) / pred if pred > 0 else -1.0
                if ratio > 1e-4:
                    damping = damping / 3.0 if ratio > 0.75 else damping * 4.0 if ratio < 0.25 else damping
                    damping = max(damping, 1e-12)
                    accepted = True
                    break
                damping *= 4.0
            if not accepted:
                break
            rel = (m_val - m_new) / max(1.0, abs(m_val))
            x = x_new
            m_val, jv, viol, g, grad, hess = evaluate(x, lam, mu, second=True)
            out.history.append((len(out.history), jv, viol))
            if rel < 1e-12:
                break
        return x, jv, viol, g

    def lbfgs_round(x, lam, mu):
        """One L-BFGS-B solve of the round's merit (scipy; the box as bounds)."""
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # scipy's own BLAS, loaded below: threads only contend
        from scipy.optimize import minimize

        def fun(flat: np.ndarray):
            a = torch.tensor(flat.reshape(n, 3), dtype=t64, requires_grad=True)
            q, v = model.trajectory(a)
            m, j, g = merit_y(q, v, lam, mu)
            m.backward()
            last.update(x=flat.copy(), j=j.item(), v=torch.relu(g).max().item())
            return m.item(), a.grad.numpy().reshape(-1).copy()

        def callback(flat: np.ndarray) -> None:
            if not np.array_equal(flat, last.get("x")):
                fun(flat)
            out.history.append((len(out.history), last["j"], last["v"]))

        last: dict[str, Any] = {}
        res = minimize(fun, x.numpy().reshape(-1), jac=True, method="L-BFGS-B", callback=callback,
                       bounds=[(lo, hi)] * (3 * n),
                       options={"maxiter": cfg.max_iter, "ftol": 1e-13, "gtol": 1e-9, "maxcor": 20, "maxls": 60})
        x = torch.tensor(res.x.reshape(n, 3), dtype=t64)
        _, jv, viol, g, _, _ = evaluate(x, lam, mu)
        return x, jv, viol, g

    for _ in range(cfg.rounds):
        x, jv, viol, g = (lbfgs_round if cfg.method == "lbfgs" else newton_round)(x, lam, mu)
        with torch.no_grad():
            lam = torch.relu(lam + mu * g)
        done = viol <= cfg.feas_tol and abs(jv - j_prev) <= cfg.rtol * max(1.0, abs(jv))
        if viol > 0.25 * viol_prev and viol > cfg.feas_tol:
            mu *= 10.0
        viol_prev, j_prev = viol, jv
        if done:
            break
    out.converged = bool(done)
    out.requested, out.objective, out.violation = x.numpy().copy(), j_prev, viol_prev
    out.seconds = time.perf_counter() - t_start
    return out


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
    objective_dinkelbach: float  # mean rate with Dinkelbach phases on the K draws (NaN if not evaluated)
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
        """The plan as ``.npz`` bytes (accelerations, positions, history arrays and a JSON ``meta``)."""
        import io

        meta = {k: getattr(self, k) for k in ("start", "objective", "objective_dinkelbach", "final_distance",
                                               "goal_radius", "reachable", "scaled_slots", "seconds",
                                               "seconds_dinkelbach", "starts", "scenario", "planner")}
        buf = io.BytesIO()
        np.savez(buf, accelerations=self.accelerations, positions=self.positions,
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


def plan(sc: Scenario, cfg: PlannerConfig | None = None, log: Callable[[str], None] | None = None) -> Plan:
    """Plan the mission of scenario ``sc`` (its T_w slots of δ): the best of the starts, scored (module docstring)."""
    cfg = cfg or PlannerConfig()
    say = log or (lambda s: None)
    t0 = time.perf_counter()
    keys = planning_keys(cfg)
    model = Model(sc, planning_draws(sc, keys), cfg)
    radius = sc.goal_radius_m - cfg.margin_goal_m
    starts = {name: start_schedule(sc, name, radius) for name in cfg.starts}
    reachable = any(d <= radius for _, d in starts.values())
    if not reachable:  # phase 1: the closest reachable final distance under the other constraints
        a_s, _ = start_schedule(sc, "straight", radius)
        p1 = solve(model, a_s, None, cfg, "phase-1", objective="distance")
        d_min = -p1.objective
        reachable = d_min <= radius
        if not reachable:
            radius = d_min + cfg.goal_slack_m
        starts["straight"] = (p1.requested, d_min)
        say(f"T={sc.horizon_s:g}s: phase 1 closest final distance {d_min:.2f} m ({p1.seconds:.1f} s)")
    solves = []
    for name, (a0, _) in starts.items():
        s = solve(model, a0, radius, cfg, name)
        say(f"T={sc.horizon_s:g}s start {name}: surrogate mean rate {s.history[0][1]:.3f} -> {s.objective:.3f} "
            f"bit/s/Hz, violation {s.violation:.1e}, {len(s.history) - 1} it, {s.seconds:.1f} s")
        solves.append(s)
    feasible = [s for s in solves if s.violation <= cfg.feas_tol] or solves
    best = max(feasible, key=lambda s: s.objective)
    q, _, applied = replay_mobility(sc, best.requested)
    scaled = int(np.sum(np.any(np.abs(applied - best.requested) > 1e-12, axis=1)))
    seconds = time.perf_counter() - t0
    obj_dk, sec_dk = float("nan"), 0.0
    if cfg.evaluate_dinkelbach and sc.ris:
        from risjam.baselines.systems import phase_solver_for

        t1 = time.perf_counter()
        obj_dk = float(fly(sc, applied, keys, phase_solver_for(ALGO, sc))["rate"].mean())
        sec_dk = time.perf_counter() - t1
    elif cfg.evaluate_dinkelbach:
        obj_dk = best.objective  # no RIS: the surrogate is the exact rate
    final = float(np.linalg.norm(q[-1] - sc.q_goal))
    return Plan(
        accelerations=applied, positions=q, start=best.name, objective=best.objective, objective_dinkelbach=obj_dk,
        final_distance=final, goal_radius=float(radius), reachable=bool(reachable), scaled_slots=scaled,
        seconds=seconds, seconds_dinkelbach=sec_dk,
        starts={s.name: {"objective": s.objective, "violation": s.violation, "seconds": s.seconds,
                         "converged": s.converged, "iterations": len(s.history) - 1} for s in solves},
        history={s.name: np.array(s.history, dtype=np.float64) for s in solves},
        scenario=sc.to_dict(), planner=cfg.to_dict(),
    )


# ---------------------------------------------------------------------------------------------------------------------
# The flight policy of the test protocol (the plan cache and run directory: risjam.experiments.systems_run)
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
