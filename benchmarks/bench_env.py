"""Environment throughput: the Gymnasium env (B = 1), BatchSim (B = 500) and a naive per-UAV, per-element reference.

Run: python benchmarks/bench_env.py   (< 1 min).  For N = 20 and N = 40 it prints

  env      B=1   steps/s through gymnasium.make("risjam/RisUav-v0") with random actions
  batch    B=500 UAV-steps/s through risjam.sim.batch.BatchSim
  naive    the same slot (mobility (1a)-(1f), Rician / LoS channels, SINR, rate, reward) written here with Python loops
           over UAVs and RIS elements, measured on the same workload sizes (B = 500 and B = 1, fewer steps)

and the ratios batch/naive(B=500) and env/naive(B=1).
"""

from __future__ import annotations

import cmath
import math
import random
import time

import gymnasium as gym
import numpy as np

import risjam  # noqa: F401  (registers the env)
from risjam.scenario import load_scenario
from risjam.sim.batch import BatchSim

ENV_ID = "risjam/RisUav-v0"
B_BATCH = 500


# --- naive reference: one UAV, one element at a time ---------------------------------------------------------------

class NaiveSim:
    """Python-loop reference of one slot for B UAVs (same equations as the paper, no numpy in the inner loops)."""

    def __init__(self, sc, b, seed=0):
        self.sc, self.b = sc, b
        self.n_x, self.n_y, self.n = sc.n_x, sc.n_y, sc.n_elements
        self.rnd = random.Random(seed)
        self.q = [list(map(float, sc.q_start)) for _ in range(b)]
        self.v = [list(map(float, sc.v_start)) for _ in range(b)]
        self.sin_p = math.sin(sc.pitch_max_rad)
        self.qr, self.qj, self.qf = (list(map(float, x)) for x in (sc.q_ris, sc.q_jammer, sc.q_goal))

    def _ura(self, vec):
        d = math.sqrt(sum(x * x for x in vec))
        px, py = vec[0] / d, vec[1] / d
        out = []
        for ix in range(self.n_x):
            for iy in range(self.n_y):
                out.append(cmath.exp(-2j * math.pi * self.sc.spacing_wavelengths * (ix * px + iy * py)))
        return out

    def _feasible(self, v):
        s = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        return (self.sc.v_min * (1 - 1e-9) <= s <= self.sc.v_max * (1 + 1e-9)
                and abs(v[2]) <= self.sin_p * s * (1 + 1e-9) + 1e-12)

    def _scale(self, v, w):
        """Largest s in [0, 1] with v + s w feasible: check s = 1, else the real roots of the three quadratics."""
        if self._feasible([v[k] + w[k] for k in range(3)]):
            return 1.0
        ww = sum(x * x for x in w)
        vw = sum(v[k] * w[k] for k in range(3))
        vv = sum(x * x for x in v)
        s2 = self.sin_p ** 2
        cands = [0.0]
        for a, b, c in ((ww, 2 * vw, vv - self.sc.v_max ** 2), (ww, 2 * vw, vv - self.sc.v_min ** 2),
                        (w[2] ** 2 - s2 * ww, 2 * (v[2] * w[2] - s2 * vw), v[2] ** 2 - s2 * vv)):
            if abs(a) < 1e-14:
                if b != 0:
                    cands.append(-c / b)
                continue
            disc = b * b - 4 * a * c
            if disc >= 0:
                r = math.sqrt(disc)
                cands += [(-b - r) / (2 * a), (-b + r) / (2 * a)]
        best = 0.0
        for s in cands:
            if best < s <= 1 and self._feasible([v[k] + s * w[k] for k in range(3)]):
                best = s
        return best

    def _cn(self):
        return complex(self.rnd.gauss(0, 1), self.rnd.gauss(0, 1)) / math.sqrt(2)

    def step(self, actions):
        sc, n = self.sc, self.n
        dt = sc.delta
        los_br = self._ura(self.qr)  # q_B = 0
        los_jr = self._ura([self.qj[k] - self.qr[k] for k in range(3)])
        d_br = math.sqrt(sum(x * x for x in self.qr))
        d_jr = math.sqrt(sum((self.qj[k] - self.qr[k]) ** 2 for k in range(3)))
        bl, bn = math.sqrt(sc.beta_ris / (1 + sc.beta_ris)), math.sqrt(1 / (1 + sc.beta_ris))
        pl_br, pl_jr = math.sqrt(sc.rho * d_br ** -sc.kappa2), math.sqrt(sc.rho * d_jr ** -sc.kappa2)
        rewards = []
        for i in range(self.b):
            act = [max(-1.0, min(1.0, float(x))) for x in actions[i]]
            q, v = self.q[i], self.v[i]
            d_prev = math.sqrt(sum((q[k] - self.qf[k]) ** 2 for k in range(3)))
            a = [max(-sc.a_max, min(sc.a_max, sc.a_max * act[n + k])) for k in range(3)]
            s = self._scale(v, [a[k] * dt for k in range(3)])
            a = [s * x for x in a]
            q = [q[k] + v[k] * dt + 0.5 * a[k] * dt * dt for k in range(3)]
            v = [v[k] + a[k] * dt for k in range(3)]
            self.q[i], self.v[i] = q, v
            d_bu = math.sqrt(sum(x * x for x in q))
            d_ju = math.sqrt(sum((q[k] - self.qj[k]) ** 2 for k in range(3)))
            beta_t = sc.xi1 * math.exp(sc.xi2 * math.asin(q[2] / d_bu))
            l, m = math.sqrt(beta_t / (1 + beta_t)), math.sqrt(1 / (1 + beta_t))
            sig = math.sqrt(sc.rho * d_bu ** -sc.kappa1) * (l + m * self._cn())
            jam = math.sqrt(sc.rho * d_ju ** -sc.kappa1) * (l + m * self._cn())
            rel = [q[k] - self.qr[k] for k in range(3)]
            d_ru = math.sqrt(sum(x * x for x in rel))
            g_ru = self._ura(rel)
            pl_ru = math.sqrt(sc.rho / d_ru ** 2)
            for e in range(n):
                h_br = pl_br * (bl * los_br[e] + bn * self._cn())
                h_jr = pl_jr * (bl * los_jr[e] + bn * self._cn())
                c = (pl_ru * g_ru[e]).conjugate() * cmath.exp(1j * math.pi * act[e])
                sig += c * h_br
                jam += c * h_jr
            gamma = sc.p_bs_w * abs(sig) ** 2 / (sc.p_jam_w * abs(jam) ** 2 + sc.noise_w)
            d = math.sqrt(sum((q[k] - self.qf[k]) ** 2 for k in range(3)))
            rewards.append(math.log2(1 + gamma) + sc.zeta * (d_prev - d))
        return rewards


