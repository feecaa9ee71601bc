"""Reference flights: straight to q_F within (1a)-(1f) and the floor, co-phasing with one slot of CSI delay, and the
three references flying the same path through the same fading (checked with arithmetic independent of the code)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from risjam.systems.references import (
    CoPhaseSolver,
    cophase,
    max_straight_distance,
    reachable,
    straight_policy,
)
from risjam.systems.untrained import reference_run
from risjam.errors import RisjamError
from risjam.protocol.evaluate import evaluate
from risjam.storage.rundir import is_complete, read_config, system_of
from risjam.systems.training import make_sim
from risjam.scenario import load_scenario, scenario_for_test
from risjam.sim.channels import sinr

DURATIONS = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)
KEYS = [(2**31 - 1, e) for e in range(3)]


def fly(algo: str, sc, keys=KEYS, slots: int | None = None):
    """Roll a reference out on BatchSim; per-slot arrays (T_w + 1, B, ...) of q, V, applied a (a[0] unused), theta,
    channels and rates."""
    sim = make_sim(algo, sc)
    policy = straight_policy(sc, with_phases=algo == "straight")
    obs = sim.reset(keys)
    q, v, a, theta, chans, rate = [sim.q.copy()], [sim.v.copy()], [np.zeros_like(sim.v)], [sim.theta], [
        sim.last_channels], [np.log2(1 + sim.last_sinr)]
    for _ in range(slots or sc.n_steps):
        res = sim.step(policy.act(obs[None])[0])
        obs = res.obs
        q.append(res.position), v.append(res.velocity), a.append(res.acceleration), theta.append(res.theta)
        chans.append(res.channels), rate.append(res.rate)
    return {"q": np.array(q), "v": np.array(v), "a": np.array(a), "theta": np.array(theta), "channels": chans,
            "rate": np.array(rate)}


def fastest_distance(sc) -> float:
    """Independent closed form: from 2 m/s along the line, accelerate at A_max/max|u_i| until V_max, then cruise."""
    u = (sc.q_goal - sc.q_start) / np.linalg.norm(sc.q_goal - sc.q_start)
    acc = sc.a_max / np.abs(u).max()
    t_acc = min(sc.horizon_s, (sc.v_max - sc.v_start_speed) / acc)
    return sc.v_start_speed * t_acc + acc * t_acc**2 / 2 + sc.v_max * (sc.horizon_s - t_acc)


@pytest.fixture(scope="module")
def base():
    return load_scenario()


@pytest.mark.parametrize("duration", DURATIONS)
def test_straight_flight_obeys_mobility_and_arrives_when_possible(base, duration):
    sc = scenario_for_test(base, duration)
    assert sc.n_steps == 300 and sc.delta == pytest.approx(duration / 300)  # the paper's test protocol
    f = fly("straight", sc)
    q, v, a, d = f["q"], f["v"], f["a"][1:], sc.delta
    # (1a), (1c): exact kinematics of the applied acceleration
    assert np.allclose(q[1:], q[:-1] + v[:-1] * d + a * d**2 / 2, atol=1e-9, rtol=0)
    assert np.allclose(v[1:], v[:-1] + a * d, atol=1e-12, rtol=0)
    assert np.abs(a).max() <= sc.a_max * (1 + 1e-9)  # (1d)
    speed = np.linalg.norm(v, axis=-1)
    assert speed.min() >= sc.v_min * (1 - 1e-9) and speed.max() <= sc.v_max * (1 + 1e-9)  # (1e)
    assert (np.abs(v[..., 2]) <= np.sin(np.radians(sc.pitch_max_deg)) * speed + 1e-12).all()  # (1f)
    assert q[..., 2].min() >= sc.z_min_m  # altitude floor
    # straight: every position on the line q_0 -> q_F, never past q_F
    u = (sc.q_goal - sc.q_start) / np.linalg.norm(sc.q_goal - sc.q_start)
    rel = q - sc.q_start
    along = rel @ u
    assert np.abs(rel - along[..., None] * u).max() < 1e-4  # float32 observations: micrometre corrections
    total = np.linalg.norm(sc.q_goal - sc.q_start)
    assert along.max() <= total + 1e-4
    final = np.linalg.norm(q[-1] - sc.q_goal, axis=-1)
    best = fastest_distance(sc)
    if best >= total + 1.0:  # (1b) reachable: arrive at T
        assert final.max() < 1e-3
        assert reachable(sc)
    else:  # out of reach: the fastest feasible straight flight, ending short by what physics forces
        assert final.min() > sc.goal_radius_m or not reachable(sc)
        assert final == pytest.approx(total - best, abs=0.5)
    assert max_straight_distance(sc) == pytest.approx(best, rel=1e-12)


def test_reachable_durations_of_the_default_scenario(base):
    """343 m from 2 m/s: reachable within the 10 m goal radius from T ~ 16.2 s on; of the paper's grid T >= 20 s."""
    assert [reachable(scenario_for_test(base, t)) for t in DURATIONS] == [t >= 20 for t in DURATIONS]


def random_channels(rng, b=40, n=8) -> dict:
    c = lambda *s: rng.standard_normal(s) + 1j * rng.standard_normal(s)  # noqa: E731
    return {"h_bu": c(b), "h_ju": c(b), "h_br": c(b, n), "h_jr": c(b, n), "h_ru": c(b, n)}


def signal(ch: dict, theta: np.ndarray) -> np.ndarray:
    """|h_BU + h_RU^H Θ h_BR| written out term by term."""
    b, n = ch["h_br"].shape
    out = np.zeros(b)
    for i in range(b):
        s = ch["h_bu"][i]
        for k in range(n):
            s += np.conj(ch["h_ru"][i, k]) * np.exp(1j * theta[i, k]) * ch["h_br"][i, k]
        out[i] = abs(s)
    return out


