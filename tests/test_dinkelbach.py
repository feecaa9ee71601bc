"""Baseline 2 (Dinkelbach RIS phases): optimality checks that do not trust the code under test."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import minimize

from risjam.systems.dinkelbach import dinkelbach, optimal_phases, sinr
from risjam.errors import RisjamError

RHO, KAPPA1, KAPPA2, BETA = 1e-3, 3.5, 2.8, 10**0.3
P_T = P_J = 1.0
NOISE = 10 ** (-16.9 - 3)


def _cn(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / np.sqrt(2)


def _rician(rng: np.random.Generator, shape: tuple[int, ...], beta) -> np.ndarray:
    los = np.exp(1j * rng.uniform(-np.pi, np.pi, shape))
    return np.sqrt(beta / (1 + beta)) * los + np.sqrt(1 / (1 + beta)) * _cn(rng, shape)


def scenario_channels(rng: np.random.Generator, batch: tuple[int, ...], n: int, ris_gain: float = 1.0) -> dict:
    """Rician channels with the paper's magnitudes (rho = -30 dB, distances 50-300 m, exponents 3.5/2.8/2)."""
    dist = lambda shape: rng.uniform(50.0, 300.0, shape)  # noqa: E731
    d_bu, d_ju, d_ru = dist(batch), dist(batch), dist(batch)
    d_br, d_jr = dist(batch + (1,)), dist(batch + (1,))
    beta_t = rng.uniform(1.0, np.exp(4.4 * np.pi / 2), batch)
    return {
        "h_bu": np.sqrt(RHO * d_bu**-KAPPA1) * _rician(rng, batch, beta_t),
        "h_ju": np.sqrt(RHO * d_ju**-KAPPA1) * _rician(rng, batch, beta_t),
        "h_br": np.sqrt(RHO * d_br**-KAPPA2) * _rician(rng, batch + (n,), BETA),
        "h_jr": np.sqrt(RHO * d_jr**-KAPPA2) * _rician(rng, batch + (n,), BETA),
        "h_ru": ris_gain * np.sqrt(RHO * d_ru[..., None] ** -2.0) * np.exp(1j * rng.uniform(-np.pi, np.pi, batch + (n,))),
    }


def _db(x):
    return 10 * np.log10(x)


def _slot(ch: dict, idx) -> dict:
    return {k: v[idx] for k, v in ch.items()}


def _direct_sinr(ch: dict, theta: np.ndarray, p_t=P_T, p_j=P_J, noise=NOISE) -> np.ndarray:
    """eq. (snrsnr) written out with the diagonal phase matrix, independent of the module."""
    out = []
    for idx in np.ndindex(ch["h_bu"].shape):
        th = np.diag(np.exp(1j * theta[idx]))
        hru = ch["h_ru"][idx].conj()
        sig = ch["h_bu"][idx] + hru @ th @ ch["h_br"][idx]
        jam = ch["h_ju"][idx] + hru @ th @ ch["h_jr"][idx]
        out.append(p_t * abs(sig) ** 2 / (p_j * abs(jam) ** 2 + noise))
    return np.array(out).reshape(ch["h_bu"].shape)


@pytest.mark.parametrize("solver", ["batched", "pymanopt"])
def test_lambda_monotone_and_first_order_optimal(solver):
    rng = np.random.default_rng(1)
    ch = scenario_channels(rng, (6,), 20, ris_gain=5.0)
    res = dinkelbach(ch, P_T, P_J, NOISE, solver=solver)
    lam = res.lambdas
    assert np.all(np.diff(lam, axis=0) >= -1e-12 * lam[1:])
    np.testing.assert_allclose(lam[-1], res.sinr, rtol=1e-9)
    np.testing.assert_allclose(res.sinr, _direct_sinr(ch, res.theta), rtol=1e-9)
    # Riemannian gradient of the ratio on the torus: Im(conj(v_n) d gamma / d conj(v_n)) ~ 0
    v = np.exp(1j * res.theta)
    a = np.conj(ch["h_ru"]) * ch["h_br"]
    b = np.conj(ch["h_ru"]) * ch["h_jr"]
    s = ch["h_bu"] + np.sum(a * v, -1)
    t = ch["h_ju"] + np.sum(b * v, -1)
    g = P_J * abs(t) ** 2 + NOISE
    grad_f = P_T * np.conj(a) * s[:, None]
    grad_g = P_J * np.conj(b) * t[:, None]
    rgrad = np.imag(np.conj(v) * (grad_f - res.sinr[:, None] * grad_g)) / g[:, None]
    scale = (abs(grad_f) + res.sinr[:, None] * abs(grad_g)) / g[:, None]
    assert np.max(abs(rgrad) / scale.max(-1, keepdims=True)) < 1e-6


