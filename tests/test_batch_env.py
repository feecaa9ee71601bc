"""Determinism of BatchSim, equivalence with the Gymnasium env, the env's API, and float32 observations."""

from __future__ import annotations

import cmath
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import risjam  # noqa: F401  (registers risjam/RisUav-v0)
from risjam.scenario import load_scenario
from risjam.sim.batch import BatchSim

ENV_ID = "risjam/RisUav-v0"
SC = load_scenario()
CH_KEYS = ("h_bu", "h_ju", "h_br", "h_jr", "h_ru")


def naive_sinr(c, theta, sc):
    sig, jam = complex(c["h_bu"]), complex(c["h_ju"])
    for n in range(len(theta)):
        k = complex(c["h_ru"][n]).conjugate() * cmath.exp(1j * float(theta[n]))
        sig += k * complex(c["h_br"][n])
        jam += k * complex(c["h_jr"][n])
    return sc.p_bs_w * abs(sig) ** 2 / (sc.p_jam_w * abs(jam) ** 2 + sc.noise_w)


def batch_rollout(sc, keys, actions):
    """actions: (T, B, action_dim). Returns the initial obs and the list of StepResults."""
    sim = BatchSim(sc)
    obs0 = sim.reset(keys)
    return obs0, [sim.step(a) for a in actions]


# --- determinism -----------------------------------------------------------------------------------------------

