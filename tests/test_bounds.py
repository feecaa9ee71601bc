"""Bounds on the physical model: the R-U distance bound (``ris_min_distance_m``), transceiver distortion noise
(``evm``) and the planner's RIS stand-off, against closed forms, naive loops and brute force.

Each test names the bug it catches; every one was checked to fail with that bug planted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from risjam.systems import dinkelbach as dk
from risjam.systems import planner as P
from risjam.cli import app
from risjam.errors import RisjamError
from risjam.scenario import load_scenario
from risjam.sim import channels as ch
from risjam.sim.batch import BatchSim

torch.set_num_threads(1)


def _naive_h_ru(q: np.ndarray, sc, d_eval: float | None = None) -> np.ndarray:
    """h_RU at one point by a loop over the elements, from eqs. (eq.hrut)-(eq.grut) as printed ("paper" geometry):
    sqrt(ρ)/d exp(-j2π (d/λ)(i_x φ_x + i_y φ_y)), φ = (q - q_R)/||q - q_R||; ``d_eval`` replaces the path-loss d."""
    rel = np.asarray(q, dtype=float) - sc.q_ris
    d = float(np.sqrt(np.sum(rel**2)))
    phx, phy = rel[0] / d, rel[1] / d
    amp = math.sqrt(sc.rho) / (d if d_eval is None else d_eval)
    out = np.empty(sc.n_x * sc.n_y, dtype=complex)
    for ix in range(sc.n_x):
        for iy in range(sc.n_y):
            out[ix * sc.n_y + iy] = amp * np.exp(-2j * np.pi * sc.spacing_wavelengths * (ix * phx + iy * phy))
    return out


# --- EVM: the SINR formula ---------------------------------------------------------------------------------------

def test_sinr_saturates_at_one_over_two_kappa_squared():
    """Bug caught: a distortion factor other than κ_t² + κ_r² = 2κ² (e.g. κ² alone), or none."""
    for kappa in (0.035, 0.08, 0.2):
        s = np.logspace(0, 14, 15)
        g = ch.sinr_from_powers(s, 0.0 * s, 1.0, kappa)
        assert np.all(np.diff(g) > 0)  # grows with the signal ...
        assert g[-1] == pytest.approx(1.0 / (2 * kappa**2), rel=1e-9)  # ... up to the ceiling
        assert np.all(g < 1.0 / (2 * kappa**2))
        assert load_scenario(evm=kappa).sinr_ceiling_db == pytest.approx(-10 * math.log10(2 * kappa**2), abs=1e-12)
    assert 10 * math.log10(1 / (2 * 0.08**2)) == pytest.approx(18.93, abs=0.01)


def test_sinr_hand_computed_small_case():
    """h_BU = 1, h_JU = 0.5, one element with h_BR = h_JR = h_RU = 1 and θ = 0: the combined amplitudes are 2 and
    1.5, so with P_t = P_J = σ² = 1 and κ = 0.1, γ = 4 / (2.25 + 1 + 2 (0.01)(4 + 2.25)) = 4 / 3.375.
    Bug caught: distortion of the signal alone, or of the jammer alone, or not applied in one of the SINR paths."""
    chans = {"h_bu": np.array([1.0 + 0j]), "h_ju": np.array([0.5 + 0j]), "h_br": np.array([[1.0 + 0j]]),
             "h_jr": np.array([[1.0 + 0j]]), "h_ru": np.array([[1.0 + 0j]])}
    theta = np.zeros((1, 1))
    want = 4.0 / 3.375
    assert ch.sinr(chans, theta, 1.0, 1.0, 1.0, 0.1)[0] == pytest.approx(want, rel=1e-14)
    assert dk.sinr(chans, theta, 1.0, 1.0, 1.0, evm=0.1)[0] == pytest.approx(want, rel=1e-14)
    assert ch.sinr(chans, theta, 1.0, 1.0, 1.0)[0] == pytest.approx(4.0 / 3.25, rel=1e-14)  # κ = 0: the paper


def test_simulator_applies_evm():
    """The simulator's SINR with evm = κ equals the closed form on its own channels and phases.
    Bug caught: BatchSim not passing the scenario's evm to the SINR."""
    sc = load_scenario(n_x=2, n_y=2, horizon_s=1.0, evm=0.08)
    sim = BatchSim(sc)
    sim.reset([(3, 1), (3, 2)])
    res = sim.step(np.zeros((2, sim.action_dim)))
    c, v = res.channels, np.exp(1j * res.theta)
    s = sc.p_bs_w * np.abs(c["h_bu"] + np.sum(np.conj(c["h_ru"]) * v * c["h_br"], -1)) ** 2
    j = sc.p_jam_w * np.abs(c["h_ju"] + np.sum(np.conj(c["h_ru"]) * v * c["h_jr"], -1)) ** 2
    np.testing.assert_allclose(res.sinr, s / (j + sc.noise_w + 2 * 0.08**2 * (s + j)), rtol=1e-12)


