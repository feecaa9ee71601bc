"""Baseline 2: per-slot RIS phase optimisation under perfect CSI by Dinkelbach's method (Sec. V, "Baseline 2").

The SINR of eq. (snrsnr) as a function of the RIS phases, with v = e^{j theta} (N,),
a = conj(h_RU) * h_BR and b = conj(h_RU) * h_JR, is the ratio

    gamma(v) = f(v) / g(v),   f = P_t |h_BU + a^T v|^2,   g = P_J |h_JU + b^T v|^2 + sigma^2.

Dinkelbach's method iterates lambda_{k+1} = f(v_k)/g(v_k), v_{k+1} = argmax_v f(v) - lambda_k g(v) over |v_n| = 1
(the paper writes it as a minimisation of the negated program). Two solvers share the same normalisation:

* ``solver="pymanopt"`` (reference): every inner problem is the unit-modulus quadratic program
  max vbar^H (A - lambda B) vbar on ComplexCircle(N+1), vbar = [v; 1] (the auxiliary entry turns the affine terms and
  sigma^2 into quadratic ones), solved by Riemannian trust regions with analytic gradient and Hessian.
* ``solver="batched"`` (default, used at every training slot; compiled in ``dinkelbach_kernel``): Dinkelbach with
  lambda refreshed after every inner step (lambda_k = gamma(v_k)), over a few starting points per slot. Each step
  keeps the best of several candidates for F_k = f - lambda_k g (any F_k > 0 means gamma grows, so the lambda
  sequence is non-decreasing): a Levenberg-Marquardt-damped Newton step on theta (exact Hessian, O(N) by Woodbury),
  the MM ascent step, the stationary-family projection v = exp(j angle(conj(a) alpha - lambda conj(b) beta)) and,
  where the jammer is nearly nulled (the 85-110 dB regime next to the RIS, a curved ridge of width ~sqrt(sigma^2)),
  the Newton point projected by Gauss-Newton back onto the jammer level the step aimed at, and onto the null.
  A start that stops at a saddle (detected in O(N) by the Hessian's inertia) is moved off along the Hessian's top
  eigenvector and goes on.

Stationary family: at any stationary point of gamma on the torus, Im(conj(v_n) G_n) = 0 with
G = conj(a) alpha - lambda conj(b) beta, alpha = h_BU + a^T v, beta = h_JU + b^T v; at a maximiser
v_n = G_n/|G_n| (up to at most two entries, the rank of the negative part of the Hessian). Hence
v = e^{j phi} exp(j angle(conj(a) - w conj(b)))
with w = lambda beta/alpha and phi = arg alpha: three real parameters. For given w the best phi is closed-form
(``dinkelbach_kernel.best_phase``); a fixed grid over w gives cheap global starting points (``family_point``).

Hardware impairments (scenario key ``evm`` = κ > 0, ``channels.sinr_from_powers``): the SINR the simulator computes
is S / (J + sigma^2 + e (S + J)) with S = f, J = P_J |beta|^2 and e = 2 kappa^2, still a ratio of quadratic forms in
v: the numerator is f and the denominator (1 + e) P_J |h_JU + b^T v|^2 + e f + sigma^2.  Solved exactly through
1/gamma = 1/gamma' + e with gamma' = f / ((1 + e) P_J |h_JU + b^T v|^2 + sigma^2): gamma = gamma' / (1 + e gamma')
is increasing in gamma', so both have the same maximiser, and gamma' is the problem above with the jammer power
P_J (1 + e) (``_jammer_power``).  Both solvers run on gamma'; the reported SINR and lambda sequence are gamma.

Every slot's problem is rescaled to O(1) magnitudes first (f and g are divided by their largest attainable values,
which leaves the argmax unchanged); the raw amplitudes are 1e-5..1e-8 and sigma^2 ~ 1e-20 W.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from risjam.errors import RisjamError
from risjam.sim.channels import EVM_ENDS, sinr_from_powers

SOLVERS = ("batched", "pymanopt")
_CHANNEL_KEYS = ("h_bu", "h_ju", "h_br", "h_jr", "h_ru")


@dataclass(frozen=True)
class DinkelbachResult:
    """Solution of one (batched) Baseline-2 problem.

    theta: (batch..., N) phases in [-pi, pi); sinr: (batch...) linear SINR of eq. (snrsnr) at theta;
    lambdas: (K+1, batch...) Dinkelbach ratio sequence lambda_0..lambda_K in linear SINR units (rows after a slot
    converged repeat its final value); iterations: (batch...) number of lambda updates used per slot.
    """

    theta: np.ndarray
    sinr: np.ndarray
    lambdas: np.ndarray
    iterations: np.ndarray


@dataclass(frozen=True)
class _Problem:
    """Normalised slot problems, batch flattened to M rows: gamma = (F0/G0) |c + a^T v|^2 / (|d + b^T v|^2 + s)."""

    a: np.ndarray  # (M, N) complex
    b: np.ndarray  # (M, N) complex
    c: np.ndarray  # (M,) complex
    d: np.ndarray  # (M,) complex
    s: np.ndarray  # (M,) float, normalised noise
    ratio_scale: np.ndarray  # (M,) float, F0/G0
    batch_shape: tuple[int, ...]
    n: int


def _wrap(theta: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    out = np.mod(theta + np.pi, 2.0 * np.pi) - np.pi
    return np.where(out >= np.pi, -np.pi, out)


def _channels(channels: Mapping[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    missing = [k for k in _CHANNEL_KEYS if k not in channels]
    if missing:
        raise RisjamError(f"channels: missing key(s) {', '.join(missing)}")
    h_bu, h_ju, h_br, h_jr, h_ru = (np.asarray(channels[k], dtype=np.complex128) for k in _CHANNEL_KEYS)
    if h_ru.ndim < 1 or h_br.shape != h_ru.shape or h_jr.shape != h_ru.shape:
        raise RisjamError(
            f"channels: h_br {h_br.shape}, h_jr {h_jr.shape}, h_ru {h_ru.shape} must share one shape (batch..., N)"
        )
    batch = h_ru.shape[:-1]
    if h_bu.shape != batch or h_ju.shape != batch:
        raise RisjamError(f"channels: h_bu {h_bu.shape} and h_ju {h_ju.shape} must have the batch shape {batch}")
    return h_bu, h_ju, h_br, h_jr, h_ru


def _check_powers(p_bs_w: float, p_jam_w: float, noise_w: float) -> None:
    if not (np.isfinite(p_bs_w) and p_bs_w > 0):
        raise RisjamError(f"p_bs_w: must be a positive finite power in W, got {p_bs_w!r}")
    if not (np.isfinite(p_jam_w) and p_jam_w >= 0):
        raise RisjamError(f"p_jam_w: must be a non-negative finite power in W, got {p_jam_w!r}")
    if not (np.isfinite(noise_w) and noise_w > 0):
        raise RisjamError(f"noise_w: must be a positive finite power in W, got {noise_w!r}")


def _jammer_power(p_jam_w: float, evm: float) -> float:
    """P_J (1 + 2 kappa^2): the jammer power of the equivalent distortion-free ratio gamma' (module docstring)."""
    if not (np.isfinite(evm) and 0 <= evm < 1):
        raise RisjamError(f"evm: must be in [0, 1), got {evm!r}")
    return float(p_jam_w) * (1.0 + EVM_ENDS * evm**2) if evm > 0 else float(p_jam_w)


