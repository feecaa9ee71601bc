"""Channels (Sec. II-C) and SINR / rate / reward (Sec. III, IV) against naive loops written here from the paper.

Every reference below is a per-element Python loop or a closed form; nothing is compared with the code under test.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from risjam.scenario import load_scenario
from risjam.sim import channels as ch
from risjam.sim.batch import BatchSim

SETTINGS = settings(max_examples=120, deadline=None)
SC20 = load_scenario()
SC40 = load_scenario({"N": 40})


# --- naive references from the paper -----------------------------------------------------------------------------

def naive_sinr(h_bu, h_ju, h_br, h_jr, h_ru, theta, p_t, p_j, noise):
    """eq. (snrsnr): P_t |h_BU + h_RU^H Θ h_BR|² / (P_J |h_JU + h_RU^H Θ h_JR|² + σ²), one element at a time."""
    sig = complex(h_bu)
    jam = complex(h_ju)
    for n in range(len(theta)):
        c = complex(h_ru[n]).conjugate() * cmath.exp(1j * float(theta[n]))
        sig += c * complex(h_br[n])
        jam += c * complex(h_jr[n])
    return p_t * abs(sig) ** 2 / (p_j * abs(jam) ** 2 + noise)


def naive_ura(phi_x, phi_y, n_x, n_y, d_over_lambda):
    """[1, ..., e^{-j2π(d/λ)(N_x-1)φ_x}] ⊗ [1, ..., e^{-j2π(d/λ)(N_y-1)φ_y}], element n = n_x N_y + n_y."""
    out = [0j] * (n_x * n_y)
    for ix in range(n_x):
        for iy in range(n_y):
            out[ix * n_y + iy] = cmath.exp(-2j * math.pi * d_over_lambda * ix * phi_x) * \
                cmath.exp(-2j * math.pi * d_over_lambda * iy * phi_y)
    return np.array(out)


def norm3(v):
    return math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)


def naive_h_ru(q, sc):
    rel = [float(q[i]) - float(sc.q_ris[i]) for i in range(3)]
    d = norm3(rel)
    a = naive_ura(rel[0] / d, rel[1] / d, sc.n_x, sc.n_y, 0.5)
    return math.sqrt(sc.rho * d ** -2) * a


def beta_t(q, sc):
    """ξ1 exp(ξ2 arcsin(z_t / d_BU^t)), q_B = 0."""
    return sc.xi1 * math.exp(sc.xi2 * math.asin(float(q[2]) / norm3(q)))


def rollout(sc, keys, n_steps, seed, phase_solver=None):
    sim = BatchSim(sc, phase_solver=phase_solver)
    sim.reset(keys)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_steps):
        out.append(sim.step(rng.uniform(-1, 1, (len(keys), sim.action_dim))))
    return out


positions = st.tuples(st.floats(-400, 400), st.floats(-400, 400), st.floats(1, 200)).map(np.array)


# --- SINR ----------------------------------------------------------------------------------------------------------

@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 48), log_scale=st.floats(-12, 0),
       p_j=st.floats(0.0, 10.0))
def test_sinr_matches_naive_loop_random_channels(seed, n, log_scale, p_j):
    rng = np.random.default_rng(seed)
    b = 3
    cn = lambda *s: (rng.standard_normal(s) + 1j * rng.standard_normal(s)) * 10 ** log_scale  # noqa: E731
    chans = {"h_bu": cn(b), "h_ju": cn(b), "h_br": cn(b, n), "h_jr": cn(b, n), "h_ru": cn(b, n)}
    theta = rng.uniform(-np.pi, np.pi, (b, n))
    p_t, noise = 1.0, 10 ** -19.9
    got = ch.sinr(chans, theta, p_t, p_j, noise)
    assert got.shape == (b,)
    for i in range(b):
        ref = naive_sinr(chans["h_bu"][i], chans["h_ju"][i], chans["h_br"][i], chans["h_jr"][i], chans["h_ru"][i],
                         theta[i], p_t, p_j, noise)
        assert math.isclose(got[i], ref, rel_tol=1e-9), (got[i], ref)
    np.testing.assert_allclose(ch.rate(got), [math.log2(1 + g) for g in got], rtol=1e-12)


@pytest.mark.parametrize("sc", [SC20, SC40, SC20.replace(ris=False), SC20.replace(zeta=3.0, p_jam_dbm=40.0)],
                         ids=["N20", "N40", "noris", "zeta3_pj40"])
def test_batch_sinr_rate_reward_from_channels(sc):
    keys = [11, 12, 13]
    steps = rollout(sc, keys, 40, seed=5)
    q_prev = np.tile(sc.q_start, (len(keys), 1))
    for res in steps:
        n = res.theta.shape[1]
        assert n == (sc.n_elements if sc.ris else 0)
        for i in range(len(keys)):
            c = {k: v[i] for k, v in res.channels.items()}
            g = naive_sinr(c["h_bu"], c["h_ju"], c["h_br"], c["h_jr"], c["h_ru"], res.theta[i],
                           sc.p_bs_w, sc.p_jam_w, sc.noise_w)
            assert math.isclose(res.sinr[i], g, rel_tol=1e-9)
            r = math.log2(1 + g)
            assert math.isclose(res.rate[i], r, rel_tol=1e-9, abs_tol=1e-12)
            d_prev = norm3(q_prev[i] - sc.q_goal)
            d_now = norm3(res.position[i] - sc.q_goal)
            assert math.isclose(res.distance[i], d_now, rel_tol=1e-12)
            assert math.isclose(res.reward[i], r + sc.zeta * (d_prev - d_now), rel_tol=1e-9, abs_tol=1e-9)
        q_prev = res.position


def test_theta_is_pi_times_action_wrapped():
    sim = BatchSim(SC20)
    sim.reset([1, 2])
    a = np.random.default_rng(0).uniform(-1, 1, (2, sim.action_dim))
    a[0, :4] = [-1.0, 1.0, 0.0, 0.5]
    res = sim.step(a)
    assert np.all(res.theta >= -np.pi) and np.all(res.theta < np.pi)
    for i in range(2):
        for n in range(20):
            assert abs(cmath.exp(1j * res.theta[i, n]) - cmath.exp(1j * math.pi * a[i, n])) < 1e-12


# --- channel structure ----------------------------------------------------------------------------------------------

@SETTINGS
@given(q=positions, big=st.booleans())
def test_ris_uav_link_structure(q, big):
    sc = SC40 if big else SC20
    if norm3(q - sc.q_ris) < 1.0:
        return
    h = ch.ris_uav_link(q[None, :], sc)[0]
    assert h.shape == (sc.n_elements,)
    rel = q - sc.q_ris
    d = norm3(rel)
    phi_x, phi_y = rel[0] / d, rel[1] / d
    step_y = cmath.exp(-2j * math.pi * 0.5 * phi_y)
    step_x = cmath.exp(-2j * math.pi * 0.5 * phi_x)
    for n in range(sc.n_elements):
        assert math.isclose(abs(h[n]) ** 2, sc.rho * d ** -2, rel_tol=1e-12)
        if n % sc.n_y != sc.n_y - 1:  # n -> n+1 within a column (along y)
            assert abs(h[n + 1] / h[n] - step_y) < 1e-9
        if n + sc.n_y < sc.n_elements:  # n -> n + N_y (along x)
            assert abs(h[n + sc.n_y] / h[n] - step_x) < 1e-9
    assert abs(h[0] - math.sqrt(sc.rho) / d) < 1e-12 * math.sqrt(sc.rho) / d  # first element: phase 0
    np.testing.assert_allclose(h, naive_h_ru(q, sc), rtol=1e-10, atol=0)


def test_batch_channel_structure_along_rollout():
    sc = SC20
    for res in rollout(sc, [3, 4], 60, seed=9):
        for i in range(2):
            q = res.position[i]
            np.testing.assert_allclose(res.channels["h_ru"][i], naive_h_ru(q, sc), rtol=1e-10, atol=0)
            assert np.all(np.abs(np.abs(res.channels["h_ru"][i]) ** 2 / (sc.rho * norm3(q - sc.q_ris) ** -2) - 1)
                          < 1e-12)


def test_ris_los_responses_by_hand():
    for sc in (SC20, SC40):
        d_br = norm3(sc.q_ris)  # q_B = 0: φ_BR = q_R / d_BR
        jr = sc.q_jammer - sc.q_ris
        d_jr = norm3(jr)
        ref_br = naive_ura(sc.q_ris[0] / d_br, sc.q_ris[1] / d_br, sc.n_x, sc.n_y, 0.5)
        ref_jr = naive_ura(jr[0] / d_jr, jr[1] / d_jr, sc.n_x, sc.n_y, 0.5)
        a_br, a_jr = ch.ris_los_responses(sc)
        np.testing.assert_allclose(a_br, ref_br, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a_jr, ref_jr, rtol=0, atol=1e-12)


def test_ris_incident_links_are_pathloss_times_rician_mix():
    sc = SC20
    rng = np.random.default_rng(1)
    w_br = rng.standard_normal((2, 20)) + 1j * rng.standard_normal((2, 20))
    w_jr = rng.standard_normal((2, 20)) + 1j * rng.standard_normal((2, 20))
    h_br, h_jr = ch.ris_incident_links(sc, w_br, w_jr)
    b = 10 ** 0.3
    d_br, d_jr = norm3(sc.q_ris), norm3(sc.q_jammer - sc.q_ris)
    los_br = naive_ura(50 / d_br, 50 / d_br, 5, 4, 0.5)
    los_jr = naive_ura(-75 / d_jr, -75 / d_jr, 5, 4, 0.5)
    for i in range(2):
        for n in range(20):
            e_br = math.sqrt(1e-3 * d_br ** -2.8) * (math.sqrt(b / (1 + b)) * los_br[n] + math.sqrt(1 / (1 + b)) * w_br[i, n])
            e_jr = math.sqrt(1e-3 * d_jr ** -2.8) * (math.sqrt(b / (1 + b)) * los_jr[n] + math.sqrt(1 / (1 + b)) * w_jr[i, n])
            assert abs(h_br[i, n] - e_br) <= 1e-12 * abs(e_br) + 1e-20
            assert abs(h_jr[i, n] - e_jr) <= 1e-12 * abs(e_jr) + 1e-20


@SETTINGS
@given(q=positions, seed=st.integers(0, 2**32 - 1))
def test_direct_links_rician_structure(q, seed):
    """h = sqrt(ρ d^-κ1)(sqrt(β_t/(1+β_t)) g + sqrt(1/(1+β_t)) w) with |g| = 1, for any LoS phase g."""
    sc = SC20
    rng = np.random.default_rng(seed)
    w = rng.standard_normal(2) + 1j * rng.standard_normal(2)
    qq = q[None, :]
    h0_bu, h0_ju = ch.direct_links(qq, sc, np.zeros(1, complex), np.zeros(1, complex))
    h_bu, h_ju = ch.direct_links(qq, sc, w[:1], w[1:])
    b = beta_t(q, sc)
    for h0, h, d, wi in ((h0_bu[0], h_bu[0], norm3(q), w[0]), (h0_ju[0], h_ju[0], norm3(q - sc.q_jammer), w[1])):
        pl = math.sqrt(1e-3 * d ** -3.5)
        assert math.isclose(abs(h0), pl * math.sqrt(b / (1 + b)), rel_tol=1e-9)  # LoS part, |g| = 1
        assert abs((h - h0) - pl * math.sqrt(1 / (1 + b)) * wi) <= 1e-9 * pl * (abs(wi) + 1e-3)


@pytest.mark.parametrize("sc", [SC20, SC40], ids=["N20", "N40"])
def test_aligned_phases_give_coherent_gain(sc):
    """θ_n = -∠(conj(h_RU,n) h_BR,n) + ∠h_BU makes |h_BU + h_RU^H Θ h_BR| = |h_BU| + Σ|h_RU,n h_BR,n|."""

    def align(chans, theta_prev):
        out = np.empty_like(theta_prev)
        for i in range(theta_prev.shape[0]):
            for n in range(theta_prev.shape[1]):
                c = complex(chans["h_ru"][i, n]).conjugate() * complex(chans["h_br"][i, n])
                out[i, n] = -cmath.phase(c) + cmath.phase(complex(chans["h_bu"][i]))
        return out

    for res in rollout(sc, [21, 22], 15, seed=3, phase_solver=align):
        for i in range(2):
            c = {k: v[i] for k, v in res.channels.items()}
            amp = abs(c["h_bu"]) + sum(abs(c["h_ru"][n] * c["h_br"][n]) for n in range(sc.n_elements))
            jam = complex(c["h_ju"]) + sum(complex(c["h_ru"][n]).conjugate() * cmath.exp(1j * res.theta[i, n])
                                           * complex(c["h_jr"][n]) for n in range(sc.n_elements))
            ref = sc.p_bs_w * amp ** 2 / (sc.p_jam_w * abs(jam) ** 2 + sc.noise_w)
            assert math.isclose(res.sinr[i], ref, rel_tol=1e-9)
            # and no phase choice beats it (spot check with random phases)
            rnd = np.random.default_rng(i).uniform(-np.pi, np.pi, sc.n_elements)
            sig_rnd = abs(complex(c["h_bu"]) + sum(complex(c["h_ru"][n]).conjugate() * cmath.exp(1j * rnd[n])
                                                   * complex(c["h_br"][n]) for n in range(sc.n_elements)))
            assert sig_rnd <= amp * (1 + 1e-12)


def test_no_ris_sinr_is_direct_link_only():
    sc = SC20.replace(ris=False)
    for res in rollout(sc, [1, 2], 20, seed=2):
        assert res.theta.shape == (2, 0)
        for i in range(2):
            g = sc.p_bs_w * abs(res.channels["h_bu"][i]) ** 2 / (
                sc.p_jam_w * abs(res.channels["h_ju"][i]) ** 2 + sc.noise_w)
            assert math.isclose(res.sinr[i], g, rel_tol=1e-9)


# --- fading statistics (Monte Carlo) --------------------------------------------------------------------------------

def _cscg(rng, n):
    return (rng.standard_normal(n) + 1j * rng.standard_normal(n)) / math.sqrt(2)


def _k_factor(samples):
    m = samples.mean()
    v = np.mean(np.abs(samples - m) ** 2)
    return abs(m) ** 2 / v


def _k_tol(k, n, sigmas=5.0):
    return sigmas * math.sqrt(2 / (n * k) + 1 / n)


@pytest.mark.parametrize("q", [[-200.0, -100.0, 5.0], [100.0, 60.0, 50.0], [30.0, -20.0, 20.0], [-50.0, 0.0, 1.0]])
def test_direct_link_power_and_k_factor(q):
    sc = SC20
    n = 40000
    rng = np.random.default_rng(42)
    qq = np.tile(np.array(q), (n, 1))
    h_bu, h_ju = ch.direct_links(qq, sc, _cscg(rng, n), _cscg(rng, n))
    d_bu, d_ju = norm3(q), norm3(np.array(q) - sc.q_jammer)
    b = beta_t(q, sc)
    for h, d in ((h_bu, d_bu), (h_ju, d_ju)):
        p = np.mean(np.abs(h) ** 2) / (1e-3 * d ** -3.5)
        assert abs(p - 1) < 5 / math.sqrt(n), p
        k = _k_factor(h)
        assert abs(k / b - 1) < _k_tol(b, n), (k, b)
        # moment method: K from E|h|² and E|h|⁴ (for Rician: E|h|⁴/E²|h|² = (2 + 4K + K²)/(1+K)² ... solve)
        m2, m4 = np.mean(np.abs(h) ** 2), np.mean(np.abs(h) ** 4)
        r = m4 / m2 ** 2  # = 2 - K²/(1+K)²  ->  K = sqrt(2-r) / (1 - sqrt(2-r))
        s = math.sqrt(max(2 - r, 0.0))
        k_mom = s / (1 - s)
        assert abs(k_mom / b - 1) < 0.25, (k_mom, b)  # higher-order estimator, looser


def test_ris_incident_power_and_k_factor_per_element():
    sc = SC20
    n = 20000
    rng = np.random.default_rng(7)
    w_br = _cscg(rng, n * 20).reshape(n, 20)
    w_jr = _cscg(rng, n * 20).reshape(n, 20)
    h_br, h_jr = ch.ris_incident_links(sc, w_br, w_jr)
    b = 10 ** 0.3
    for h, d in ((h_br, norm3(sc.q_ris)), (h_jr, norm3(sc.q_jammer - sc.q_ris))):
        scale = 1e-3 * d ** -2.8
        p = np.mean(np.abs(h) ** 2, axis=0) / scale
        assert np.all(np.abs(p - 1) < 5 / math.sqrt(n)), p
        ks = np.array([_k_factor(h[:, e]) for e in range(20)])
        assert np.all(np.abs(ks / b - 1) < _k_tol(b, n)), ks
        assert abs(ks.mean() / b - 1) < _k_tol(b, 20 * n)


@pytest.mark.parametrize("ris_fading", ["slot", "episode"])
def test_batchsim_fading_statistics(ris_fading):
    """Through BatchSim's own random streams: 400 episodes x 100 slots, same actions -> same trajectory.

    With ``ris_fading = "episode"`` h_BR, h_JR must be constant within an episode, so their statistics rest on the
    400 episodes only.
    """
    sc = SC20.replace(ris_fading=ris_fading)
    n_ep, n_t = 400, 100
    sim = BatchSim(sc)
    sim.reset(list(range(1000, 1000 + n_ep)))
    a = np.zeros((n_ep, sim.action_dim))
    a[:, -3:] = [0.3, 0.2, 0.1]
    g_bu, g_ju, g_br, g_jr, b_t = [], [], [], [], []
    for _ in range(n_t):
        res = sim.step(a)
        q = res.position
        assert np.all(q == q[0])  # deterministic trajectory shared by all episodes
        q0 = q[0]
        g_bu.append(res.channels["h_bu"] / math.sqrt(1e-3 * norm3(q0) ** -3.5))
        g_ju.append(res.channels["h_ju"] / math.sqrt(1e-3 * norm3(q0 - sc.q_jammer) ** -3.5))
        g_br.append(res.channels["h_br"] / math.sqrt(1e-3 * norm3(sc.q_ris) ** -2.8))
        g_jr.append(res.channels["h_jr"] / math.sqrt(1e-3 * norm3(sc.q_jammer - sc.q_ris) ** -2.8))
        b_t.append(beta_t(q0, sc))
    g_bu, g_ju, g_br, g_jr, b_t = map(np.array, (g_bu, g_ju, g_br, g_jr, b_t))  # (T, B[, N])
    n_all = n_ep * n_t
    for g in (g_bu, g_ju):
        assert abs(np.mean(np.abs(g) ** 2) - 1) < 5 / math.sqrt(n_all)
        m = g.mean(axis=1)  # per slot LoS estimate
        resid = (g - m[:, None]) * np.sqrt(1 + b_t)[:, None]  # should be CN(0, 1)
        var = np.mean(np.abs(resid) ** 2) * n_ep / (n_ep - 1)
        assert abs(var - 1) < 5 / math.sqrt(n_all)
        los = np.mean(np.abs(m) ** 2 * (1 + b_t) / b_t)  # ≈ 1 (+ 1/(n_ep β) bias)
        assert abs(los - 1 - np.mean(1 / (n_ep * b_t))) < 5 * math.sqrt(2 / (n_all * b_t.min()))
        assert abs(np.mean(resid ** 2)) < 5 / math.sqrt(n_all)  # circular: pseudo-variance 0
    b = 10 ** 0.3
    n_ris = n_all
    if ris_fading == "episode":
        assert np.all(g_br == g_br[:1]) and np.all(g_jr == g_jr[:1])
        g_br, g_jr, n_ris = g_br[:1], g_jr[:1], n_ep
    else:
        assert not np.all(g_br == g_br[:1])
    for g in (g_br, g_jr):
        flat = g.reshape(-1, 20)
        assert np.all(np.abs(np.mean(np.abs(flat) ** 2, axis=0) - 1) < 5 / math.sqrt(n_ris))
        ks = np.array([_k_factor(flat[:, e]) for e in range(20)])
        assert np.all(np.abs(ks / b - 1) < _k_tol(b, n_ris)), ks
        resid = flat - flat.mean(axis=0)
        assert np.all(np.abs(np.mean(resid ** 2, axis=0)) < 5 / math.sqrt(n_ris) / (1 + b) * 1.5)
    # the NLoS draws of the four links are mutually uncorrelated
    r_bu = (g_bu - g_bu.mean(axis=1, keepdims=True)).ravel()
    r_ju = (g_ju - g_ju.mean(axis=1, keepdims=True)).ravel()
    rho_corr = abs(np.mean(r_bu * np.conj(r_ju))) / math.sqrt(np.mean(np.abs(r_bu) ** 2) * np.mean(np.abs(r_ju) ** 2))
    assert rho_corr < 5 / math.sqrt(n_all)