# --- timers ---------------------------------------------------------------------------------------------------------

def bench_env(n_el, steps):
    env = gym.make(ENV_ID, N=n_el)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(steps)]
    env.reset(seed=0)
    done_steps, t0 = 0, time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        done_steps += 1
        if term or trunc:
            env.reset()
    dt = time.perf_counter() - t0
    env.close()
    return done_steps / dt


def bench_batch(sc, b, steps):
    sim = BatchSim(sc)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, b, sim.action_dim))
    sim.reset(list(range(b)))
    t0 = time.perf_counter()
    for a in acts:
        sim.step(a)
    return b * steps / (time.perf_counter() - t0)


def bench_naive(sc, b, steps):
    sim = NaiveSim(sc, b)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, b, sc.n_elements + 3)).tolist()
    t0 = time.perf_counter()
    for a in acts:
        sim.step(a)
    return b * steps / (time.perf_counter() - t0)


def check_same_workload(sc, b=8, steps=100):
    """The naive reference flies the same (deterministic) trajectories as BatchSim under the same actions."""
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (steps, b, sc.n_elements + 3))
    sim, ref = BatchSim(sc), NaiveSim(sc, b)
    sim.reset(list(range(b)))
    for a in acts:
        res = sim.step(a)
        ref.step(a.tolist())
    err = float(np.max(np.abs(res.position - np.array(ref.q))))
    assert err < 1e-9, f"naive reference diverges from BatchSim: max |dq| = {err}"


def main():
    print(f"{'N':>3} {'env B=1 st/s':>13} {'naive B=1':>10} {'env/naive':>10} "
          f"{'batch B=500 UAV-st/s':>21} {'naive B=500':>12} {'batch/naive':>12}")
    t_all = time.perf_counter()
    for n_el in (20, 40):
        # the naive reference models (1a)-(1f) and the channels, not the altitude floor's pull-up blend: keep the
        # floor out of reach so both fly the same workload (the floor's own cost is not measured here)
        sc = load_scenario({"N": n_el, "z_min_m": -1e7})
        check_same_workload(sc)
        env_sps = bench_env(n_el, 6000)
        naive1 = bench_naive(sc, 1, 600)
        batch = bench_batch(sc, B_BATCH, 300 if n_el == 20 else 200)
        naive500 = bench_naive(sc, B_BATCH, 6)
        print(f"{n_el:>3} {env_sps:>13,.0f} {naive1:>10,.0f} {env_sps / naive1:>10.2f} "
              f"{batch:>21,.0f} {naive500:>12,.0f} {batch / naive500:>12.1f}")
    print(f"total {time.perf_counter() - t_all:.1f} s")


if __name__ == "__main__":
    main()
