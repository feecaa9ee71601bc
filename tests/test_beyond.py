"""Beyond the paper (Figs 12-15): CSI-error model, quantiser, moving jammer, the four experiments and their CLI.

References are independent of the code under test: closed forms (Gauss-Markov variance, circle geometry), Monte
Carlo means of the simulator's own fading, the static-jammer code path for the moving jammer's channels, numbers
summarising the simulator's outputs recorded before the new keys existed (compared to rounding), and Dinkelbach's ``optimal_phases`` called directly.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from risjam.systems.dinkelbach import optimal_phases
from risjam.systems.dinkelbach import dinkelbach_solver
from risjam.cli import app
from risjam.errors import RisjamError
from risjam.protocol import beyond
from risjam.scenario import LEGACY_VALUES, load_scenario, scenario_from_record
from risjam.storage.schema import BEYOND_TABLES, TEST_EPISODES, read_table, write_table
from risjam.sim import channels as ch
from risjam.sim.batch import BatchSim, cscg, episode_streams, wrap_phase

CH_KEYS = ("h_bu", "h_ju", "h_br", "h_jr", "h_ru")
runner = CliRunner()


# --------------------------------------------------------------------------------------------- imperfect CSI
def test_csi_error_nmse_matches_eps2_monte_carlo():
    """E|ĥ - h|² / E|h|² = ε² per link, with E|h|² the empirical mean power of the simulator's own fading at q_0
    (every episode starts there): checks the error scale and mean_link_power together; the error is zero-mean and
    circular."""
    sc = load_scenario(ris_fading="slot")
    b, nmse_db = 3000, -7.0
    solver = beyond.ImperfectCsiSolver(sc, nmse_db=nmse_db)
    sim = BatchSim(sc, phase_solver=solver)
    sim.reset([(9, e) for e in range(b)])
    h = sim.last_channels
    err = {k: [] for k in CH_KEYS}
    for _ in range(3):
        est = solver.estimate(h)
        for k in CH_KEYS:
            err[k].append(est[k] - h[k])
    eps2 = 10 ** (nmse_db / 10)
    for k in CH_KEYS:
        e = np.concatenate(err[k])
        nmse = np.mean(np.abs(e) ** 2) / np.mean(np.abs(h[k]) ** 2)
        assert nmse == pytest.approx(eps2, rel=0.06), k
        scale = np.sqrt(np.mean(np.abs(e) ** 2))
        assert abs(np.mean(e)) < 0.05 * scale and abs(np.mean(e**2)) < 0.05 * scale**2, k
    model = ch.mean_link_power(sim.q, sc)
    for k in ("h_bu", "h_ju", "h_br", "h_jr"):
        assert np.mean(np.abs(h[k]) ** 2) == pytest.approx(np.mean(model[k]), rel=0.06), k
    np.testing.assert_allclose(np.abs(h["h_ru"]) ** 2, model["h_ru"], rtol=1e-12)


def _rollout(sc, solver, keys, acc):
    sim = BatchSim(sc, phase_solver=solver)
    sim.reset(keys)
    return [sim.step(a) for a in acc]


def test_exact_csi_reproduces_baseline2_and_errors_leave_the_channels_alone():
    sc = load_scenario()
    keys = [(4, 1), (4, 2), 17]
    acc = np.random.default_rng(2).uniform(-1, 1, (25, len(keys), 3))
    ref = _rollout(sc, dinkelbach_solver(sc), keys, acc)
    exact = _rollout(sc, beyond.ImperfectCsiSolver(sc, nmse_db=None, delay_slots=0), keys, acc)
    noisy = _rollout(sc, beyond.ImperfectCsiSolver(sc, nmse_db=-5.0), keys, acc)
    for r, x, n in zip(ref, exact, noisy):
        for f in ("theta", "sinr", "reward", "position"):
            np.testing.assert_array_equal(getattr(r, f), getattr(x, f))
        for k in CH_KEYS:
            np.testing.assert_array_equal(r.channels[k], n.channels[k])  # own stream: true channels unchanged
    assert np.mean([n.sinr.mean() for n in noisy]) < np.mean([r.sinr.mean() for r in ref])


def test_delayed_csi_uses_the_channels_k_slots_old():
    sc = load_scenario()
    k, keys = 3, [(5, 1), (5, 2)]
    acc = np.random.default_rng(3).uniform(-1, 1, (12, len(keys), 3))
    sim = BatchSim(sc, phase_solver=beyond.ImperfectCsiSolver(sc, delay_slots=k))
    sim.reset(keys)
    seen, theta_prev = [sim.last_channels], np.zeros((len(keys), sc.n_elements))
    for t, a in enumerate(acc, start=1):
        res = sim.step(a)
        seen.append(res.channels)
        expect = wrap_phase(optimal_phases(seen[max(t - k, 0)], sc.p_bs_w, sc.p_jam_w, sc.noise_w,
                                           solver="batched", theta0=theta_prev))
        np.testing.assert_array_equal(res.theta, expect)
        theta_prev = res.theta


def test_csi_solver_rejects_bad_settings():
    sc = load_scenario()
    for kw in ({"nmse_db": float("nan")}, {"delay_slots": -1}, {"delay_slots": 1.5}):
        with pytest.raises(RisjamError):
            beyond.ImperfectCsiSolver(sc, **kw)


# ------------------------------------------------------------------------------------------------ quantiser
@pytest.mark.parametrize("bits", [1, 2, 3, 5])
def test_quantiser_levels_nearest_idempotent(bits):
    theta = np.concatenate([np.random.default_rng(bits).uniform(-np.pi, np.pi, 4000),
                            [-np.pi, np.pi - 1e-12, 0.0, np.pi / 2**bits]])
    q = ch.quantise_phases(theta, bits)
    levels = wrap_phase(2 * np.pi * np.arange(2**bits) / 2**bits)
    dist = np.abs(q[:, None] - levels[None, :]).min(axis=1)
    assert dist.max() < 1e-12
    assert len(np.unique(np.round(q, 9))) == 2**bits
    assert np.all((q >= -np.pi) & (q < np.pi))
    assert np.abs(wrap_phase(theta - q)).max() <= np.pi / 2**bits + 1e-12  # the nearest level
    np.testing.assert_array_equal(ch.quantise_phases(q, bits), q)


def test_quantiser_b0_is_identity_and_applies_through_batchsim():
    theta = np.random.default_rng(0).uniform(-np.pi, np.pi, (3, 7))
    np.testing.assert_array_equal(ch.quantise_phases(theta, 0), theta)
    keys = [1, 2]
    acts = np.random.default_rng(1).uniform(-1, 1, (5, 2, 23))
    cont = _rollout(load_scenario(), None, keys, acts)
    two = _rollout(load_scenario(phase_bits=2), None, keys, acts)
    for c, q in zip(cont, two):
        np.testing.assert_array_equal(q.theta, ch.quantise_phases(c.theta, 2))
        assert set(np.round(q.theta.ravel() / (np.pi / 2), 12)) <= {-2.0, -1.0, 0.0, 1.0}
        np.testing.assert_allclose(q.sinr, ch.sinr(q.channels, q.theta, *_powers()), rtol=1e-12)


def _powers():
    sc = load_scenario()
    return sc.p_bs_w, sc.p_jam_w, sc.noise_w


# ------------------------------------------------------------------------------------------------ moving jammer
def test_gauss_markov_mean_and_variance():
    sc = load_scenario(jammer_motion="gauss_markov", jammer_speed_mps=4.0, jammer_memory=0.6)
    n_ep, steps = 4000, 120
    gens = [np.random.default_rng((1, e)) for e in range(n_ep)]
    track = ch.jammer_track(sc, gens, steps)
    assert track.shape == (n_ep, steps + 1, 3)
    np.testing.assert_array_equal(track[:, :, 2], sc.q_jammer[2])
    np.testing.assert_array_equal(track[:, 0], np.broadcast_to(sc.q_jammer, (n_ep, 3)))
    a, sigma2, dt = sc.jammer_memory**sc.delta, sc.jammer_speed_mps**2 / 2, sc.delta
    for t in (10, steps):
        i = np.arange(1, t + 1)
        var = dt**2 * sigma2 * (a ** np.abs(i[:, None] - i[None, :])).sum()  # Var(Σ δ v_i) of a stationary AR(1)
        p = track[:, t, :2] - sc.q_jammer[:2]
        assert np.all(np.abs(p.mean(axis=0)) < 4 * np.sqrt(var / n_ep))
        np.testing.assert_allclose(p.var(axis=0), var, rtol=0.1)
    v = np.diff(track[:, :, :2], axis=1) / dt
    np.testing.assert_allclose(v.reshape(-1, 2).var(axis=0), sigma2, rtol=0.05)
    lag1 = np.mean(v[:, 1:] * v[:, :-1]) / np.mean(v**2)
    assert lag1 == pytest.approx(a, abs=0.02)


def test_patrol_stays_on_its_circle_at_its_speed():
    sc = load_scenario(jammer_motion="patrol", jammer_speed_mps=6.0, jammer_patrol_radius_m=15.0, delta=0.2)
    track = ch.jammer_track(sc, [np.random.default_rng(e) for e in range(50)], 150)
    rel = track[:, :, :2] - sc.q_jammer[:2]
    np.testing.assert_allclose(np.linalg.norm(rel, axis=-1), 15.0, rtol=1e-12)
    np.testing.assert_array_equal(track[:, :, 2], sc.q_jammer[2])
    step = np.diff(np.unwrap(np.arctan2(rel[..., 1], rel[..., 0]), axis=1), axis=1)
    np.testing.assert_allclose(np.abs(step) * 15.0, 6.0 * 0.2, rtol=1e-9)  # arc length per slot = speed x δ
    assert np.all(np.abs(np.diff(np.sign(step), axis=1)) == 0)  # one direction per episode
    assert len(set(np.sign(step[:, 0]))) == 2 and np.ptp(rel[:, 0, 0]) > 10  # both directions, spread starts


def test_moving_jammer_channels_follow_it():
    """BatchSim's J-U and J-R with a moving jammer equal the static-jammer code path with q_jammer moved to the slot's
    position, from the same draws (reconstructed from the documented per-link streams); B-U, B-R, the flight and the
    jammer position reported agree with the track."""
    key, steps = (6, 3), 40
    sc = load_scenario(jammer_motion="patrol")
    sim = BatchSim(sc)
    sim.reset([key])
    acc = np.random.default_rng(4).uniform(-1, 1, (steps, 1, sc.n_elements + 3))
    static_sim = BatchSim(load_scenario())
    static_sim.reset([key])
    st = episode_streams(key, ("bu", "ju", "br", "jr", "jammer"))
    w_br, w_jr = cscg([st["br"]], (sc.n_elements,)), cscg([st["jr"]], (sc.n_elements,))
    w_bu, w_ju = cscg([st["bu"]], (64, 1)), cscg([st["ju"]], (64, 1))
    track = ch.jammer_track(sc, [st["jammer"]], sc.n_steps)[0]
    for t in range(1, steps + 1):
        res, ref = sim.step(acc[t - 1]), static_sim.step(acc[t - 1])
        np.testing.assert_array_equal(res.jammer_position[0], track[t])
        moved = load_scenario(q_jammer=track[t].tolist())
        expect = ch.channels_from_draws(res.position, moved, {"bu": w_bu[:, t], "ju": w_ju[:, t], "br": w_br,
                                                              "jr": w_jr})
        for k in CH_KEYS:
            np.testing.assert_allclose(res.channels[k], expect[k], rtol=1e-10, atol=0)
        for k in ("h_bu", "h_br", "h_ru"):
            np.testing.assert_array_equal(res.channels[k], ref.channels[k])
        np.testing.assert_array_equal(res.position, ref.position)
    assert np.linalg.norm(track[steps] - track[0]) > 1.0


_OUTPUTS = ("obs", "reward", "sinr", "position", "theta", *CH_KEYS)


def _outputs(sc, steps=40, keys=((3, 1), (3, 2), 7)) -> dict[str, np.ndarray]:
    """BatchSim's outputs over a fixed random-action episode, per quantity flattened to float64 (complex: re then
    im)."""
    sim = BatchSim(sc)
    out = {n: [] for n in _OUTPUTS}
    out["obs"].append(sim.reset(list(keys)))
    rng = np.random.default_rng(11)
    for _ in range(steps):
        r = sim.step(rng.uniform(-1, 1, (len(keys), sim.action_dim)))
        for n, a in zip(_OUTPUTS, (r.obs, r.reward, r.sinr, r.position, r.theta, *(r.channels[k] for k in CH_KEYS))):
            out[n].append(np.asarray(a))
    flat = {}
    for n, parts in out.items():
        x = np.concatenate([np.atleast_1d(p).astype(np.complex128).ravel() for p in parts])
        flat[n] = np.concatenate([x.real, x.imag])
    return flat


def _summary(flat: dict[str, np.ndarray]) -> dict[str, tuple[float, float]]:
    """Per quantity: a random linear functional sum(u x) (u ~ U(-1, 1), fixed) and the scale sum |x|."""
    return {n: (float(np.sum(x * np.random.default_rng(0).uniform(-1, 1, x.size))), float(np.sum(np.abs(x))))
            for n, x in flat.items()}


#: _summary of BatchSim's outputs, computed with the code before jammer_motion existed (commit b36ec2f^, whose
#: sha256 digests of the same outputs the current code reproduced bit for bit on the machine that recorded them).
#: Stored as numbers, not a hash: float64 results differ in the last bits across CPUs (numpy dispatches its loops
#: and transcendentals to AVX-512, AVX2 or baseline SIMD kernels).
LEGACY_SUMMARY = {
    (): {
        "obs": (-39.7977412338177, 696.6271669657806), "reward": (27.17744860760388, 142.2048806785),
        "sinr": (176.72414885878337, 352.96439465477386), "position": (-3120.178966475204, 35965.43095746918),
        "theta": (-22.81750981408795, 3744.2895485791732), "h_bu": (4.450184271171721e-05, 0.00035908624000478893),
        "h_ju": (3.505802637617692e-05, 0.00048000930749118756), "h_br": (5.71695086546125e-06, 0.1896234303485485),
        "h_jr": (0.0009984277187811569, 0.11811939410291364), "h_ru": (-0.0024310575996644365, 0.32459538501862845),
    },
    (("ris_fading", "slot"), ("N", 40)): {
        "obs": (-40.272183705110244, 696.9729996452661), "reward": (27.668825936152096, 145.55278001203675),
        "sinr": (162.58243340102874, 330.8746280098861), "position": (-3111.9175182093145, 35941.01508868007),
        "theta": (111.18615328238442, 7449.998131998155), "h_bu": (4.48190240644868e-05, 0.00036039981614323743),
        "h_ju": (3.5344594791291854e-05, 0.00048219903302624086),
        "h_br": (-0.0006046184785627714, 0.41447705376606225), "h_jr": (-0.0022626563898396415, 0.24876671142895063),
        "h_ru": (-0.004907809747921337, 0.6511767563164041),
    },
    (("ris", False),): {
        "obs": (-40.050444467964304, 696.7946525522275), "reward": (26.923643821326174, 141.44828813477378),
        "sinr": (166.25902933083557, 336.97268901600523), "position": (-3124.919763007476, 35937.83644248123),
        "theta": (0.0, 0.0), "h_bu": (4.45166806371723e-05, 0.0003593845709020107),
        "h_ju": (3.507704798601101e-05, 0.0004806540105219679), "h_br": (0.0, 0.0), "h_jr": (0.0, 0.0),
        "h_ru": (0.0, 0.0),
    },
    (("phase_bits", 2),): {
        "obs": (-39.71296107655472, 696.5976331728241), "reward": (27.181725271958598, 142.11761814714035),
        "sinr": (173.8151776559066, 349.0965182445442), "position": (-3120.178966475204, 35965.43095746918),
        "theta": (-8.451552705650734, 3732.212072464674), "h_bu": (4.450184271171721e-05, 0.00035908624000478893),
        "h_ju": (3.505802637617692e-05, 0.00048000930749118756), "h_br": (5.71695086546125e-06, 0.1896234303485485),
        "h_jr": (0.0009984277187811569, 0.11811939410291364), "h_ru": (-0.0024310575996644365, 0.32459538501862845),
    },
}
#: |change| <= SUMMARY_RTOL * sum |x|. Measured here: forcing numpy's baseline kernels (NPY_DISABLE_CPU_FEATURES=
#: X86_V3) moves these by <= 1.4e-18 sum|x| (a few ulps in a few entries); a real change (a swapped random stream,
#: a moved jammer, one slot's phases off) moves them by O(1e-3..1) sum|x|.
SUMMARY_RTOL = 1e-12


def _assert_matches_legacy(flat: dict[str, np.ndarray], legacy: dict[str, tuple[float, float]]) -> None:
    for n, (f, s) in _summary(flat).items():
        f0, s0 = legacy[n]
        assert abs(f - f0) <= SUMMARY_RTOL * s0 and abs(s - s0) <= SUMMARY_RTOL * s0, (n, f, f0, s, s0)


@pytest.mark.numeric
@pytest.mark.parametrize("overrides", list(LEGACY_SUMMARY))
def test_static_jammer_reproduces_the_simulator_bit_for_bit(overrides):
    """The static jammer reproduces the simulator before jammer_motion existed: to rounding against the stored
    numbers (recorded on another machine), bit for bit between the code paths of this process (the jammer keys'
    legacy values, ignored motion parameters, a record without the keys)."""
    sc = load_scenario({"zeta": 1.0, **dict(overrides)})  # recorded at zeta = 1 (it enters the reward)
    ref = _outputs(sc)
    _assert_matches_legacy(ref, LEGACY_SUMMARY[overrides])
    params = dict(jammer_speed_mps=9.0, jammer_memory=0.1, jammer_patrol_radius_m=3.0)  # ignored when static
    record = {k: v for k, v in sc.to_dict().items() if not k.startswith("jammer_")}  # (zeta = 1 recorded)
    for other in (sc.replace(jammer_motion="static", **params), scenario_from_record(record)):
        again = _outputs(other)
        for n in _OUTPUTS:
            np.testing.assert_array_equal(again[n], ref[n])
    assert {k: LEGACY_VALUES[k] for k in sc.to_dict() if k.startswith("jammer_")} == {
        k: v for k, v in load_scenario().to_dict().items() if k.startswith("jammer_")}


def test_jammer_keys_are_validated():
    for kw, needle in (({"jammer_motion": "teleport"}, "jammer_motion"), ({"jammer_speed_mps": -1}, "jammer_speed"),
                       ({"jammer_memory": 1.5}, "jammer_memory"), ({"jammer_patrol_radius_m": 0}, "radius")):
        with pytest.raises(RisjamError, match=needle):
            load_scenario(**kw)


# ------------------------------------------------------------------------------------------- experiments e2e
@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A results directory with tiny td3 / baseline2 / baseline1 runs (N = 4, 20 slots) and the co-phased straight
    reference, and their test_episodes at T = 30 s."""
    from risjam.systems.untrained import reference_run
    from risjam.protocol.evaluate import evaluate
    from risjam.profiles import get_profile
    from risjam.systems.training import train

    root = tmp_path_factory.mktemp("beyond")
    sc = load_scenario(n_x=2, n_y=2, horizon_s=2.0)
    prof = get_profile("smoke").replace(episodes=2, warmup_steps=20)
    for algo in ("td3", "baseline2", "baseline1"):
        train(algo, sc, prof, root / "runs", progress=False)
    reference_run("straight-cophase", sc, root / "runs")
    eps = [read_table(evaluate(r, [30.0], 4)[0], TEST_EPISODES) for r in sorted((root / "runs").iterdir())]
    write_table(pd.concat(eps, ignore_index=True), root / "test_episodes.csv", TEST_EPISODES)
    return root