def test_cophasing_maximises_the_bs_signal():
    rng = np.random.default_rng(3)
    ch = random_channels(rng)
    best = signal(ch, cophase(ch))
    # closed form: every term aligned -> |h_BU| + sum |h_RU,n| |h_BR,n|
    assert best == pytest.approx(np.abs(ch["h_bu"]) + np.sum(np.abs(ch["h_ru"] * ch["h_br"]), axis=1), rel=1e-12)
    for _ in range(200):
        assert (signal(ch, rng.uniform(-np.pi, np.pi, ch["h_br"].shape)) <= best + 1e-12).all()
    # brute force over a phase grid for N = 2
    small = random_channels(rng, b=3, n=2)
    grid = np.linspace(-np.pi, np.pi, 181, endpoint=False)
    t1, t2 = np.meshgrid(grid, grid, indexing="ij")
    for i in range(3):
        one = {k: v[i : i + 1] for k, v in small.items()}
        terms = np.conj(one["h_ru"][0]) * one["h_br"][0]
        brute = np.abs(one["h_bu"][0] + terms[0] * np.exp(1j * t1) + terms[1] * np.exp(1j * t2)).max()
        got = signal(one, cophase(one))[0]
        assert got >= brute - 1e-12 and got == pytest.approx(brute, rel=1e-3)
    # and it is the SINR's numerator of the simulator
    p, j, nz = 1.0, 1.0, 1e-3
    g = sinr(ch, cophase(ch), p, j, nz)
    jam = np.abs(ch["h_ju"] + np.sum(np.conj(ch["h_ru"]) * np.exp(1j * cophase(ch)) * ch["h_jr"], axis=1))
    assert g == pytest.approx(p * best**2 / (j * jam**2 + nz), rel=1e-10)


def test_cophase_solver_uses_the_previous_slots_channels():
    rng = np.random.default_rng(4)
    ch0, ch1, ch2 = (random_channels(rng, b=5, n=4) for _ in range(3))
    solver = CoPhaseSolver()
    with pytest.raises(RuntimeError):
        solver(ch0, None)
    solver.reset(ch0)
    first = solver(ch1, np.zeros((5, 4)))
    assert np.allclose(first, cophase(ch0)) and not np.allclose(first, cophase(ch1))
    assert np.allclose(solver(ch2, first), cophase(ch1))


def test_cophased_reference_applies_last_slots_phases_in_the_simulator(base):
    sc = scenario_for_test(base, 30.0)
    f = fly("straight-cophase", sc, slots=25)
    for t in range(1, 26):  # theta of slot t from the channels of slot t-1 (slot 0: the reset)
        assert np.allclose(f["theta"][t], cophase(f["channels"][t - 1]), atol=1e-12)
        assert not np.allclose(f["theta"][t], cophase(f["channels"][t]))  # direct-link fading moves every slot
    assert np.all(f["theta"][0] == 0)


def test_references_share_positions_and_direct_fading(base):
    sc = scenario_for_test(base, 30.0)
    runs = {algo: fly(algo, sc, slots=40) for algo in ("straight", "straight-cophase", "straight-dinkelbach")}
    ref = runs["straight"]
    for algo, f in runs.items():
        assert np.array_equal(f["q"], ref["q"]), algo
        for t in range(41):
            for link in ("h_bu", "h_ju", "h_br", "h_jr", "h_ru"):
                assert np.array_equal(f["channels"][t][link], ref["channels"][t][link]), (algo, link, t)
    assert np.all(ref["theta"] == 0)
    # the RIS settings differ, so the rates do; perfect-CSI Dinkelbach is at least as good as delayed co-phasing
    mean = {algo: f["rate"][1:].mean() for algo, f in runs.items()}
    assert mean["straight"] < mean["straight-cophase"] <= mean["straight-dinkelbach"] + 1e-9


def test_reference_run_flies_the_test_protocol(base, tmp_path):
    sc = base.replace(N=20)
    runs = {algo: reference_run(algo, sc, tmp_path) for algo in ("straight", "straight-cophase", "straight-dinkelbach")}
    assert sorted(p.name for p in runs.values()) == ["straight-N20", "straight-cophase-N20", "straight-dinkelbach-N20"]
    eps = {}
    for algo, run in runs.items():
        config = read_config(run)
        assert system_of(config) == (algo, 20) and is_complete(run)
        assert config["act_dim"] == (23 if algo == "straight" else 3)
        assert config["scenario"] == sc.to_dict() and "git_commit" in config
        ep_path, st_path = evaluate(run, [10.0, 30.0], 3, trajectory_episodes=1)
        eps[algo] = pd.read_csv(ep_path)
        assert set(eps[algo].algo) == {algo} and set(eps[algo].seed) == {0}
        assert len(pd.read_csv(st_path)) == 2 * 300
    for algo, df in eps.items():  # same flight: same finishing distances; reached iff T = 30 s
        assert np.allclose(df.final_distance, eps["straight"].final_distance)
        assert df.groupby("duration_s").reached.mean().to_dict() == {10.0: 0.0, 30.0: 1.0}
    assert (eps["straight-cophase"].mean_rate > eps["straight"].mean_rate).mean() > 0.5
    assert json.loads((runs["straight"] / "config.json").read_text())["algo"] == "straight"
    with pytest.raises(RisjamError, match="unknown reference"):
        reference_run("wobbly", sc, tmp_path)
    with pytest.raises(RisjamError, match="RIS"):
        reference_run("straight", sc.replace(ris=False), tmp_path)
