"""The validated model (issue #31): the shipped presets loadable by name, the B-U and J-U distance bounds
(``bs_min_distance_m``, ``jammer_min_distance_m``) in the channel, the planner's surrogate and its stand-offs, the
altitude floor, and where each system earns its rate against every node (``risjam.stats.proximity``).

Each test names the bug it catches; closed forms are written out here from the paper's equations, not taken from the
code under test.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from risjam.cli import app
from risjam.errors import RisjamError
from risjam.scenario import PRESETS, load_scenario, preset_path, scenario_from_record
from risjam.sim import channels as ch
from risjam.sim.batch import BatchSim

torch.set_num_threads(1)
D_MIN = 10.0


def _naive_direct(q, node, sc, w: complex, d_eval: float | None = None, beta_from=None) -> complex:
    """h = sqrt(ρ d^-κ1) (sqrt(β/(1+β)) + sqrt(1/(1+β)) w) at one point, β = ξ1 exp(ξ2 asin(z_rel / ||q - q_o||))
    from ``beta_from`` (default q_B: the paper's β_t); ``d_eval`` replaces the path-loss distance."""
    rel = [q[i] - node[i] for i in range(3)]
    d = math.sqrt(sum(x * x for x in rel))
    o = sc.q_bs if beta_from is None else beta_from
    rb = [q[i] - o[i] for i in range(3)]
    beta = sc.xi1 * math.exp(sc.xi2 * math.asin(rb[2] / math.sqrt(sum(x * x for x in rb))))
    rho = 10 ** (sc.rho_db / 10)
    dd = d if d_eval is None else d_eval
    return math.sqrt(rho * dd ** (-sc.kappa1)) * (math.sqrt(beta / (1 + beta)) + math.sqrt(1 / (1 + beta)) * w)


# --- the presets ------------------------------------------------------------------------------------------------

def test_validated_preset_loads_by_name_with_every_bound():
    """``load_scenario(path="validated")`` and ``--scenario validated`` give every bound of issue #31, and
    ``--set`` still applies on top.  Bug caught: the name read as a missing file, a bound left out of the file."""
    sc = load_scenario(path="validated")
    assert (sc.bs_min_distance_m, sc.jammer_min_distance_m, sc.ris_min_distance_m) == (D_MIN, D_MIN, D_MIN)
    assert sc.z_min_m == 5.0 and sc.evm == 0.08 and sc.noise_dbm == -109.0
    paper = load_scenario()
    changed = {k for k, v in sc.to_dict().items() if paper.to_dict()[k] != v}
    assert changed == {"bs_min_distance_m", "jammer_min_distance_m", "ris_min_distance_m", "z_min_m", "evm",
                       "noise_dbm"}
    assert load_scenario({"N": 40}, path="validated").n_elements == 40
    assert load_scenario(path="paper") == paper
    out = CliRunner().invoke(app, ["scenario", "show", "--scenario", "validated", "--set", "evm=0.035"])
    assert out.exit_code == 0, out.output
    rows = dict(line.split(None, 1) for line in out.output.splitlines() if line.strip())
    assert rows["bs_min_distance_m"].strip() == "10.0" and rows["evm"].strip() == "0.035"


def test_every_preset_key_has_its_reason_and_bounded_is_fig16s_all():
    """Each key of a preset file carries a comment (its reason and source); the "bounded" preset is Fig 16's model
    ``all`` exactly.  Bug caught: a bare key, the two descriptions of the bounded model drifting apart."""
    from risjam.protocol.validity import ALL, models

    for name in PRESETS:
        text = preset_path(name).read_text()
        keys = tomllib.loads(text)
        for line in text.splitlines():
            if line and not line.startswith("#"):
                assert "#" in line and len(line.split("#", 1)[1].strip()) > 20, f"{name}: {line!r} has no reason"
        load_scenario(path=name)  # valid
        if name == "bounded":
            assert keys == models()[ALL]
    assert tomllib.loads(preset_path("paper").read_text()) == {}


def test_unknown_preset_or_bad_bound_is_one_line_naming_it():
    """Bug caught: a traceback for a misspelt preset, a negative bound accepted."""
    with pytest.raises(RisjamError, match="validated"):
        load_scenario(path="validatd")
    with pytest.raises(RisjamError, match="unknown scenario preset"):
        preset_path("nope")
    for key in ("bs_min_distance_m", "jammer_min_distance_m"):
        with pytest.raises(RisjamError, match=key):
            load_scenario({key: -1.0})
    bad = CliRunner().invoke(app, ["scenario", "show", "--scenario", "validatd"])
    assert bad.exit_code == 2 and "did you mean 'validated'" in bad.output and "Traceback" not in bad.output


def test_a_run_recorded_before_the_direct_bounds_reads_unbounded():
    """Bug caught: a legacy config.json without the new keys rejected, or read with a bound it was not made with."""
    rec = {k: v for k, v in load_scenario().to_dict().items() if k not in ("bs_min_distance_m", "jammer_min_distance_m")}
    sc = scenario_from_record(rec)
    assert sc.bs_min_distance_m == 0.0 and sc.jammer_min_distance_m == 0.0


# --- the B-U and J-U bounds in the channel ----------------------------------------------------------------------

def _near(node: np.ndarray, r: float) -> np.ndarray:
    """Points at distance r from ``node`` in several directions, all above the ground (z > 0)."""
    u = np.array([[0.6, 0.0, 0.8], [0.0, 0.28, 0.96], [-0.48, 0.6, 0.64], [0.36, -0.48, 0.8]])
    return node + r * u


@pytest.mark.parametrize("link", ["bu", "ju"])
def test_direct_bound_binds_inside_and_only_on_its_own_link(link):
    """A UAV 3 m (and 0.5, 9.9 m) from the BS (jammer) gets that link evaluated at 10 m: closed form with the path
    loss at d_min and the K-factor at the UAV's own position; the other direct link and the paper's model unchanged.
    Bug caught: a bound ignored, applied to the wrong link (B-U's key on J-U), held at the wrong distance, the
    K-factor moved to the ray's point, the mean link power left unbounded."""
    key = "bs_min_distance_m" if link == "bu" else "jammer_min_distance_m"
    sc, paper = load_scenario({key: D_MIN}), load_scenario()
    node = sc.q_bs if link == "bu" else sc.q_jammer
    other = "ju" if link == "bu" else "bu"
    rng = np.random.default_rng(3)
    for r in (0.5, 3.0, 9.9):
        q = _near(node, r)
        w = rng.normal(size=(len(q), 2)) @ np.array([1.0, 1j])
        w_other = rng.normal(size=len(q)) + 1j * rng.normal(size=len(q))
        ws = {link: w, other: w_other}
        got = dict(zip(("bu", "ju"), ch.direct_links(q, sc, ws["bu"], ws["ju"])))
        unb = dict(zip(("bu", "ju"), ch.direct_links(q, paper, ws["bu"], ws["ju"])))
        for i in range(len(q)):
            want = _naive_direct(q[i], node, sc, w[i], d_eval=D_MIN)
            assert got[link][i] == pytest.approx(want, rel=1e-12)
            assert unb[link][i] == pytest.approx(_naive_direct(q[i], node, sc, w[i]), rel=1e-12)
        assert np.array_equal(got[other], unb[other])  # the other link is not touched
        assert np.all(np.abs(got[link]) < np.abs(unb[link]))  # the bound lowers the gain inside d_min
        power = ch.mean_link_power(q, sc)
        np.testing.assert_allclose(power[f"h_{link}"], 1e-3 * D_MIN ** (-3.5), rtol=1e-13)  # ρ d_min^-κ1
        assert np.array_equal(power[f"h_{other}"], ch.mean_link_power(q, paper)[f"h_{other}"])


def test_direct_bound_is_continuous_and_exact_outside():
    """At d_min the bounded link is continuous; outside it the unbounded model bit for bit.
    Bug caught: a bound that rescales outside, a jump at d_min."""
    sc = load_scenario(bs_min_distance_m=D_MIN, jammer_min_distance_m=D_MIN)
    paper = load_scenario()
    w = np.full(4, 0.3 - 0.2j)
    for node, idx in ((sc.q_bs, 0), (sc.q_jammer, 1)):
        lo = ch.direct_links(_near(node, D_MIN * (1 - 1e-9)), sc, w, w)[idx]
        hi = ch.direct_links(_near(node, D_MIN * (1 + 1e-9)), sc, w, w)[idx]
        np.testing.assert_allclose(lo, hi, rtol=1e-8)
        for r in (10.5, 40.0, 250.0):
            q = _near(node, r)
            for a, b in zip(ch.direct_links(q, sc, w, w), ch.direct_links(q, paper, w, w)):
                assert np.array_equal(a, b)


def test_direct_bound_at_the_node_itself_is_finite():
    """A UAV exactly on the BS point: the bounded link is the one 10 m straight up (elevation +90°), finite.
    Bug caught: 0/0 in the K-factor's elevation."""
    sc = load_scenario(bs_min_distance_m=D_MIN)
    h_at, _ = ch.direct_links(sc.q_bs[None, :], sc, np.array([0.5j]), np.array([0.0]))
    h_up, _ = ch.direct_links((sc.q_bs + [0.0, 0.0, D_MIN])[None, :], sc, np.array([0.5j]), np.array([0.0]))
    assert np.isfinite(h_at).all() and h_at[0] == pytest.approx(h_up[0], rel=1e-14)


def test_a_flight_never_within_d_min_is_bit_identical_with_and_without_the_bounds():
    """A simulator rollout far from every node (the start of the mission, 3 s): every channel, SINR and rate equal
    bit for bit with and without all three distance bounds.  Bug caught: a bound that acts outside d_min, or a
    changed default."""
    keys = {"bs_min_distance_m": D_MIN, "jammer_min_distance_m": D_MIN, "ris_min_distance_m": D_MIN}
    base = dict(horizon_s=3.0, delta=0.1)
    out = []
    for sc in (load_scenario(**base), load_scenario({**base, **keys})):
        sim = BatchSim(sc)
        sim.reset([(0, 1), (0, 2)])
        rng = np.random.default_rng(11)
        rows = []
        for _ in range(sc.n_steps):
            res = sim.step(rng.uniform(-1, 1, (2, sim.action_dim)))
            rows.append((res.position.copy(), res.sinr.copy(), dict(res.channels)))
        out.append(rows)
    for (q0, g0, c0), (q1, g1, c1) in zip(*out):
        assert np.array_equal(q0, q1) and np.array_equal(g0, g1)
        assert min(np.linalg.norm(q0 - p, axis=1).min() for p in (load_scenario().q_bs, load_scenario().q_jammer,
                                                                     load_scenario().q_ris)) > 50
        for k in c0:
            assert np.array_equal(c0[k], c1[k])


def test_simulator_rate_near_the_bs_is_held_at_d_min():
    """A slot of the simulator 3 m from the BS under the B-U bound has the B-U gain of 10 m (closed form from the
    slot's own position and NLoS draw, recovered as h / unbounded amplitude).  Bug caught: BatchSim computing the
    direct links without the scenario's bound."""
    sc = load_scenario(bs_min_distance_m=D_MIN, ris=False, horizon_s=0.2, delta=0.1, z_min_m=-1.0,
                       q_start=[0.0, 3.0, 2.4], q_goal=[100.0, 60.0, 20.0])
    paper = sc.replace(bs_min_distance_m=0.0)
    sims = [BatchSim(s) for s in (sc, paper)]
    for sim in sims:
        sim.reset([(0, 7)])
    a = np.zeros((1, sims[0].action_dim))
    r_b, r_p = sims[0].step(a), sims[1].step(a)
    assert np.array_equal(r_b.position, r_p.position)
    d = float(np.linalg.norm(r_b.position[0] - sc.q_bs))
    assert d < 5.0
    ratio = r_b.channels["h_bu"][0] / r_p.channels["h_bu"][0]
    assert ratio == pytest.approx(math.sqrt((d / D_MIN) ** 3.5), rel=1e-12)  # sqrt(ρ 10^-κ1) / sqrt(ρ d^-κ1)
    assert r_b.channels["h_ju"][0] == r_p.channels["h_ju"][0]


# --- the planner: surrogate and stand-offs -------------------------------------------------------------------

def test_planner_surrogate_direct_gains_are_the_bounded_channel():
    """The planner's |h_BU|², |h_JU|² equal the simulator's bounded links on the same draws, near both nodes and far.
    Bug caught: the surrogate computing d_BU / d_JU without the bound (it would plan for gains the simulator never
    pays)."""
    from risjam.systems import planner as P

    sc = load_scenario(path="validated", horizon_s=0.8, z_min_m=0.0)
    cfg = P.planner_config({"draws": "2"})
    draws = P.planning_draws(sc, P.planning_keys(cfg))
    model = P.Model(sc, draws, cfg)
    q = np.vstack([_near(sc.q_bs, 3.0), _near(sc.q_jammer, 6.0)])[: sc.n_steps]
    g_bu, g_ju = (x.numpy() for x in model.direct_gains(torch.tensor(q)))
    for k in range(draws["bu"].shape[0]):
        h_bu, h_ju = ch.direct_links(q, sc, draws["bu"][k, :, 0], draws["ju"][k, :, 0])
        np.testing.assert_allclose(g_bu[k], np.abs(h_bu) ** 2, rtol=1e-12)
        np.testing.assert_allclose(g_ju[k], np.abs(h_ju) ** 2, rtol=1e-12)


def test_planner_keeps_d_min_from_every_bounded_node():
    """The planner's stand-off from each node is raised to the scenario's bound on its link: 10 m from q_B, q_J,
    q_R under the validated model; the planner's own settings (1 m, 10 m from q_R) under the paper's.  The
    constraint at a point 3 m from the BS is violated by 7 m.  Bug caught: the bounds not read by the planner, a
    bound applied to the wrong node."""
    from risjam.systems import planner as P
    from risjam.systems.planner_solver import standoffs

    cfg = P.planner_config({})
    val, paper = load_scenario(path="validated"), load_scenario()
    assert [keep for _, keep in standoffs(val, cfg)] == [D_MIN, D_MIN, D_MIN]
    assert [keep for _, keep in standoffs(paper, cfg)] == [1.0, 1.0, 10.0]
    one = load_scenario(jammer_min_distance_m=7.0)
    nodes = standoffs(one, cfg)
    assert [keep for _, keep in nodes] == [1.0, 7.0, 10.0]
    assert np.array_equal(nodes[1][0], one.q_jammer) and np.array_equal(nodes[0][0], one.q_bs)
    sc = val.replace(horizon_s=0.3)
    model = P.Model(sc, P.planning_draws(sc, P.planning_keys(P.planner_config({"draws": "1"}))), cfg)
    q = torch.tensor(np.tile(sc.q_bs + [0.0, 0.0, 3.0], (sc.n_steps, 1)))
    v = torch.tensor(np.tile([2.0, 0.0, 0.0], (sc.n_steps, 1)))
    g = model.constraints(q, v, None).numpy()
    n = sc.n_steps
    bs_part = g[4 * n:5 * n]
    np.testing.assert_allclose(bs_part, 7.0, rtol=1e-12)


# --- the altitude floor ------------------------------------------------------------------------------------------

def test_the_validated_floor_clips_the_altitude():
    """A full-throttle diving acceleration from 30 m: under the validated model's 5 m floor no slot goes below 5 m; under the
    paper's (z_min = 0) the same requests go below 5 m.  Bug caught: the preset's floor not applied."""
    lows = {}
    for name in ("validated", "paper"):
        sc = load_scenario({"q_start": [-200.0, -100.0, 30.0], "horizon_s": 20.0}, path=name)
        sim = BatchSim(sc)
        sim.reset([(0, 1)])
        a = np.zeros((1, sim.action_dim))
        a[0, -3], a[0, -1] = 1.0, -1.0  # speed up along x and dive (the phases come first, then a_x, a_y, a_z)
        zs = [sim.step(a).position[0, 2] for _ in range(sc.n_steps)]
        lows[name] = min(zs)
    assert lows["validated"] >= 5.0 - 1e-9
    assert lows["paper"] < 4.0


# --- where each system earns its rate, against every node --------------------------------------------------------

def _flight_table(rng) -> tuple[pd.DataFrame, dict]:
    nodes = {"bs": [0.0, 0.0, 0.0], "jammer": [-25.0, -25.0, 0.0], "ris": [50.0, 50.0, 30.0], "ground": None}
    rows = []
    for algo, n in (("td3", 20), ("baseline3", 20)):
        for seed in (0, 1):
            for dur in (10.0, 30.0):
                for nominal, jx in ((True, -25.0), (False, 10.0)):
                    for ep in range(3):
                        for t in range(12):
                            anchor = np.array(nodes[["bs", "jammer", "ris"][t % 3]])
                            if t % 3 == 1 and not nominal:
                                anchor = np.array([jx, -25.0, 0.0])  # near the row's own jammer
                            p = anchor + rng.normal(0, 7, 3)
                            p[2] = abs(p[2])
                            if t == 0:
                                p = np.array([0.0, 5.0, 0.0])  # exactly 5 m from the BS, on the ground
                            rows.append(dict(algo=algo, n_elements=n, seed=seed, duration_s=dur, jammer_x=jx,
                                             jammer_y=-25.0, nominal=nominal, episode=ep, t=0.1 * (t + 1), x=p[0],
                                             y=p[1], z=p[2], rate=rng.uniform(0, 5), distance_to_goal=1.0))
    return pd.DataFrame(rows), nodes


@pytest.mark.parametrize("nominal_only", [True, False])
def test_node_proximity_against_a_naive_loop(tmp_path, nominal_only):
    """Closest approach, shares within 2/5/10/20 m, slot counts and mean rate per (system, seed, T, node) against a
    plain loop over the rows of a constructed flight; the jammer measured at each row's own jammer position; a
    schema round trip.  Bug caught: < vs <=, shares over another node's distances, the robustness rows counted,
    the altitude taken from another axis, the nominal jammer used for a robustness row."""
    from risjam.stats.proximity import PROXIMITY_RADII_M, node_proximity_of
    from risjam.storage.schema import NODE_PROXIMITY, TEST_STEPS, read_table, write_table

    raw, nodes = _flight_table(np.random.default_rng(4))
    steps = read_table(write_table(raw, tmp_path / "steps.csv", TEST_STEPS), TEST_STEPS)
    got = node_proximity_of(steps, nodes, nominal_only=nominal_only)
    assert len(got) == 2 * 2 * 2 * 4 and list(got.node.unique()) == list(nodes)
    recs = steps.to_dict("records")
    for row in got.itertuples(index=False):
        sel = [r for r in recs if r["algo"] == row.algo and r["seed"] == row.seed and r["duration_s"] == row.duration_s
               and (r["nominal"] or not nominal_only)]
        dists = []
        for r in sel:
            if row.node == "ground":
                dists.append(r["z"])
                continue
            x, y, z = nodes[row.node]
            if row.node == "jammer":
                x, y = r["jammer_x"], r["jammer_y"]
            dists.append(math.sqrt((r["x"] - x) ** 2 + (r["y"] - y) ** 2 + (r["z"] - z) ** 2))
        total = sum(r["rate"] for r in sel)
        assert row.closest_m == pytest.approx(min(dists), rel=1e-12, abs=1e-12)
        assert row.episodes == 3 and row.slots == len(sel)
        assert row.slots_10m == sum(d <= 10 for d in dists)
        assert row.mean_rate == pytest.approx(total / len(sel), rel=1e-12)
        for radius in PROXIMITY_RADII_M:
            near = sum(r["rate"] for r, d in zip(sel, dists) if d <= radius)
            assert getattr(row, f"share_{radius}m") == pytest.approx(near / total, rel=1e-12, abs=1e-15)
    bs = got[got.node == "bs"]
    assert (bs.closest_m <= 5.0 + 1e-12).all() and bs.share_5m.gt(0).all()  # the slot on the 5 m sphere counts
    assert got[got.node == "ground"].closest_m.eq(0.0).all()  # that slot is on the ground
    read_table(write_table(got, tmp_path / "np.csv", NODE_PROXIMITY), NODE_PROXIMITY)


def test_ris_proximity_is_the_ris_rows_of_node_proximity():
    """Bug caught: the two tables of one measurement drifting apart."""
    from risjam.stats.findings import ris_proximity
    from risjam.stats.proximity import node_proximity_of

    raw, nodes = _flight_table(np.random.default_rng(8))
    ris = ris_proximity(raw, nodes["ris"])
    full = node_proximity_of(raw, nodes)
    sub = full[full.node == "ris"].reset_index(drop=True)
    pd.testing.assert_frame_equal(ris, sub[ris.columns.tolist()])


def test_node_proximity_of_a_results_directory_and_its_entry(tmp_path):
    """``node_proximity(results)`` reads the gathered steps and landmarks; the ``python -m`` entry writes the CSV
    and a bad directory is one line and exit 2.  Bug caught: the landmarks not used for the nodes."""
    from risjam.stats.proximity import main, node_proximity, node_proximity_of
    from risjam.storage.schema import LANDMARKS, NODE_PROXIMITY, TEST_STEPS, read_table, write_table

    raw, nodes = _flight_table(np.random.default_rng(2))
    write_table(raw, tmp_path / "test_steps.csv", TEST_STEPS)
    marks = pd.DataFrame([dict(name=k, x=v[0], y=v[1], z=v[2]) for k, v in nodes.items() if v is not None])
    write_table(marks, tmp_path / "landmarks.csv", LANDMARKS)
    got = node_proximity(tmp_path)
    pd.testing.assert_frame_equal(got, node_proximity_of(read_table(tmp_path / "test_steps.csv", TEST_STEPS), nodes))
    assert main([str(tmp_path)]) == 0
    back = read_table(tmp_path / "node_proximity.csv", NODE_PROXIMITY)
    assert len(back) == len(got)
    assert main([str(tmp_path / "nowhere")]) == 2