def _key(df):
    return df.sort_values(["algo", "n_elements", "seed", "episode"]).reset_index(drop=True)


def test_experiments_end_to_end(tiny, tmp_path):
    from risjam.orchestration.plot import render

    out = tmp_path / "res"
    out.mkdir()
    (out / "test_episodes.csv").write_bytes((tiny / "test_episodes.csv").read_bytes())
    paths = {
        "csi": beyond.run_csi(tiny, out, nmse_db=(-20.0, 0.0), delays=(0, 2), episodes=4),
        "bits": beyond.run_phase_bits(tiny, out, bits=(0, 1), episodes=4),
        "motion": beyond.run_jammer_motion(tiny, out, episodes=4),
        "size": beyond.run_ris_size(tiny, out, shapes=((2, 2), (5, 4)), episodes=4),
    }
    tables = {name: read_table(p, BEYOND_TABLES[p.stem]) for name, p in paths.items()}
    te = read_table(tiny / "test_episodes.csv", TEST_EPISODES)
    cols = ["algo", "n_elements", "seed", "episode", "mean_rate", "final_distance"]

    def same(a, b):
        pd.testing.assert_frame_equal(_key(a[cols]), _key(b[cols]), check_exact=True)

    csi = tables["csi"]
    assert len(csi) == 4 * 4 and set(csi["algo"]) == {"baseline2"}
    exact = csi[(csi["impairment"] == "delay_slots") & (csi["level"] == 0)]
    same(exact, te[te["algo"] == "baseline2"])  # ε = 0, k = 0 is Baseline 2 exactly
    bits = tables["bits"]
    assert set(bits["algo"]) == {"td3", "baseline2", "straight-cophase"} and set(bits["phase_bits"]) == {0, 1}
    same(bits[bits["phase_bits"] == 0], te[te["n_elements"] > 0])
    motion = tables["motion"]
    assert set(motion["jammer_motion"]) == {"static", "gauss_markov", "patrol"}
    same(motion[motion["jammer_motion"] == "static"], te)  # static = today's test protocol
    assert not np.array_equal(motion[motion["jammer_motion"] == "patrol"]["mean_rate"].to_numpy(),
                              motion[motion["jammer_motion"] == "static"]["mean_rate"].to_numpy())
    size = tables["size"]
    assert set(size["n_elements"]) == {4, 20}
    assert set(size["algo"]) == {"straight", "straight-cophase", "straight-dinkelbach", "baseline2"}
    same(size[(size["algo"] == "baseline2") & (size["n_elements"] == 4)], te[te["algo"] == "baseline2"])
    same(size[(size["algo"] == "straight-cophase") & (size["n_elements"] == 4)], te[te["algo"] == "straight-cophase"])
    written = render(out, out / "figures", ("12", "13", "14", "15"))
    assert sorted(p.name for p in written) == sorted(f"fig{i}.{e}" for i in (12, 13, 14, 15) for e in ("pdf", "png"))