# --- the R-U distance bound -----------------------------------------------------------------------------------

def test_channel_inside_the_bound_is_the_channel_at_the_bound():
    """Inside d_min the link is the one at the ray's point at d_min: path loss AND array response (naive loop), also
    in the mean link power; at q_R itself the direction is +z.  Bug caught: the bound ignored in the link or in the
    mean power, the direction taken from somewhere else, a division by zero at q_R."""
    sc = load_scenario(ris_min_distance_m=10.0)
    rng = np.random.default_rng(5)
    u = rng.normal(size=(6, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for r in (1e-3, 0.5, 3.0, 9.99):
        q = sc.q_ris + r * u
        h = ch.ris_uav_link(q, sc)
        h_at = ch.ris_uav_link(sc.q_ris + 10.0 * u, sc)
        np.testing.assert_allclose(h, h_at, rtol=1e-9, atol=0)  # q_R + r u rounds the direction by ~1e-16 x 50/r
        for i in range(len(u)):
            np.testing.assert_allclose(h[i], _naive_h_ru(q[i], sc, d_eval=10.0), rtol=1e-9, atol=0)
        power = ch.mean_link_power(q, sc)["h_ru"]
        np.testing.assert_allclose(power, sc.rho / 100.0, rtol=1e-13)
    at_ris = ch.ris_uav_link(sc.q_ris[None, :], sc)
    np.testing.assert_allclose(at_ris, ch.ris_uav_link((sc.q_ris + [0.0, 0.0, 10.0])[None, :], sc), rtol=1e-15)


def test_bound_is_continuous_and_exact_outside():
    """Continuity at d_min and, outside it, the unbounded model bit for bit.
    Bug caught: a bound that rescales outside it too, or a jump at d_min."""
    sc, paper = load_scenario(ris_min_distance_m=10.0), load_scenario()
    u = np.array([[0.6, -0.48, 0.64]])
    below, above = ch.ris_uav_link(sc.q_ris + 10 * (1 - 1e-9) * u, sc), ch.ris_uav_link(sc.q_ris + 10 * (1 + 1e-9) * u, sc)
    np.testing.assert_allclose(below, above, rtol=1e-8)
    for r in (10.5, 30.0, 300.0):
        q = sc.q_ris + r * u
        assert np.array_equal(ch.ris_uav_link(q, sc), ch.ris_uav_link(q, paper))
        assert np.array_equal(ch.mean_link_power(q, sc)["h_ru"], ch.mean_link_power(q, paper)["h_ru"])


def test_defaults_reproduce_the_paper_bit_for_bit():
    """With the keys at their defaults the channels and SINR are the paper's formulas bit for bit (written out here
    as the simulator wrote them before the keys existed).  Bug caught: any default that changes a number."""
    sc = load_scenario()
    assert sc.evm == 0.0 and sc.ris_min_distance_m == 0.0
    sim = BatchSim(sc)
    sim.reset([(0, 1), (0, 2), (0, 3)])
    rng = np.random.default_rng(2)
    for _ in range(5):
        res = sim.step(rng.uniform(-1, 1, (3, sim.action_dim)))
        rel = res.position - sc.q_ris
        d = np.linalg.norm(rel, axis=-1)
        g = ch.ura_response(*ch.spatial_frequencies(rel, sc.ris_geometry), sc.n_x, sc.n_y, sc.spacing_wavelengths)
        assert np.array_equal(res.channels["h_ru"], np.sqrt(sc.rho / d**2)[:, None] * g)
        c = res.channels
        ru = np.conj(c["h_ru"]) * np.exp(1j * res.theta)
        sig = c["h_bu"] + np.sum(ru * c["h_br"], axis=-1)
        jam = c["h_ju"] + np.sum(ru * c["h_jr"], axis=-1)
        old = (sc.p_bs_w / sc.noise_w) * np.abs(sig) ** 2 / ((sc.p_jam_w / sc.noise_w) * np.abs(jam) ** 2 + 1.0)
        assert np.array_equal(res.sinr, old)
        old_power = sc.rho * np.linalg.norm(res.position - sc.q_ris, axis=-1)[:, None] ** (-2.0)
        assert np.array_equal(ch.mean_link_power(res.position, sc)["h_ru"], old_power * np.ones((3, sc.n_elements)))
    near = sc.q_ris + rng.normal(0, 0.5, (50, 3))  # next to the RIS too, where any bound would act
    rel = near - sc.q_ris
    d = np.linalg.norm(rel, axis=-1)
    g = ch.ura_response(*ch.spatial_frequencies(rel, sc.ris_geometry), sc.n_x, sc.n_y, sc.spacing_wavelengths)
    assert np.array_equal(ch.ris_uav_link(near, sc), np.sqrt(sc.rho / d**2)[:, None] * g)
    assert np.array_equal(ch.mean_link_power(near, sc)["h_ru"], sc.rho * d[:, None] ** (-2.0) * np.ones((50, 20)))


def test_planner_surrogate_uses_the_bound_and_evm():
    """The planner's surrogate rate, recomputed here from its amplitudes with d_RU -> max(d_RU, 10 m) and the
    distortion closed form (null smoothing off).  Bug caught: the planner computing d_RU or the SINR its own way."""
    sc = load_scenario(ris_min_distance_m=10.0, evm=0.08, horizon_s=0.3)
    cfg = P.planner_config({"draws": "2", "null_smoothing": "0"})
    model = P.Model(sc, P.planning_draws(sc, P.planning_keys(cfg)), cfg)
    u = np.array([0.0, 0.6, 0.8])
    q = sc.q_ris + np.outer([1.0, 7.0, 25.0], u)
    got = model.rates(torch.tensor(q)).numpy()
    g_bu, g_ju = (x.numpy() for x in model.direct_gains(torch.tensor(q)))
    d = np.maximum(np.linalg.norm(q - sc.q_ris, axis=1), 10.0)
    s = sc.p_bs_w / sc.noise_w * (np.sqrt(g_bu) + model.sum_br.numpy() / d) ** 2
    j = sc.p_jam_w / sc.noise_w * np.maximum(np.sqrt(g_ju) - model.sum_jr.numpy() / d, 0.0) ** 2
    np.testing.assert_allclose(got, np.log2(1 + s / (j + 1.0 + 2 * 0.08**2 * (s + j))), rtol=1e-12)
    assert np.all(2**got - 1 < 1 / (2 * 0.08**2))  # never above the ceiling


# --- Dinkelbach optimises the bounded SINR ---------------------------------------------------------------------

def _brute_force(chans, p_t, p_j, noise, evm, grid=1441):
    """max over a (grid x grid) phase grid of the SINR with distortion (N = 2), by channels.sinr, and the argmax."""
    phi = np.linspace(-np.pi, np.pi, grid, endpoint=False)
    t1, t2 = np.meshgrid(phi, phi, indexing="ij")
    theta = np.stack([t1.ravel(), t2.ravel()], -1)
    rep = {k: np.repeat(v, theta.shape[0], axis=0) for k, v in chans.items()}
    g = ch.sinr(rep, theta, p_t, p_j, noise, evm)
    return g.max(), theta[np.argmax(g)]


def _tiny_problem(seed: int):
    """N = 2, a jammer as strong as the signal: the optimum trades signal for jammer suppression."""
    rng = np.random.default_rng(seed)
    cn = lambda *s: (rng.normal(size=s) + 1j * rng.normal(size=s)) / np.sqrt(2)  # noqa: E731
    return {"h_bu": cn(1), "h_ju": cn(1), "h_br": cn(1, 2), "h_jr": cn(1, 2), "h_ru": cn(1, 2)}


_BRUTE: dict[int, float] = {}  # seed -> brute-force maximum, shared by both solvers


@pytest.mark.parametrize("solver", ["batched", "pymanopt"])
def test_dinkelbach_reaches_the_brute_force_optimum_with_evm(solver):
    """With κ = 0.5 Dinkelbach's SINR is the brute-force maximum of the bounded SINR (to the grid's resolution), and
    its reported SINR and final λ are that SINR.  Bug caught: the solver optimising the distortion-free ratio (the
    κ = 0 maximiser is measurably worse on these problems), or reporting it."""
    p_t, p_j, noise, evm = 1.0, 1.0, 2.0, 0.5
    worse = 0
    for seed in range(6):
        chans = _tiny_problem(seed)
        if seed not in _BRUTE:
            _BRUTE[seed] = _brute_force(chans, p_t, p_j, noise, evm)[0]
        best = _BRUTE[seed]
        res = dk.dinkelbach(chans, p_t, p_j, noise, solver=solver, evm=evm)
        got = ch.sinr(chans, res.theta, p_t, p_j, noise, evm)[0]
        assert res.sinr[0] == pytest.approx(got, rel=1e-12)
        assert res.lambdas[-1, 0] == pytest.approx(got, rel=1e-9)
        assert got >= best * (1 - 1e-5)  # a 0.25 deg grid is within ~1e-5 of the optimum
        assert got <= best * (1 + 1e-3)
        theta = dk.optimal_phases(chans, p_t, p_j, noise, solver=solver, evm=evm)
        assert ch.sinr(chans, theta, p_t, p_j, noise, evm)[0] >= best * (1 - 1e-5)
        naive = dk.optimal_phases(chans, p_t, p_j, noise, solver=solver)  # the κ = 0 maximiser
        worse += ch.sinr(chans, naive, p_t, p_j, noise, evm)[0] < best * (1 - 1e-4)
    assert worse >= 4  # the test can tell the two maximisers apart (losses 2e-4..9e-3 on these seeds)


def test_bad_values_are_one_line_errors():
    """Bug caught: a negative bound or an EVM outside [0, 1) accepted."""
    for kw in ({"evm": -0.01}, {"evm": 1.0}, {"ris_min_distance_m": -1.0}):
        with pytest.raises(RisjamError, match=next(iter(kw))):
            load_scenario(**kw)
    with pytest.raises(RisjamError, match="evm"):
        dk.optimal_phases(_tiny_problem(0), 1.0, 1.0, 1.0, evm=2.0)
    with pytest.raises(RisjamError, match="ris_standoff_m"):
        P.planner_config({"ris_standoff_m": "-1"})


def test_cli_scenario_show_with_the_bounds():
    out = CliRunner().invoke(app, ["scenario", "show", "--set", "evm=0.08", "--set", "ris_min_distance_m=10",
                                   "--set", "noise_dbm=-109"])
    assert out.exit_code == 0, out.output
    assert "evm" in out.output and "ris_min_distance_m" in out.output and "18.9279" in out.output
    bad = CliRunner().invoke(app, ["scenario", "show", "--set", "evm=1.5"])
    assert bad.exit_code == 2 and "evm" in bad.output


# --- the planner's RIS stand-off -----------------------------------------------------------------------------

# the small mission of test_planner.py: q_F 23 m from q_0, the RIS 1-3 m off the direct line (the plan visits it)
SMALL = dict(horizon_s=4.0, delta=0.1, q_goal=[-180.0, -90.0, 8.0], q_ris=[-189.0, -93.0, 8.0])
SMALL_CFG = {"draws": "2", "starts": "straight,via-ris", "max_iter": "60", "rounds": "6",
             "evaluate_dinkelbach": "false"}


def test_planner_ris_standoff_binds_and_holds():
    """With ris_standoff_m = 4 every planned slot keeps >= 4 m from q_R (within the solver's tolerance); without it
    the plan passes closer (the constraint binds).  Bug caught: the setting not reaching the constraints, or the
    RIS stand-off taken as standoff_m."""
    sc = load_scenario(SMALL)
    free = P.plan(sc, P.planner_config({**SMALL_CFG, "ris_standoff_m": "0"}))  # the 1 m of standoff_m alone
    held = P.plan(sc, P.planner_config({**SMALL_CFG, "ris_standoff_m": "4"}))
    d_free = np.linalg.norm(free.positions - sc.q_ris, axis=1).min()
    d_held = np.linalg.norm(held.positions - sc.q_ris, axis=1).min()
    assert d_free < 3.0
    assert d_held >= 4.0 - 1e-3
    assert held.planner["ris_standoff_m"] == 4.0 and "ris_standoff_m" not in free.planner  # recorded only when set


def test_records_made_before_the_new_keys_still_match():
    """A plan recorded without the new scenario keys matches today's defaults, and a planner record without
    ris_standoff_m reads as the 1 m plan it was made as, not as today's 10 m default (so an earlier plan cache is
    neither mistaken for an admissible plan nor re-planned under its feet).  Bug caught: a legacy value that differs
    from the default, a record without the keys read as a mismatch, a missing setting read at today's default."""
    import json

    cfg = P.PlannerConfig(ris_standoff_m=0.0)
    legacy_planner = {k: v for k, v in cfg.to_dict().items()}
    assert "ris_standoff_m" not in legacy_planner and P.recorded_planner_config(legacy_planner) == cfg
    assert P.planner_config(legacy_planner).ris_standoff_m == P.FAR_FIELD_STANDOFF_M == P.PlannerConfig().ris_standoff_m
    assert P.PlannerConfig().to_dict()["ris_standoff_m"] == P.FAR_FIELD_STANDOFF_M  # recorded: not the legacy value
    sc = load_scenario()
    record = {k: v for k, v in sc.to_dict().items() if k not in ("evm", "ris_min_distance_m")}
    plan = P.Plan(accelerations=np.zeros((2, 3)), positions=np.zeros((2, 3)), start="straight", objective=1.0,
                  objective_dinkelbach=1.0, final_distance=1.0, goal_radius=1.0, reachable=True, scaled_slots=0,
                  seconds=0.0, seconds_dinkelbach=0.0, starts={}, history={}, scenario=record,
                  planner=json.loads(json.dumps(cfg.to_dict())))
    back = P.Plan.from_bytes(plan.to_bytes())
    assert back.scenario == sc.to_dict() and back.planner == cfg.to_dict()


# --- where each system earns its rate ------------------------------------------------------------------------

def test_ris_proximity_against_a_naive_loop(tmp_path):
    """Closest approach and rate shares per (system, seed, T) against a plain loop over the rows, on a synthetic
    table with robustness rows (excluded) and a schema round trip.  Bug caught: < vs <=, shares over all episodes
    of every system, the robustness rows counted, the wrong distance."""
    import pandas as pd

    from risjam.stats.findings import PROXIMITY_RADII_M, ris_proximity
    from risjam.storage.schema import RIS_PROXIMITY, TEST_STEPS, read_table, write_table

    rng = np.random.default_rng(9)
    q_ris = np.array([50.0, 50.0, 30.0])
    rows = []
    for algo, n in (("td3", 20), ("baseline3", 20)):
        for seed in (0, 1):
            for dur in (10.0, 30.0):
                for nominal, jx in ((True, -25.0), (False, 10.0)):
                    for ep in range(3):
                        for t in range(8):
                            p = q_ris + rng.normal(0, 8, 3)
                            if t == 0:  # a slot exactly on a radius
                                p = q_ris + np.array([0.0, 5.0, 0.0])
                            rows.append(dict(algo=algo, n_elements=n, seed=seed, duration_s=dur, jammer_x=jx,
                                             jammer_y=-25.0, nominal=nominal, episode=ep, t=0.1 * (t + 1), x=p[0],
                                             y=p[1], z=p[2], rate=rng.uniform(0, 5), distance_to_goal=1.0))
    steps = read_table(write_table(pd.DataFrame(rows), tmp_path / "steps.csv", TEST_STEPS), TEST_STEPS)
    got = ris_proximity(steps, q_ris)
    assert len(got) == 2 * 2 * 2
    rows = steps.to_dict("records")  # as read back (the CSV rounds the floats)
    for _, row in got.iterrows():
        sel = [r for r in rows if r["algo"] == row.algo and r["seed"] == row.seed and r["duration_s"] == row.duration_s
               and r["nominal"]]
        dists = [math.sqrt((r["x"] - 50) ** 2 + (r["y"] - 50) ** 2 + (r["z"] - 30) ** 2) for r in sel]
        total = sum(r["rate"] for r in sel)
        assert row.closest_m == pytest.approx(min(dists), rel=1e-12)
        assert row.episodes == 3
        for radius in PROXIMITY_RADII_M:
            near = sum(r["rate"] for r, d in zip(sel, dists) if d <= radius)
            assert row[f"share_{radius}m"] == pytest.approx(near / total, rel=1e-12, abs=1e-15)
    assert got["share_5m"].gt(0).all()  # the slot on the 5 m sphere counts
    read_table(write_table(got, tmp_path / "prox.csv", RIS_PROXIMITY), RIS_PROXIMITY)


def test_a_plan_written_uncompressed_by_an_earlier_version_reads_the_same():
    """Plans are stored compressed now; a committed plan written with np.savez (uncompressed) must read back to the
    same plan, and the compressed bytes are smaller.  Bug caught: a reader tied to one of the two formats."""
    import io
    import json

    cfg = P.PlannerConfig()
    plan = P.Plan(accelerations=np.linspace(-2, 2, 900).reshape(300, 3), positions=np.zeros((300, 3)),
                  start="straight", objective=1.0, objective_dinkelbach=1.0, final_distance=1.0, goal_radius=1.0,
                  reachable=True, scaled_slots=0, seconds=0.0, seconds_dinkelbach=0.0, starts={},
                  history={"straight": np.zeros(500)}, scenario=load_scenario().to_dict(),
                  planner=json.loads(json.dumps(cfg.to_dict())))
    z = np.load(io.BytesIO(plan.to_bytes()))
    old = io.BytesIO()
    np.savez(old, **{k: z[k] for k in z.files})
    back = P.Plan.from_bytes(old.getvalue())
    assert len(plan.to_bytes()) < len(old.getvalue())
    np.testing.assert_array_equal(back.accelerations, plan.accelerations)
    np.testing.assert_array_equal(back.history["straight"], plan.history["straight"])
    assert back.scenario == plan.scenario and back.planner == plan.planner