def _from_equivalent(gamma_eq: np.ndarray, evm: float) -> np.ndarray:
    """gamma = gamma' / (1 + 2 kappa^2 gamma'): the SINR with distortion noise from the equivalent ratio."""
    return gamma_eq / (1.0 + EVM_ENDS * evm**2 * gamma_eq) if evm > 0 else gamma_eq


def sinr(
    channels: Mapping[str, np.ndarray], theta: np.ndarray, p_bs_w: float, p_jam_w: float, noise_w: float,
    evm: float = 0.0,
) -> np.ndarray:
    """Linear SINR of eq. (snrsnr) for phases theta (batch..., N), with the distortion noise of EVM ``evm``
    (``channels.sinr_from_powers``); returns shape (batch...)."""
    h_bu, h_ju, h_br, h_jr, h_ru = _channels(channels)
    v = np.exp(1j * np.asarray(theta, dtype=np.float64))
    sig = h_bu + np.sum(np.conj(h_ru) * v * h_br, axis=-1)
    jam = h_ju + np.sum(np.conj(h_ru) * v * h_jr, axis=-1)
    return sinr_from_powers(p_bs_w * np.abs(sig) ** 2, p_jam_w * np.abs(jam) ** 2, noise_w, evm)


def _normalise(channels: Mapping[str, np.ndarray], p_bs_w: float, p_jam_w: float, noise_w: float) -> _Problem:
    """Rescale f by F0 = max_v f and g by G0 = max_v g (upper bounds by the triangle inequality); see
    :func:`risjam.systems.dinkelbach_kernel.normalise`."""
    from risjam.systems.dinkelbach_kernel import normalise

    _check_powers(p_bs_w, p_jam_w, noise_w)
    flat, batch, n = _flat_channels(channels)
    a, b, c, d, s, scale = normalise(*flat, float(p_bs_w), float(p_jam_w), float(noise_w))
    return _Problem(a=a, b=b, c=c, d=d, s=s, ratio_scale=scale, batch_shape=batch, n=n)