def test_render_all_draws_the_beyond_figures_only_where_their_table_exists(tiny, tmp_path, monkeypatch):
    import sys

    import risjam.figures  # noqa: F401

    render_mod = sys.modules["risjam.figures.render"]
    monkeypatch.setattr(render_mod, "FIGURES", {f: render_mod.FIGURES[f] for f in ("13", "14")})
    beyond.run_phase_bits(tiny, tmp_path, bits=(0,), episodes=2)
    assert sorted(p.name for p in __import__("risjam.orchestration.plot", fromlist=["render"]).render(tmp_path, tmp_path / "f", "all")) == ["fig13.pdf", "fig13.png"]
    with pytest.raises(RisjamError, match="fig14.*beyond_jammer_motion"):
        __import__("risjam.orchestration.plot", fromlist=["render"]).render(tmp_path, tmp_path / "g", "14")  # asked for by id, a missing table is an error


def test_crossover_helper():
    from risjam.figures.beyond import crossover

    assert crossover([0, 1, 2], [3.0, 2.0, 1.0], 1.5) == pytest.approx(1.5)
    assert crossover([2, 0, 1], [1.0, 3.0, 2.0], 2.5) == pytest.approx(0.5)  # unsorted input
    assert crossover([0, 1], [3.0, 2.0], 1.0) is None
    assert crossover([0, 1], [1.0, 2.0], 1.5) == 0.0