def test_same_keys_same_everything():
    keys = [5, 6, (7, 1), 8]
    acts = np.random.default_rng(0).uniform(-1, 1, (80, 4, SC.n_elements + 3))
    o1, r1 = batch_rollout(SC, keys, acts)
    o2, r2 = batch_rollout(SC, keys, acts)
    np.testing.assert_array_equal(o1, o2)
    for a, b in zip(r1, r2):
        for f in ("obs", "reward", "sinr", "rate", "position", "velocity", "acceleration", "theta"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        for k in CH_KEYS:
            np.testing.assert_array_equal(a.channels[k], b.channels[k])


def test_different_keys_different_fading():
    acts = np.zeros((5, 2, SC.n_elements + 3))
    _, r = batch_rollout(SC, [1, 2], acts)
    assert r[0].channels["h_bu"][0] != r[0].channels["h_bu"][1]
    np.testing.assert_array_equal(r[0].position[0], r[0].position[1])  # same actions -> same path


@pytest.mark.parametrize("index", [0, 17, 63])
def test_episode_depends_only_on_its_key(index):
    """B = 1 vs B = 64 with the key at different batch indices (and different neighbours / actions)."""
    key = 12345
    t = 150
    rng = np.random.default_rng(index)
    acts = rng.uniform(-1, 1, (t, 64, SC.n_elements + 3))
    keys = [int(k) for k in rng.integers(0, 2**31, 64)]
    keys[index] = key
    _, big = batch_rollout(SC, keys, acts)
    _, one = batch_rollout(SC, [key], acts[:, index:index + 1])
    for a, b in zip(big, one):
        for f in ("reward", "sinr", "position", "velocity", "acceleration", "theta"):
            np.testing.assert_array_equal(getattr(a, f)[index], getattr(b, f)[0])
        for k in CH_KEYS:
            np.testing.assert_array_equal(a.channels[k][index], b.channels[k][0])


def test_batch64_equals_64_gymnasium_runs_full_episode():
    b, t = 64, SC.n_steps
    rng = np.random.default_rng(2024)
    keys = [int(k) for k in rng.integers(0, 2**62, b)]
    acts = rng.uniform(-1, 1, (t, b, SC.n_elements + 3)).astype(np.float32)
    obs0, res = batch_rollout(SC, keys, acts)
    env = gym.make(ENV_ID)
    n = SC.n_elements
    e_obs = np.empty((t, b, 7), np.float32)
    e_r, e_sinr, e_rate = (np.empty((t, b)) for _ in range(3))
    e_pos, e_vel, e_acc = (np.empty((t, b, 3)) for _ in range(3))
    e_theta = np.empty((t, b, n))
    e_ch = {c: np.empty((t, b) + ((n,) if c in ("h_br", "h_jr", "h_ru") else ()), complex) for c in CH_KEYS}
    for i, k in enumerate(keys):
        obs, _ = env.reset(seed=k)
        np.testing.assert_array_equal(obs, obs0[i])
        for s in range(t):
            obs, r, term, trunc, info = env.step(acts[s, i])
            assert not term and trunc == (s == t - 1)
            e_obs[s, i], e_r[s, i], e_sinr[s, i], e_rate[s, i] = obs, r, info["sinr"], info["rate"]
            e_pos[s, i], e_vel[s, i], e_acc[s, i] = info["position"], info["velocity"], info["acceleration"]
            e_theta[s, i] = info["theta"]
            for c in CH_KEYS:
                e_ch[c][s, i] = info["channels"][c]
    stack = lambda f: np.stack([getattr(x, f) for x in res])  # noqa: E731
    for f, arr in (("obs", e_obs), ("reward", e_r), ("sinr", e_sinr), ("rate", e_rate), ("position", e_pos),
                   ("velocity", e_vel), ("acceleration", e_acc), ("theta", e_theta)):
        np.testing.assert_array_equal(arr, stack(f), err_msg=f)
    for c in CH_KEYS:
        np.testing.assert_array_equal(e_ch[c], np.stack([x.channels[c] for x in res]), err_msg=c)
    env.close()


# --- Gymnasium API -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kw", [{}, {"N": 40}, {"ris": False}], ids=["N20", "N40", "noris"])
def test_check_env(kw):
    env = gym.make(ENV_ID, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # check_env warnings are failures too
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("kw,n", [({}, 20), ({"N": 40}, 40), ({"ris": False}, 0)], ids=["N20", "N40", "noris"])
def test_spaces_and_scenario(kw, n):
    env = gym.make(ENV_ID, **kw)
    assert env.action_space.shape == (n + 3,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    assert env.observation_space.shape == (7,) and env.observation_space.dtype == np.float32
    sc = env.unwrapped.scenario
    assert sc.n_elements == (n if n else 20) and sc.ris == (n > 0)
    env.close()


@pytest.mark.parametrize("kw", [{}, {"N": 40}, {"ris": False}], ids=["N20", "N40", "noris"])
def test_info_and_truncation(kw):
    env = gym.make(ENV_ID, **kw)
    sc = env.unwrapped.scenario
    n = sc.n_elements if sc.ris else 0
    obs, _ = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (7,) and np.all(np.isfinite(obs))
    env.action_space.seed(3)
    q_prev = sc.q_start.copy()
    for s in range(sc.n_steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert set(info) >= {"position", "velocity", "acceleration", "theta", "sinr", "rate", "distance_to_goal",
                             "channels"}
        c = info["channels"]
        assert set(c) >= {"h_bu", "h_ju", "h_br", "h_jr", "h_ru"}
        assert np.ndim(c["h_bu"]) == 0 and np.ndim(c["h_ju"]) == 0
        for k in ("h_br", "h_jr", "h_ru"):
            assert np.shape(c[k]) == (n,)
        assert np.shape(info["theta"]) == (n,)
        g = naive_sinr(c, info["theta"], sc)
        if not sc.ris:
            g_direct = sc.p_bs_w * abs(c["h_bu"]) ** 2 / (sc.p_jam_w * abs(c["h_ju"]) ** 2 + sc.noise_w)
            assert math.isclose(g, g_direct, rel_tol=1e-15)
        assert math.isclose(info["sinr"], g, rel_tol=1e-9)
        assert math.isclose(info["rate"], math.log2(1 + g), rel_tol=1e-9, abs_tol=1e-12)
        d = float(np.linalg.norm(info["position"] - sc.q_goal))
        assert math.isclose(info["distance_to_goal"], d, rel_tol=1e-12)
        d_prev = float(np.linalg.norm(q_prev - sc.q_goal))
        assert math.isclose(r, info["rate"] + sc.zeta * (d_prev - d), rel_tol=1e-9, abs_tol=1e-9)
        q_prev = np.array(info["position"], dtype=float)
        assert term is False
        assert trunc == (s == sc.n_steps - 1)
        assert obs.dtype == np.float32 and np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
    assert sc.n_steps == 300
    env.close()


@pytest.mark.parametrize("kw", [{}, {"ris": False}], ids=["N20", "noris"])
def test_reset_info_has_the_step_keys_for_the_initial_slot(kw):
    """reset's info: step's keys and shapes; initial state, zero acceleration, θ = 0, and the initial slot's channels,
    whose SINR (at θ = 0) is the one in the initial observation."""
    from risjam.sim.batch import POS_SCALE_M, observation
    from risjam.sim.channels import sinr

    env = gym.make(ENV_ID, **kw)
    sc = env.unwrapped.scenario
    n = sc.n_elements if sc.ris else 0
    obs, info0 = env.reset(seed=3)
    info1 = env.step(env.action_space.sample())[4]
    assert set(info0) == set(info1) and set(info0["channels"]) == set(info1["channels"])
    for k in info1:
        assert type(info0[k]) is type(info1[k]), k
        if k != "channels":
            assert np.shape(info0[k]) == np.shape(info1[k]), k
    for k in CH_KEYS:
        assert np.shape(info0["channels"][k]) == np.shape(info1["channels"][k]), k
    sim = BatchSim(sc)
    np.testing.assert_array_equal(sim.reset([3])[0], obs)
    np.testing.assert_array_equal(info0["position"], sim.q[0])
    np.testing.assert_array_equal(info0["velocity"], sim.v[0])
    np.testing.assert_array_equal(info0["acceleration"], np.zeros(3))
    np.testing.assert_array_equal(info0["theta"], np.zeros(n))
    c = {k: np.asarray(v)[None] for k, v in info0["channels"].items()}
    g = float(sinr(c, np.zeros((1, n)), sc.p_bs_w, sc.p_jam_w, sc.noise_w)[0])
    assert math.isclose(info0["sinr"], g, rel_tol=1e-12)
    assert math.isclose(info0["sinr"], naive_sinr(info0["channels"], info0["theta"], sc), rel_tol=1e-9)
    assert math.isclose(info0["rate"], math.log2(1 + g), rel_tol=1e-12)
    assert math.isclose(info0["distance_to_goal"], float(np.linalg.norm(info0["position"] - sc.q_goal)),
                        rel_tol=1e-12)
    expect = observation(info0["position"][None], info0["velocity"][None], np.array([info0["sinr"]]), sc)[0]
    np.testing.assert_array_equal(obs, expect)
    assert np.allclose(obs[:3] * POS_SCALE_M, info0["position"] - sc.q_goal)
    env.close()


def test_env_reset_seed_reproducible_and_unseeded_reset_works():
    env = gym.make(ENV_ID)
    a = np.zeros(23, np.float32)
    env.reset(seed=9)
    i1 = env.step(a)[4]
    env.reset(seed=9)
    i2 = env.step(a)[4]
    assert i1["channels"]["h_bu"] == i2["channels"]["h_bu"]
    env.reset()
    i3 = env.step(a)[4]
    assert np.isfinite(i3["sinr"])
    env.close()


# --- float32 -----------------------------------------------------------------------------------------------------

def test_observation_float32_agrees_with_float64_state():
    """obs = [(q - q_F)/100, V/V_max, clip(log10 γ, ±10)] as float32 of the float64 state (CONTRACTS.md)."""
    sc = SC
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, (300, 8, sc.n_elements + 3))
    _, res = batch_rollout(sc, list(range(8)), acts)
    for r in res:
        assert r.obs.dtype == np.float32 and np.all(np.isfinite(r.obs))
        for i in range(8):
            ref = [(r.position[i, k] - sc.q_goal[k]) / 100.0 for k in range(3)] + \
                  [r.velocity[i, k] / sc.v_max for k in range(3)] + \
                  [min(10.0, max(-10.0, math.log10(r.sinr[i])))]
            np.testing.assert_allclose(r.obs[i].astype(np.float64), ref, rtol=2e-7, atol=1e-7)
        assert r.reward.dtype == np.float64 and r.sinr.dtype == np.float64
        assert r.channels["h_ru"].dtype == np.complex128


def test_float32_actions_agree_with_float64_actions():
    """The env's action space is float32: feeding float32 actions must equal feeding the same values as float64."""
    rng = np.random.default_rng(4)
    acts = rng.uniform(-1, 1, (50, 2, SC.n_elements + 3)).astype(np.float32)
    _, r32 = batch_rollout(SC, [1, 2], acts)
    _, r64 = batch_rollout(SC, [1, 2], acts.astype(np.float64))
    for a, b in zip(r32, r64):
        np.testing.assert_array_equal(a.sinr, b.sinr)
        np.testing.assert_array_equal(a.position, b.position)


def test_direct_link_fading_is_common_to_every_system():
    """Per-link streams: Baseline 1 (no RIS), N = 20 and N = 40 see identical h_BU, h_JU for the same key and
    accelerations, slot for slot (also across the 64-slot refill), and the RIS links differ only where N does."""
    from risjam.scenario import load_scenario

    keys = [(0, 1), (3, 7), 11]
    rng = np.random.default_rng(5)
    acc = rng.uniform(-1, 1, (150, len(keys), 3))
    out = {}
    for name, sc in {"N0": load_scenario(ris=False), "N20": load_scenario(N=20), "N40": load_scenario(N=40),
                     "N20slot": load_scenario(N=20, ris_fading="slot")}.items():
        sim = BatchSim(sc)
        sim.reset(keys)
        h = []
        for t in range(150):
            a = np.zeros((len(keys), sim.action_dim))
            a[:, -3:] = acc[t]
            res = sim.step(a)
            h.append((res.channels["h_bu"], res.channels["h_ju"], res.position))
        out[name] = h
    for name in ("N20", "N40", "N20slot"):
        for (bu, ju, q), (bu0, ju0, q0) in zip(out[name], out["N0"]):
            np.testing.assert_array_equal(q, q0)
            np.testing.assert_array_equal(bu, bu0)
            np.testing.assert_array_equal(ju, ju0)
    assert not np.array_equal(out["N0"][0][0], out["N0"][1][0])  # and the fading does change from slot to slot


def test_episode_key_reaches_every_link():
    """Different keys give different draws on every link; the same key the same ones (batch position irrelevant)."""
    from risjam.scenario import load_scenario

    sim = BatchSim(load_scenario(ris_fading="slot"))
    sim.reset([1, 2, 1])
    res = sim.step(np.zeros((3, sim.action_dim)))
    for k in ("h_bu", "h_ju", "h_br", "h_jr"):
        assert not np.array_equal(res.channels[k][0], res.channels[k][1]), k
        np.testing.assert_array_equal(res.channels[k][0], res.channels[k][2])


# --- random streams ---------------------------------------------------------------------------------------------------
#: the documented stream ids (risjam.sim.batch's docstring): episode i's link L draws from
#: numpy.random.default_rng((*key_i, 0x5EED, id_L)); B-U, J-U, B-R, J-R fading in chunks of 64 slots
DOCUMENTED_IDS = {"start": 0, "bu": 1, "ju": 2, "br": 3, "jr": 4, "jammer": 5}


def _doc_cscg(key: tuple[int, ...], link: str, shape: tuple[int, ...]) -> np.ndarray:
    """CSCG(0, 1) draws of one link, recomputed from its documented id: standard normals, re/im interleaved, / sqrt 2."""
    z = np.random.default_rng((*key, 0x5EED, DOCUMENTED_IDS[link])).standard_normal((*shape, 2)) * math.sqrt(0.5)
    return z[..., 0] + 1j * z[..., 1]


@pytest.mark.parametrize("ris_fading", ["slot", "episode"])
def test_each_link_draws_from_its_documented_stream(ris_fading):
    """The start jitter and each link's fading are the draws of that link's documented stream id (70 slots: across
    a chunk boundary), so the links cannot silently trade streams (which would break the common random numbers
    across systems); a moving jammer's track comes from id 5."""
    from risjam.sim import channels as ch

    key, steps, chunk = (5, 2), 70, 64
    sc = load_scenario(ris_fading=ris_fading, N=10)
    n = sc.n_elements
    sim = BatchSim(sc)
    sim.reset([key])
    jitter = np.random.default_rng((*key, 0x5EED, 0)).uniform(-sc.start_jitter_m, sc.start_jitter_m, 3)
    np.testing.assert_array_equal(sim.q[0], sc.q_start + jitter)
    per_slot = {k: _doc_cscg(key, k, (2, chunk, w)) for k, w in (("bu", 1), ("ju", 1), ("br", n), ("jr", n))}
    held = {k: _doc_cscg(key, k, (n,)) for k in ("br", "jr")}
    acc = np.random.default_rng(3).uniform(-1, 1, (steps, 1, sim.action_dim))
    for t in range(1, steps + 1):
        res = sim.step(acc[t - 1])
        w = {k: d[t // chunk, t % chunk][None] for k, d in per_slot.items()}  # slot 0 is the reset's
        if ris_fading == "episode":
            w.update({k: d[None] for k, d in held.items()})
        expect = ch.channels_from_draws(res.position, sc, w)
        for k in CH_KEYS:
            np.testing.assert_allclose(res.channels[k], expect[k], rtol=1e-12, atol=0, err_msg=f"{k} slot {t}")
    moving = load_scenario(jammer_motion="patrol")
    sim = BatchSim(moving)
    sim.reset([key])
    track = ch.jammer_track(moving, [np.random.default_rng((*key, 0x5EED, 5))], moving.n_steps)[0]
    np.testing.assert_array_equal(sim.jammer_position[0], track[0])