@pytest.mark.parametrize("noise", [NOISE, NOISE * 1e8])
@pytest.mark.parametrize("n,grid", [(2, 720), (3, 160)])
def test_small_n_matches_exhaustive_grid(n, grid, noise):
    rng = np.random.default_rng(10 + n)
    ch = scenario_channels(rng, (6,), n, ris_gain=60.0)  # reflected paths comparable to the direct ones
    best = _db(dinkelbach(ch, P_T, P_J, noise).sinr)
    phases = np.linspace(-np.pi, np.pi, grid, endpoint=False)
    mesh = np.stack(np.meshgrid(*([phases] * n), indexing="ij"), -1).reshape(-1, n)
    ev = np.exp(1j * mesh)
    for i in range(6):
        sl = _slot(ch, i)
        a = np.conj(sl["h_ru"]) * sl["h_br"]
        b = np.conj(sl["h_ru"]) * sl["h_jr"]

        def db_of(e):
            return _db(P_T * abs(sl["h_bu"] + e @ a) ** 2 / (P_J * abs(sl["h_ju"] + e @ b) ** 2 + noise))

        grid_db = db_of(ev)
        polished = -minimize(lambda th: -db_of(np.exp(1j * th)), mesh[np.argmax(grid_db)], method="Nelder-Mead",
                             options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 20000}).fun
        assert best[i] >= max(grid_db.max(), polished) - 1e-6
        if noise > NOISE:  # no sharp jammer null: the grid resolves the optimum
            assert best[i] <= grid_db.max() + 0.02


def test_never_below_heuristics_or_random_starts():
    rng = np.random.default_rng(3)
    for n in (20, 40):
        ch = scenario_channels(rng, (5,), n, ris_gain=8.0)
        opt = dinkelbach(ch, P_T, P_J, NOISE).sinr
        a = np.conj(ch["h_ru"]) * ch["h_br"]
        b = np.conj(ch["h_ru"]) * ch["h_jr"]
        heur = {
            "bs-aligned": np.angle(ch["h_bu"])[:, None] - np.angle(a),
            "jammer-anti": np.angle(ch["h_ju"])[:, None] + np.pi - np.angle(b),
            "zero": np.zeros_like(a.real),
        }
        for name, th in heur.items():
            assert np.all(_db(opt) >= _db(_direct_sinr(ch, th)) - 1e-9), name
        rand = rng.uniform(-np.pi, np.pi, (2000,) + a.shape)
        assert np.all(_db(opt) >= _db(sinr(ch, rand, P_T, P_J, NOISE).max(0)) - 1e-9)
        for _ in range(4):  # local refinements from random starts never beat the returned optimum
            warm = dinkelbach(ch, P_T, P_J, NOISE, solver="pymanopt", theta0=rng.uniform(-np.pi, np.pi, a.shape))
            assert np.all(_db(opt) >= _db(warm.sinr) - 1e-3)


def test_no_jammer_is_cophasing():
    rng = np.random.default_rng(4)
    ch = scenario_channels(rng, (7,), 40)
    a = np.conj(ch["h_ru"]) * ch["h_br"]
    closed = P_T * (abs(ch["h_bu"]) + abs(a).sum(-1)) ** 2 / NOISE
    for solver in ("batched", "pymanopt"):
        theta = optimal_phases(ch, P_T, 0.0, NOISE, solver=solver)
        np.testing.assert_allclose(_direct_sinr(ch, theta, p_j=0.0), closed, rtol=1e-9)