# -------------------------------------------------------------------------------------------------------- CLI
def _user_error(result, *needles):
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("risjam: error:"), result.output
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.mark.parametrize("args, needles", [
    (("csi", "--nmse-db", "abc"), ("--nmse-db",)),
    (("csi", "--nmse-db", "nan"), ("NMSE",)),
    (("csi", "--delays", "-1"), ("--delays",)),
    (("csi", "--delays", "1.5"), ("--delays",)),
    (("csi", "--episodes", "0"), ("--episodes",)),
    (("csi", "--duration", "-5"), ("--duration",)),
    (("phase-bits", "--bits", "17"), ("phase_bits",)),
    (("phase-bits", "--bits", "x"), ("--bits",)),
    (("jammer-motion", "--motions", "teleport"), ("jammer_motion",)),
    (("jammer-motion", "--speed", "-2"), ("jammer_speed_mps",)),
    (("jammer-motion", "--memory", "1.5"), ("jammer_memory",)),
    (("jammer-motion", "--radius", "0"), ("jammer_patrol_radius_m",)),
    (("ris-size", "--shapes", "20"), ("--shapes",)),
    (("ris-size", "--shapes", "0x4"), ("n_x",)),
    (("ris-size", "--references", "zigzag"), ("zigzag",)),
])
def test_beyond_cli_rejects_bad_values(tmp_path, args, needles):
    _user_error(runner.invoke(app, ["beyond", *args, "--results", str(tmp_path)]), *needles)


