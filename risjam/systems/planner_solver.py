"""Baseline 3's optimiser: the differentiable model of one mission (:class:`Model`: the dynamics (1a), (1c) as prefix
sums, the surrogate rate and the constraint functions, torch float64) and its augmented-Lagrangian solve
(:func:`solve`: L-BFGS-B rounds, or projected Newton with the exact O(T_w²) Hessian of :class:`HessianMap`).

The problem, the surrogate and the choice of method are described in :mod:`risjam.systems.planner`, which builds the
model from a scenario and its fading draws, picks the starts and keeps the best solve; ``cfg`` below is its
``PlannerConfig``.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from risjam.scenario import Scenario
from risjam.sim import channels as ch
from risjam.sim.batch import ALIGNED_PENALTY_PER_ZETA, PAPER_REWARD, RewardOptions, slot_reward

#: the rewards of the "return" objective: the paper's eq-reward, or the rate-aligned reward of the learners we train
REWARDS = ("paper", "aligned")


def reward_options(reward: str, gamma: float, zeta: float) -> RewardOptions:
    """The reward ``reward`` of :data:`REWARDS` as ``batch.RewardOptions``: ``"paper"``, eq-reward
    (``batch.PAPER_REWARD``); ``"aligned"``, the potential shaping ζ (d_{t-1} - γ d_t) at ``gamma`` with the terminal
    penalty w = ``batch.ALIGNED_PENALTY_PER_ZETA`` ζ (the aligned learners' reward, ``risjam.stats.returns``)."""
    if reward == "paper":
        return PAPER_REWARD
    if reward == "aligned":
        return RewardOptions("potential", gamma, ALIGNED_PENALTY_PER_ZETA * float(zeta))
    raise ValueError(f"unknown reward {reward!r}")


# ---------------------------------------------------------------------------------------------------------------------
# The differentiable model (torch, float64): dynamics, surrogate rate, constraints
# ---------------------------------------------------------------------------------------------------------------------


class Model:
    """Dynamics (1a), (1c), the surrogate rate and the constraint functions of one mission, in torch float64.

    Differentiable mirrors of the numpy physics, checked against it in tests/test_planner.py: :meth:`trajectory` =
    (1a), (1c) as prefix sums; :meth:`direct_gains` = |``channels.direct_links``|²; :meth:`floor_need` =
    ``mobility.descent_margin`` (made continuous).  Σ|h_BR|, Σ|h_JR| come from ``channels.ris_incident_links`` itself.
    """

    def __init__(self, sc: Scenario, draws: Mapping[str, np.ndarray], cfg: Any):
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

        d_bu, d_ju = ch.bs_uav_distance(d_bu, sc), ch.jammer_uav_distance(d_ju, sc)  # the scenario's link bounds
        return gain(beta_t, d_bu, self.w_bu), gain(beta_ju, d_ju, self.w_ju)

    def rates(self, q):
        """Surrogate rate log2(1 + γ̄) (K, T_w) at positions q (module docstring).  Without a RIS (``ris = false``,
        N = 0: Baseline 1's physics) it is the simulator's rate itself, eqs. (eq.snrsnr), (eq.everate) with
        h_RU = 0: γ = P_t |h_BU|² / (P_J |h_JU|² + σ² + 2κ²(...)), no phase relaxation and no smoothing."""
        torch, sc = self.torch, self.sc
        g_bu, g_ju = self.direct_gains(q)
        if not sc.ris:
            gamma = ch.sinr_from_powers(self.snr_bs * g_bu, self.snr_jam * g_ju, 1.0, sc.evm)
            return torch.log2(1.0 + gamma)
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

    # --- the learners' objective: the discounted return of eq-reward (or the aligned reward) from q_0 ---
    def mission_return(self, q):
        """Surrogate return J = (1/K) Σ_k Σ_{t=1}^{T_w} γ^{t-1} r_{k,t} from q_0, r the paper's eq-reward
        R̄_U^t + ζ (d_{t-1} - d_t) or (``cfg.reward = "aligned"``) the aligned reward (:func:`reward_options`), by
        ``batch.slot_reward`` itself on the surrogate rate; γ = ``cfg.gamma``."""
        torch, sc, cfg = self.torch, self.sc, self.cfg
        options = reward_options(cfg.reward, cfg.gamma, sc.zeta)
        return discounted_return(self.rates(q), q, sc, cfg.gamma, torch, options).mean()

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
        None: no (1b).  The RIS's stand-off is ``cfg.ris_distance_m`` (module docstring, "Stand-off").  A bounded
        link of the scenario is a stand-off too: d from q_B, q_J, q_R >= its ``bs_`` / ``jammer_`` /
        ``ris_min_distance_m`` (a plan earns nothing inside a bound of its model; :func:`standoffs`)."""
        torch, sc, c = self.torch, self.sc, self.cfg
        speed = torch.linalg.norm(v, dim=-1)
        parts = [
            (sc.v_min + c.margin_speed) - speed,
            speed - (sc.v_max - c.margin_speed),
            torch.abs(v[:, 2]) - (math.sin(sc.pitch_max_rad) - c.margin_pitch) * speed,
            self.floor_need(v) + c.margin_floor_m - (q[:, 2] - sc.z_min_m),
        ]
        for node, keep in standoffs(sc, c):
            if keep > 0:
                parts.append(keep - torch.linalg.norm(q - torch.tensor(node, dtype=torch.float64), dim=-1))
        if goal_radius is not None:
            goal = torch.tensor(sc.q_goal, dtype=torch.float64)
            parts.append((torch.linalg.norm(q[-1] - goal) - goal_radius).reshape(1))
        return torch.cat(parts)


def discounted_return(rate, q, sc: Scenario, gamma: float, xp=np, options: RewardOptions = PAPER_REWARD):
    """Σ_{t=1}^{T_w} γ^{t-1} r_t from q_0 of eq-reward r_t = R_U^t + ζ (d_{t-1} - d_t), or of its variant under
    ``options`` (e.g. :func:`reward_options`; the terminal penalty at t = T_w), by ``batch.slot_reward``: rate
    (..., T_w) and positions q_1..q_{T_w} (..., T_w, 3) -> (...,); numpy (``xp = np``) or torch (``xp = torch``:
    differentiable, positions (T_w, 3)).  d_t = ||q_t - q_F||, d_0 = ||q_0 - q_F||."""
    if xp is np:
        d = np.linalg.norm(np.asarray(q, dtype=np.float64) - sc.q_goal, axis=-1)
        d_prev = np.concatenate([np.full(d.shape[:-1] + (1,), float(np.linalg.norm(sc.q_start - sc.q_goal))),
                                 d[..., :-1]], axis=-1)
        weights = gamma ** np.arange(d.shape[-1], dtype=np.float64)
        last = np.arange(d.shape[-1]) == d.shape[-1] - 1
    else:
        goal = xp.tensor(sc.q_goal, dtype=xp.float64)
        d = xp.linalg.norm(q - goal, dim=-1)
        d0 = xp.linalg.norm(xp.tensor(sc.q_start - sc.q_goal, dtype=xp.float64)).reshape(1)
        d_prev = xp.cat([d0, d[:-1]])
        weights = gamma ** xp.arange(d.shape[-1], dtype=xp.float64)
        last = xp.arange(d.shape[-1]) == d.shape[-1] - 1
    return (slot_reward(rate, d_prev, d, sc.zeta, options, last) * weights).sum(-1)


def standoffs(sc: Scenario, cfg: Any) -> tuple[tuple[np.ndarray, float], ...]:
    """(node, distance the plan keeps from it) for the BS, the jammer and the RIS: the planner's settings
    (``standoff_m``; ``ris_distance_m`` for the RIS) raised to the scenario's bound on that node's link to the UAV
    (``bs_min_distance_m``, ``jammer_min_distance_m``, ``ris_min_distance_m``; 0 = none, the paper).  Without a RIS
    (``ris = false``) there is no RIS node and no R-U link: q_R is empty space, kept from by nothing."""
    nodes = ((sc.q_bs, max(cfg.standoff_m, sc.bs_min_distance_m)),
             (sc.q_jammer, max(cfg.standoff_m, sc.jammer_min_distance_m)))
    return (*nodes, (sc.q_ris, max(cfg.ris_distance_m, sc.ris_min_distance_m))) if sc.ris else nodes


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


def sensitivities(n: int, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """dq_k/da_r = δ²(k - r + 1/2) and dV_k/da_r = δ for r <= k (0 above): the affine map (1a), (1c), (n, n) each."""
    k, r = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    lower = r <= k
    return np.where(lower, delta**2 * (k - r + 0.5), 0.0), np.where(lower, delta, 0.0)


class HessianMap:
    """Jᵀ blockdiag(B_t) J for the affine map a -> (q, V) of (1a), (1c), in O(T²) per block pair.

    With m = max(s, r) and reverse cumulative sums R_p[m] = Σ_{t>=m} b_t (t + 1/2)^p of one block entry b_t:
    (L_Vᵀ b L_V)[s, r] = δ² R_0[m],  (L_Vᵀ b L_q)[s, r] = δ³ (R_1[m] - r R_0[m]),
    (L_qᵀ b L_q)[s, r] = δ⁴ (R_2[m] - (s + r) R_1[m] + s r R_0[m])  (``sensitivities`` gives L_q, L_V).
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


def solve(model: Model, a0: np.ndarray, goal_radius: float | None, cfg: Any, name: str = "",
          objective: str = "rate") -> Solve:
    """Maximise the surrogate mean rate (``objective="rate"``), the surrogate return of eq-reward (``"return"``,
    :meth:`Model.mission_return`; its merit weight is 1/T_w, so a slot's reward weighs like its rate under "rate")
    or -||q_T - q_F|| (``"distance"``, phase 1) from a0.

    Augmented-Lagrangian rounds; each round minimises the merit φ(A) = -J + PHR penalty over the box (1d), with
    L-BFGS-B (``cfg.method = "lbfgs"``, at most ``max_iter`` iterations) or (``"newton"``) a projected Newton method
    with Levenberg-Marquardt damping.  φ is a sum of per-slot terms of y_t = (q_t, V_t) and
    y is affine in A, so the exact Hessian is Jᵀ blockdiag(∇²φ_t) J with the 6 x 6 blocks from six Hessian-vector
    products (autograd) and J the constant sensitivity matrices (:class:`HessianMap`).  Variables within ε of a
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
    lq, lv = (torch.tensor(m, dtype=torch.float64) for m in sensitivities(n, sc.delta))
    hessian_map = HessianMap(n, sc.delta)
    lo, hi = -sc.a_max, sc.a_max
    t64 = torch.float64

    if objective not in ("rate", "return", "distance"):
        raise ValueError(f"unknown objective {objective!r}")
    weight = cfg.objective_scale / (n if objective == "return" else 1)

    def objective_and_g(q, v):
        if objective == "rate":
            j = model.rates(q).mean()
        elif objective == "return":
            j = model.mission_return(q)
        else:
            j = -torch.linalg.norm(q[-1] - goal)
        return j, model.constraints(q, v, goal_radius)

    def merit_y(q, v, lam, mu):
        j, g = objective_and_g(q, v)
        return -weight * j + (torch.relu(lam + mu * g) ** 2 - lam**2).sum() / (2 * mu), j, g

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