@pytest.mark.parametrize("n", [20, 40, 100])
def test_solvers_agree(n):
    rng = np.random.default_rng(100 + n)
    ch = scenario_channels(rng, (6,), n)
    fast = dinkelbach(ch, P_T, P_J, NOISE).sinr
    ref = dinkelbach(ch, P_T, P_J, NOISE, solver="pymanopt").sinr
    assert np.all(_db(fast) >= _db(ref) - 1e-3)
    assert np.all(np.abs(_db(fast) - _db(ref)) <= 1e-3)


def test_batch_dims_and_range():
    rng = np.random.default_rng(6)
    ch = scenario_channels(rng, (2, 3), 20)
    theta = optimal_phases(ch, P_T, P_J, NOISE)
    assert theta.shape == (2, 3, 20)
    assert np.all(theta >= -np.pi) and np.all(theta < np.pi)
    flat = optimal_phases({k: v.reshape((6,) + v.shape[2:]) for k, v in ch.items()}, P_T, P_J, NOISE)
    ref = _db(_direct_sinr(ch, theta))
    np.testing.assert_allclose(_db(_direct_sinr(_slot(ch, slice(None)), flat.reshape(2, 3, 20))), ref, atol=1e-9)
    for idx in itertools.product(range(2), range(3)):
        one = optimal_phases(_slot(ch, idx), P_T, P_J, NOISE)
        assert one.shape == (20,)
        assert abs(_db(sinr(_slot(ch, idx), one, P_T, P_J, NOISE)) - ref[idx]) < 1e-9


def test_magnitude_scaling_invariance():
    rng = np.random.default_rng(7)
    ch = scenario_channels(rng, (4,), 40)
    theta = optimal_phases(ch, P_T, P_J, NOISE)
    for k in (1e3, 1e-3):
        scaled = {key: val * k for key, val in ch.items() if key in ("h_bu", "h_ju", "h_br", "h_jr")}
        scaled["h_ru"] = ch["h_ru"]
        th = optimal_phases(scaled, P_T, P_J, NOISE * k**2)
        np.testing.assert_allclose(_db(sinr(scaled, th, P_T, P_J, NOISE * k**2)), _db(sinr(ch, theta, P_T, P_J, NOISE)), atol=1e-9)
        np.testing.assert_allclose(np.angle(np.exp(1j * (th - theta))), 0.0, atol=1e-5)


def test_warm_start_shape_and_bad_inputs():
    rng = np.random.default_rng(8)
    ch = scenario_channels(rng, (3,), 20)
    theta = optimal_phases(ch, P_T, P_J, NOISE)
    again = optimal_phases(ch, P_T, P_J, NOISE, theta0=theta)
    assert np.all(_db(sinr(ch, again, P_T, P_J, NOISE)) >= _db(sinr(ch, theta, P_T, P_J, NOISE)) - 1e-9)
    with pytest.raises(RisjamError, match="solver"):
        optimal_phases(ch, P_T, P_J, NOISE, solver="cvx")
    with pytest.raises(RisjamError, match="theta0"):
        optimal_phases(ch, P_T, P_J, NOISE, theta0=np.zeros(5))
    with pytest.raises(RisjamError, match="h_ru"):
        optimal_phases({k: v for k, v in ch.items() if k != "h_ru"}, P_T, P_J, NOISE)


def test_best_phase_closed_form_matches_dense_search():
    from risjam.systems.dinkelbach_kernel import best_phase

    rng = np.random.default_rng(11)
    p1, q1 = _cn(rng, (200,)) * 2, _cn(rng, (200,)) * 2
    p0 = np.abs(p1) + rng.uniform(0, 1, 200)
    q0 = np.abs(q1) + 10.0 ** rng.uniform(-9, 0, 200)  # includes near-nulls of the denominator
    z, val = (np.array(x) for x in zip(*(best_phase(*args) for args in zip(p0, p1, q0, q1))))
    np.testing.assert_allclose(np.abs(z), 1.0, rtol=1e-12)
    # the denominator can be 1e-9 of its terms, so recomputing it in another order costs ~1e-16/1e-9 relative
    np.testing.assert_allclose(val, (p0 + np.real(p1 * z)) / (q0 + np.real(q1 * z)), rtol=1e-6)
    phi = np.linspace(-np.pi, np.pi, 20001)
    e = np.exp(1j * phi)
    dense = (p0[:, None] + np.real(p1[:, None] * e)) / (q0[:, None] + np.real(q1[:, None] * e))
    assert np.all(val >= dense.max(1) * (1 - 1e-12))