def test_beyond_cli_bad_sources(tmp_path):
    _user_error(runner.invoke(app, ["beyond", "csi", "--results", str(tmp_path / "nope")]), "nope")
    _user_error(runner.invoke(app, ["beyond", "phase-bits", "--results", str(tmp_path)]), "runs/")
    _user_error(runner.invoke(app, ["beyond", "phase-bits", "--run", str(tmp_path), "--out", str(tmp_path / "o")]),
                "config.json")


def test_beyond_cli_happy_path(tiny, tmp_path):
    r = runner.invoke(app, ["beyond", "phase-bits", "--bits", "0,2", "--episodes", "2", "--results", str(tiny),
                            "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    df = read_table(tmp_path / "beyond_phase_bits.csv", BEYOND_TABLES["beyond_phase_bits"])
    assert set(df["phase_bits"]) == {0, 2}


def test_train_with_discrete_phases_from_the_cli(tmp_path):
    r = runner.invoke(app, ["train", "--algo", "td3", "--N", "20", "--profile", "smoke", "--episodes", "1",
                            "--set", "phase_bits=1", "--set", "horizon_s=2", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    import json

    assert json.loads((tmp_path / "td3-N20" / "config.json").read_text())["scenario"]["phase_bits"] == 1


def test_a_policy_trained_with_the_clock_flies_the_beyond_experiments(tmp_path):
    """A run trained with the clock option (obs_dim 8) is flown in a clock simulator by the beyond experiments, as
    by the test protocol: the same episodes give the same rates as ``evaluate``'s at phase_bits = 0."""
    from risjam.profiles import get_profile
    from risjam.protocol.evaluate import evaluate
    from risjam.systems.training import train

    sc = load_scenario(n_x=2, n_y=2, horizon_s=2.0)
    prof = get_profile("smoke").replace(episodes=2, warmup_steps=20)
    run = train("td3", sc, prof, tmp_path / "runs", hp_overrides={"clock": "true"}, progress=False)
    test = read_table(evaluate(run, [30.0], 3)[0], TEST_EPISODES)
    bits = read_table(beyond.run_phase_bits(run, tmp_path / "out", bits=(0,), episodes=3),
                      BEYOND_TABLES["beyond_phase_bits"])
    meta = (tmp_path / "out" / "beyond_phase_bits.json").read_text()  # the run given as an absolute path
    assert str(tmp_path) not in meta and json.loads(meta)["runs"] == ["runs/td3-N4"]
    cols = ["seed", "episode", "mean_rate", "final_distance"]
    pd.testing.assert_frame_equal(_key(bits.assign(algo="td3", n_elements=4))[cols],
                                  _key(test.assign(algo="td3"))[cols], check_exact=True)