def _flat_channels(channels: Mapping[str, np.ndarray]) -> tuple[tuple[np.ndarray, ...], tuple[int, ...], int]:
    """The five channel arrays with the batch flattened to M rows (contiguous complex128), the batch shape and N."""
    h_bu, h_ju, h_br, h_jr, h_ru = _channels(channels)
    batch, n = h_ru.shape[:-1], h_ru.shape[-1]
    flat = tuple(np.ascontiguousarray(x.reshape(-1)) for x in (h_bu, h_ju)) + tuple(
        np.ascontiguousarray(x.reshape(-1, n)) for x in (h_br, h_jr, h_ru))
    return flat, batch, n


FAST_TOL, FAST_MAX_ITER = 1e-6, 200  # batched solver: Newton step max |d theta| to stop at, steps per start
N_GRID_STARTS = 3  # best grid members used as starting points
# fixed 25-point grid over the stationary family v = e^{j phi} exp(j angle(conj(a) - w conj(b))), w = r e^{j psi}
_GRID_R = np.concatenate([[0.0], np.logspace(-1.0, 1.0, 4)])
_GRID_PSI = np.linspace(-np.pi, np.pi, 6, endpoint=False)
_GRID_W = np.unique(np.concatenate([[0.0 + 0j], (_GRID_R[1:, None] * np.exp(1j * _GRID_PSI)).ravel()]))