@pytest.mark.numeric
def test_optimum_lies_in_stationary_family():
    """At the returned optimum v_n = e^{j arg alpha} exp(j angle(conj(a_n) - w conj(b_n))), w = lambda beta / alpha."""
    from risjam.systems.dinkelbach import _normalise, family_point

    rng = np.random.default_rng(12)
    for n in (20, 100):
        ch = scenario_channels(rng, (8,), n)
        res = dinkelbach(ch, P_T, P_J, NOISE)
        pr = _normalise(ch, P_T, P_J, NOISE)
        v = np.exp(1j * res.theta)
        al = pr.c + np.sum(pr.a * v, -1)
        be = pr.d + np.sum(pr.b * v, -1)
        lam = abs(al) ** 2 / (abs(be) ** 2 + pr.s)
        w = lam * be / al
        fam = np.exp(1j * np.angle(al))[:, None] * np.exp(1j * np.angle(np.conj(pr.a) - w[:, None] * np.conj(pr.b)))
        # at most two "reversed" entries at a local maximum; 1e-3 rad: w = lambda beta/alpha is ill-conditioned on the
        # flat top of a 90 dB jammer null, where the SINR is already exact to 1e-7 dB
        mismatch = np.abs(np.angle(fam / v)) > 1e-3
        assert np.all(mismatch.sum(-1) <= 2)
        fv, fval = family_point(pr, w[:, None])
        ok = _db(res.sinr) < 60  # away from a sharp jammer null the best phi of the family recovers the optimum
        np.testing.assert_allclose(fval[ok, 0], lam[ok], rtol=1e-6)
        # and never beats it, to the rounding of lambda: |beta|^2 + s sums terms up to (|d| + sum|b_n|)^2, so its
        # relative error is ~ kappa eps with kappa = (|d| + sum|b_n|)^2 / (|beta|^2 + s) -- ~1 off a null, 2.6e9 on
        # the 91 dB null of this draw, whose excess here is 2.1e-8 (kappa eps = 5.8e-7) and depends on the CPU's SIMD
        kappa = (np.abs(pr.d) + np.abs(pr.b).sum(-1)) ** 2 / (abs(be) ** 2 + pr.s)
        assert np.all(fval[:, 0] <= lam * (1 + 1e-9 + 4 * kappa * np.finfo(float).eps))


def test_warm_start_along_trajectory_matches_cold():
    rng = np.random.default_rng(13)
    base = scenario_channels(rng, (1,), 40)
    drift = scenario_channels(rng, (1,), 40)
    theta, steps = None, 12
    for k in range(steps):  # channels rotate slowly, as along a UAV trajectory
        t = 0.02 * k
        ch = {key: np.cos(t) * base[key][0] + np.sin(t) * drift[key][0] for key in base}
        warm = dinkelbach(ch, P_T, P_J, NOISE, theta0=theta)
        cold = dinkelbach(ch, P_T, P_J, NOISE)
        assert _db(warm.sinr) >= _db(cold.sinr) - 1e-6
        theta = warm.theta


