"""Baseline 2 solvers: per-slot time of the pymanopt reference vs the batched Dinkelbach solver.

Usage: python benchmarks/bench_dinkelbach.py [--slots K] [--seed S]
Channels are Rician with the paper's magnitudes (rho = -30 dB, distances 50-300 m, exponents 3.5/2.8/2,
P_t = P_J = 1 W, sigma^2 = -169 dBm). Three modes of the batched solver, each against pymanopt on the same slots:
"traj" solves K slots of a slowly varying channel (h = cos(t) h0 + sin(t) h1, t = 0.02 k, as along a UAV trajectory)
one by one, each warm-started from the previous slot's phases (as inside training); "B=1" solves K independent random
slots one by one (cold); "B=64" solves the same random slots 64 per call (as at test time). The batched solver is
timed through optimal_phases (what training calls every slot), pymanopt through dinkelbach(solver="pymanopt").
dB = batched - pymanopt, the SINR of eq. (snrsnr) at each solver's phases.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from risjam.systems.dinkelbach import dinkelbach, optimal_phases, sinr

RHO, P, NOISE = 1e-3, 1.0, 10 ** (-16.9 - 3)


def channels(rng: np.random.Generator, batch: int, n: int) -> dict:
    def rician(shape, beta):
        los = np.exp(1j * rng.uniform(-np.pi, np.pi, shape))
        nlos = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / np.sqrt(2)
        return np.sqrt(beta / (1 + beta)) * los + np.sqrt(1 / (1 + beta)) * nlos

    dist = lambda shape: rng.uniform(50.0, 300.0, shape)  # noqa: E731
    d_bu, d_ju, d_ru, d_br, d_jr = dist(batch), dist(batch), dist(batch), dist((batch, 1)), dist((batch, 1))
    beta_t = rng.uniform(1.0, np.exp(4.4 * np.pi / 2), batch)
    return {
        "h_bu": np.sqrt(RHO * d_bu**-3.5) * rician(batch, beta_t),
        "h_ju": np.sqrt(RHO * d_ju**-3.5) * rician(batch, beta_t),
        "h_br": np.sqrt(RHO * d_br**-2.8) * rician((batch, n), 10**0.3),
        "h_jr": np.sqrt(RHO * d_jr**-2.8) * rician((batch, n), 10**0.3),
        "h_ru": np.sqrt(RHO / d_ru[:, None] ** 2) * np.exp(1j * rng.uniform(-np.pi, np.pi, (batch, n))),
    }


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slots", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    k = args.slots
    dinkelbach(channels(rng, 2, 20), P, P, NOISE, solver="pymanopt")  # import / first-call cost
    dinkelbach(channels(rng, 2, 20), P, P, NOISE)  # numba: compile or load the cached kernel
    print(f"{'N':>4} {'mode':>5} {'pymanopt ms':>12} {'batched ms':>11} {'speed-up':>9} {'min dB':>10} {'max dB':>10}"
          "   (per slot)")
    for n in (20, 40, 100):
        ch = channels(rng, k, n)
        h0, h1 = channels(rng, 1, n), channels(rng, 1, n)
        tt = 0.02 * np.arange(k)
        traj = {key: np.cos(tt)[(slice(None),) + (None,) * (h0[key].ndim - 1)] * h0[key]
                + np.sin(tt)[(slice(None),) + (None,) * (h0[key].ndim - 1)] * h1[key] for key in h0}

        def warm_seq(c=traj):
            theta, out = None, []
            for i in range(k):
                theta = optimal_phases({key: val[i] for key, val in c.items()}, P, P, NOISE, theta0=theta)
                out.append(theta)
            return np.array(out)

        def cold_seq(c=ch):
            return np.array([optimal_phases({key: val[i] for key, val in c.items()}, P, P, NOISE) for i in range(k)])

        def batched64(c=ch):
            return np.concatenate([optimal_phases({key: val[lo:lo + 64] for key, val in c.items()}, P, P, NOISE)
                                   for lo in range(0, k, 64)])

        ref_r, t_ref_r = _timed(lambda: dinkelbach(ch, P, P, NOISE, solver="pymanopt").sinr)
        ref_t, t_ref_t = _timed(lambda: dinkelbach(traj, P, P, NOISE, solver="pymanopt").sinr)
        modes = (("traj", warm_seq, ref_t, t_ref_t, traj), ("B=1", cold_seq, ref_r, t_ref_r, ch),
                 ("B=64", batched64, ref_r, t_ref_r, ch))
        for mode, fn, ref, t_ref, c in modes:
            theta, t_fast = _timed(fn)
            fast = sinr(c, theta, P, P, NOISE)
            diff = 10 * np.log10(fast / ref)
            print(f"{n:>4} {mode:>5} {t_ref / k * 1e3:>12.2f} {t_fast / k * 1e3:>11.3f} {t_ref / t_fast:>9.1f} "
                  f"{diff.min():>10.2e} {diff.max():>10.2e}")


if __name__ == "__main__":
    main()