def family_point(pr: _Problem, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best member of the stationary family for each row and each w (M, G): v (M, G, N) and its ratio (M, G)."""
    from risjam.systems.dinkelbach_kernel import family_points

    w = np.ascontiguousarray(np.broadcast_to(np.asarray(w, dtype=np.complex128), (pr.a.shape[0], np.shape(w)[-1])))
    return family_points(pr.a, pr.b, pr.c, pr.d, pr.s, w)


def _theta0_rows(theta0: np.ndarray | None, batch: tuple[int, ...], n: int) -> np.ndarray | None:
    """Validated warm-start phases theta0 (batch..., N) as contiguous float64 rows (M, N), or None."""
    if theta0 is None:
        return None
    t0 = np.asarray(theta0, dtype=np.float64)
    if t0.shape != batch + (n,):
        raise RisjamError(f"theta0: shape {t0.shape} does not match h_ru {batch + (n,)}")
    return np.ascontiguousarray(t0.reshape(-1, n))


def _warm(pr: _Problem, theta0: np.ndarray | None) -> np.ndarray | None:
    """theta0 (batch..., N) -> v (M, N), or None."""
    t0 = _theta0_rows(theta0, pr.batch_shape, pr.n)
    return None if t0 is None else np.exp(1j * t0)


def _cophase(pr: _Problem) -> np.ndarray:
    """Every reflected BS path co-phased with the direct one (optimal for P_J = 0), (M, N)."""
    return np.exp(1j * (np.angle(pr.c)[:, None] - np.angle(pr.a)))


def _solve_fast(
    pr: _Problem, theta0: np.ndarray | None, tol: float, max_iter: int, n_grid_starts: int = N_GRID_STARTS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dinkelbach-Newton with per-step lambda refresh (see the module docstring), one compiled loop per (row, start).

    Starts: the warm start theta0 (if given), the n_grid_starts best members of the stationary family on the fixed
    w grid, BS co-phasing, the Dinkelbach-gradient step from the RIS-absent point and jammer anti-phasing. A start
    stops when an accepted Newton step is below tol (max |d theta|) or no candidate improves gamma (relative 1e-15),
    unless it sits at a saddle, or after max_iter steps. Returns v (M, N) of the best start per row, lambdas (L, M)
    (per-row best normalised ratio after each step, non-decreasing) and iterations (M,).
    """
    from risjam.systems.dinkelbach_kernel import solve_rows  # numba: compiled (and cached) on first use

    warm = _warm(pr, theta0)
    warm = np.empty((0, pr.n), dtype=np.complex128) if warm is None else np.ascontiguousarray(warm)
    return solve_rows(np.ascontiguousarray(pr.a), np.ascontiguousarray(pr.b), np.ascontiguousarray(pr.c),
                      np.ascontiguousarray(pr.d), np.ascontiguousarray(pr.s, dtype=np.float64), warm, _GRID_W,
                      n_grid_starts, float(tol), int(max_iter))


def _solve_pymanopt_one(
    a: np.ndarray, b: np.ndarray, c: complex, d: complex, s: float, v0: np.ndarray, tol: float, max_outer: int
) -> tuple[np.ndarray, list[float]]:
    """Reference Dinkelbach for one normalised slot: TrustRegions on ComplexCircle(N+1) per lambda."""
    import pymanopt

    n = a.size
    abar = np.append(a, c)  # f = |abar^T vbar|^2 = vbar^H conj(abar) abar^T vbar
    bbar = np.append(b, d)  # g = |bbar^T vbar|^2 + s |vbar_N|^2
    manifold = pymanopt.manifolds.ComplexCircle(n + 1)
    optimizer = pymanopt.optimizers.TrustRegions(verbosity=0, min_gradient_norm=1e-10, max_iterations=200)

    def ratio(z: np.ndarray) -> float:
        return float(np.abs(abar @ z) ** 2 / (np.abs(bbar @ z) ** 2 + s * np.abs(z[n]) ** 2))

    z = np.append(v0, 1.0 + 0j)
    lambdas = [ratio(z)]
    for _ in range(max_outer):
        lam = lambdas[-1]

        def apply(x: np.ndarray, lam: float = lam) -> np.ndarray:
            """(A - lam B) x."""
            out = np.conj(abar) * (abar @ x) - lam * np.conj(bbar) * (bbar @ x)
            out[n] -= lam * s * x[n]
            return out

        @pymanopt.function.numpy(manifold)
        def cost(x: np.ndarray) -> float:
            return -float(np.real(np.vdot(x, apply(x))))

        @pymanopt.function.numpy(manifold)
        def egrad(x: np.ndarray) -> np.ndarray:
            return -2.0 * apply(x)

        @pymanopt.function.numpy(manifold)
        def ehess(x: np.ndarray, xi: np.ndarray) -> np.ndarray:
            return -2.0 * apply(xi)

        problem = pymanopt.Problem(manifold, cost, euclidean_gradient=egrad, euclidean_hessian=ehess)
        z_new = optimizer.run(problem, initial_point=z).point
        lam_new = ratio(z_new)
        if lam_new < lam:  # the inner solver failed to improve: keep the current point
            break
        z = z_new
        lambdas.append(lam_new)
        if lam_new - lam <= tol * lam_new:
            break
    return z[:n] / z[n], lambdas


def _solve(channels: Mapping[str, np.ndarray], p_bs_w: float, p_jam_w: float, noise_w: float, solver: str,
           theta0: np.ndarray | None, tol: float | None, max_iter: int | None, evm: float = 0.0):
    """Shared core of :func:`dinkelbach` and :func:`optimal_phases`: (problem, theta, lambda sequence, iterations),
    solved on the equivalent ratio gamma' (jammer power :func:`_jammer_power`; lambdas in its units)."""
    if solver not in SOLVERS:
        raise RisjamError(f"solver: unknown Dinkelbach solver {solver!r} (choose one of {', '.join(SOLVERS)})")
    pr = _normalise(channels, p_bs_w, _jammer_power(p_jam_w, evm), noise_w)
    if solver == "batched":
        v, lam, iters = _solve_fast(pr, theta0, FAST_TOL if tol is None else tol,
                                    FAST_MAX_ITER if max_iter is None else max_iter)
    else:
        warm = _warm(pr, theta0)
        starts = _cophase(pr) if warm is None else warm  # warm start if given, else co-phasing with the direct BS path
        rtol, outer = (1e-12 if tol is None else tol), (50 if max_iter is None else max_iter)
        vs, seqs = [], []
        for m in range(pr.a.shape[0]):
            vm, seq = _solve_pymanopt_one(pr.a[m], pr.b[m], pr.c[m], pr.d[m], pr.s[m], starts[m], rtol, outer)
            vs.append(vm)
            seqs.append(seq)
        length = max(len(q) for q in seqs)
        lam = np.array([q + [q[-1]] * (length - len(q)) for q in seqs]).T
        v, iters = np.stack(vs), np.array([len(q) - 1 for q in seqs])
    return pr, _wrap(np.angle(v)).reshape(pr.batch_shape + (pr.n,)), lam, iters


def dinkelbach(
    channels: Mapping[str, np.ndarray],
    p_bs_w: float,
    p_jam_w: float,
    noise_w: float,
    solver: str = "batched",
    theta0: np.ndarray | None = None,
    *,
    tol: float | None = None,
    max_iter: int | None = None,
    evm: float = 0.0,
) -> DinkelbachResult:
    """Maximise the SINR of eq. (snrsnr) over the RIS phases by Dinkelbach's method (Baseline 2), with diagnostics.

    channels: h_bu, h_ju (batch...) and h_br, h_jr, h_ru (batch..., N), complex; theta0: optional warm start
    (batch..., N). tol/max_iter: batched -> Newton step max|d theta| (default 1e-6) and steps
    (default 200); pymanopt -> relative lambda change (default 1e-12) and Dinkelbach iterations (default 50).
    evm: the scenario's EVM kappa (distortion noise, module docstring); 0 = ideal hardware (the paper).
    """
    pr, theta, lam, iters = _solve(channels, p_bs_w, p_jam_w, noise_w, solver, theta0, tol, max_iter, evm)
    shape = pr.batch_shape
    lambdas = _from_equivalent(lam * pr.ratio_scale[None, :], evm).reshape((lam.shape[0],) + shape)
    return DinkelbachResult(
        theta=theta,
        sinr=sinr(channels, theta, p_bs_w, p_jam_w, noise_w, evm),
        lambdas=lambdas,
        iterations=iters.reshape(shape),
    )


def optimal_phases(
    channels: Mapping[str, np.ndarray],
    p_bs_w: float,
    p_jam_w: float,
    noise_w: float,
    solver: str = "batched",
    theta0: np.ndarray | None = None,
    evm: float = 0.0,
) -> np.ndarray:
    """SINR-maximising RIS phases theta (batch..., N) in [-pi, pi) under perfect CSI (Baseline 2, eq. snrsnr).

    solver: "batched" (compiled Dinkelbach-Newton, default) or "pymanopt" (reference, trust regions on
    ComplexCircle(N+1)); theta0: previous slot's phases as a warm start. Unknown solver -> RisjamError.
    The batched path is one compiled call from the raw channels to the phases (it runs at every training slot).
    evm: the scenario's EVM kappa; the maximiser is the distortion-free one at jammer power P_J (1 + 2 kappa^2).
    """
    p_jam_w = _jammer_power(p_jam_w, evm)
    if solver != "batched":
        return _solve(channels, p_bs_w, p_jam_w, noise_w, solver, theta0, None, None)[1]
    from risjam.systems.dinkelbach_kernel import optimal_theta

    _check_powers(p_bs_w, p_jam_w, noise_w)
    flat, batch, n = _flat_channels(channels)
    t0 = _theta0_rows(theta0, batch, n)
    if t0 is None:
        t0 = np.empty((0, n))
    theta = optimal_theta(*flat, float(p_bs_w), float(p_jam_w), float(noise_w), t0, _GRID_W, N_GRID_STARTS,
                          FAST_TOL, FAST_MAX_ITER)
    return theta.reshape(batch + (n,))


def dinkelbach_solver(scenario) -> Callable:
    """Baseline 2's phase solver (``BatchSim(phase_solver=...)``): per-slot optimal θ under perfect CSI for the powers,
    noise and EVM of ``scenario`` (a :class:`risjam.scenario.Scenario`), warm-started from the previous slot."""

    def solver(channels, theta_prev):
        return optimal_phases(channels, scenario.p_bs_w, scenario.p_jam_w, scenario.noise_w, solver="batched",
                              theta0=theta_prev, evm=scenario.evm)

    return solver