def test_jammer_null_ridge_matches_reference():
    """Next to the RIS the jammer can be nulled (85-110 dB SINR on a ridge of width ~sqrt(sigma^2)): the batched
    solver must reach pymanopt's optimum there too, and be a local maximum that pymanopt cannot improve."""
    rng = np.random.default_rng(21)
    ch = scenario_channels(rng, (300,), 40, ris_gain=5.0)
    fast = dinkelbach(ch, P_T, P_J, NOISE)
    ridge = np.flatnonzero(_db(fast.sinr) > 80)
    assert ridge.size >= 8  # the draw does contain ridge slots
    # every start converged rather than being cut off by the step cap (a first-order crawl along the ridge takes
    # 60-200 steps for the winning start alone, and still lags by up to 1e-3 dB when cut off)
    assert fast.lambdas.shape[0] - 1 < 200
    assert np.all(fast.iterations[ridge] < 100)
    sub = _slot(ch, ridge[:12])
    ref = dinkelbach(sub, P_T, P_J, NOISE, solver="pymanopt")
    mine = _db(fast.sinr[ridge[:12]])
    assert np.all(mine >= _db(ref.sinr) - 1e-3)
    polished = dinkelbach(sub, P_T, P_J, NOISE, solver="pymanopt", theta0=fast.theta[ridge[:12]])
    assert np.all(_db(polished.sinr) <= mine + 1e-6)


def _hessian_parts(rng: np.random.Generator, n: int):
    dg = rng.normal(size=n) * 3
    u = rng.normal(size=(n, 4))
    cm = np.array([2.0, 2.0, -2.0 * 7.5, -2.0 * 7.5])
    return dg, u, cm, np.diag(dg) + (u * cm) @ u.T


def test_kernel_linear_algebra_against_dense():
    """The O(N) Woodbury solve, inertia count and top eigenvector against dense numpy linear algebra."""
    from risjam.systems import dinkelbach_kernel as kern

    rng = np.random.default_rng(22)
    for n in (5, 20, 60):
        for _ in range(5):
            dg, u, cm, h = _hessian_parts(rng, n)
            r = rng.normal(size=n)
            out = np.empty(n)
            kern._woodbury(dg, u, cm, r, out, np.empty(n))
            np.testing.assert_allclose(out, np.linalg.solve(h, r), rtol=1e-8, atol=1e-10)
            ev, vec = np.linalg.eigh(h)
            assert kern._n_positive(dg, u, cm) == int(np.sum(ev > 0))
            if ev[-1] > 0:
                e = np.empty(n)
                assert kern._top_eigvec(dg, u, cm, float(np.abs(ev).max() * 2), e)
                cos = abs(e @ vec[:, -1]) / np.linalg.norm(e)
                assert cos > 1 - 1e-6


def test_null_projection_reaches_target():
    """Gauss-Newton projection onto beta = target: exact to rounding for a reachable target, step at most pi/2."""
    from risjam.systems import dinkelbach_kernel as kern

    rng = np.random.default_rng(23)
    n = 30
    b = _cn(rng, (n,)) / n
    v = np.exp(1j * rng.uniform(-np.pi, np.pi, n))
    d = -np.sum(b * v) + 0.01 * _cn(rng, ())  # beta(v) = 0.01 scale: near the null
    for target in (0j, 0.003 + 0.002j):
        out = np.empty(n, complex)
        kern._null_jammer(b, d, target, v, out, np.empty(n), 6)
        np.testing.assert_allclose(np.abs(out), 1.0, rtol=1e-13)
        assert abs(d + np.sum(b * out) - target) < 1e-12
        assert np.max(np.abs(np.angle(out / v))) < np.pi / 2


def test_normalised_problem_is_the_sinr():
    """gamma of the normalised problem times its scale equals eq. (snrsnr) evaluated on the raw channels."""
    from risjam.systems.dinkelbach import _normalise

    rng = np.random.default_rng(24)
    ch = scenario_channels(rng, (4, 3), 16)
    th = rng.uniform(-np.pi, np.pi, (4, 3, 16))
    for p_j in (P_J, 0.0):
        pr = _normalise(ch, P_T, p_j, NOISE)
        v = np.exp(1j * th.reshape(-1, 16))
        gam = abs(pr.c + np.sum(pr.a * v, -1)) ** 2 / (abs(pr.d + np.sum(pr.b * v, -1)) ** 2 + pr.s)
        np.testing.assert_allclose((gam * pr.ratio_scale).reshape(4, 3), _direct_sinr(ch, th, p_j=p_j), rtol=1e-10)
        assert np.all(gam <= 1 / pr.s + 1e-12)  # O(1) magnitudes: |alpha| <= 1 after scaling
