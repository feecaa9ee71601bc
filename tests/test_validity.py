"""The validity experiment (Fig 16): every system re-tested under each physical bound, Baseline 3 re-planned, and the
claims decided again under the bounded model.

References independent of the code under test: the test protocol itself (a bound that does not bind must give its
rows bit for bit: same machine, same episodes), the closed-form SINR ceiling log2(1 + 1/(2κ²)) of the EVM model,
naive pandas means, and synthetic claims whose flip is built in by one seed.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from risjam.cli import app
from risjam.errors import RisjamError
from risjam.protocol import validity as pv
from risjam.scenario import load_scenario
from risjam.stats import validity as sv
from risjam.stats.claims import claims_for, evaluate_claims
from risjam.stats.measures import system_scores
from risjam.storage.schema import BEYOND_VALIDITY, TEST_EPISODES, read_table

runner = CliRunner()
SMOKE_PLANNER = {"draws": "1", "starts": "straight", "max_iter": "5", "rounds": "1", "evaluate_dinkelbach": "false"}
T = 3.0
EPISODES = 4


def _digests(path: Path) -> dict[str, str]:
    return {str(p.relative_to(path)): hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(path.rglob("*"))
            if p.is_file()}


def _tiny(root: Path, **scenario) -> tuple[Path, pd.DataFrame]:
    """A results directory with tiny td3 / baseline1 runs, the co-phased reference and a token Baseline 3 plan (N = 4,
    T = 3 s), and their test episodes at T = 2 and 3 s."""
    from risjam.profiles import get_profile
    from risjam.protocol.evaluate import evaluate
    from risjam.systems.planner import planner_config
    from risjam.systems.training import train
    from risjam.systems.untrained import planner_run_dir, reference_run

    sc = load_scenario(n_x=2, n_y=2, horizon_s=2.0, **scenario)
    prof = get_profile("smoke").replace(episodes=2, warmup_steps=20)
    for algo in ("td3", "baseline1"):
        train(algo, sc, prof, root / "runs", progress=False)
    reference_run("straight-cophase", sc, root / "runs")
    planner_run_dir(sc, root / "runs", [T], planner_config(SMOKE_PLANNER))
    te = pd.concat([read_table(evaluate(r, [2.0, T], EPISODES)[0], TEST_EPISODES)
                    for r in sorted((root / "runs").iterdir())], ignore_index=True)
    return root, te


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return _tiny(tmp_path_factory.mktemp("validity"))


def _key(df: pd.DataFrame) -> pd.DataFrame:
    cols = ["algo", "n_elements", "seed", "duration_s", "episode", "mean_rate", "final_distance", "reached"]
    return df[cols].sort_values(cols[:5]).reset_index(drop=True)


def test_a_bound_that_does_not_bind_gives_the_test_protocol_bit_for_bit(tiny, tmp_path):
    root, te = tiny
    inert = {"distance": {"ris_min_distance_m": 0.0}, "noise": {"noise_dbm": -169.0}}  # the paper's values
    df = read_table(pv.run_validity(root, tmp_path, inert, episodes=EPISODES, duration_s=T, grid_durations=(2.0,),
                                    presets=()), BEYOND_VALIDITY)
    assert set(df.model) == {"distance", "noise", "all"}
    paper = te[te.nominal]
    for (model, plan), g in df.groupby(["model", "plan"]):
        flown = set(zip(g.algo, g.duration_s))
        want = paper[[k in flown for k in zip(paper.algo, paper.duration_s)]]
        pd.testing.assert_frame_equal(_key(g), _key(want), check_exact=True, check_dtype=False)
    # the re-plan of the paper's model with the same settings is the committed plan
    assert set(df[df.plan == "replanned"].algo) == {"baseline3"}


def test_each_bound_moves_the_rates_the_way_its_model_says(tiny, tmp_path):
    root, te = tiny
    kappa = 0.5
    bounds = {"evm": {"evm": kappa}, "noise": {"noise_dbm": -60.0}}
    df = read_table(pv.run_validity(root, tmp_path, bounds, episodes=EPISODES, duration_s=T, grid_durations=()),
                    BEYOND_VALIDITY)
    paper = te[te.nominal & np.isclose(te.duration_s, T)].set_index(["algo", "seed", "episode"]).mean_rate
    ceiling = np.log2(1 + 1 / (2 * kappa**2))  # the SINR ceiling 1/(2κ²) of distortion noise at both ends
    for model in ("evm", "noise", "all"):
        g = df[(df.model == model) & (df.plan == "committed")].set_index(["algo", "seed", "episode"]).mean_rate
        assert (g < paper.loc[g.index]).all(), model  # more impairment, less rate: every episode
    evm_rows = df[df.model.isin(["evm", "all"])]
    assert (evm_rows.mean_rate <= ceiling).all()
    assert np.allclose(df[df.model == "evm"].evm, kappa) and np.allclose(df[df.model == "all"].noise_dbm, -60.0)


def test_the_distance_bound_changes_a_flight_that_passes_inside_it(tmp_path):
    """A start 3.5 m from q_R: inside a 10 m bound the R-U link is evaluated at 10 m, so the rate drops; a bound
    below the closest approach changes nothing."""
    from risjam.systems.untrained import reference_run

    sc = load_scenario(n_x=2, n_y=2, horizon_s=1.0, q_start=[48.0, 48.0, 28.0], q_goal=[60.0, 60.0, 30.0])
    reference_run("straight-cophase", sc, tmp_path / "runs")
    bounds = {"near": {"ris_min_distance_m": 10.0}, "far": {"ris_min_distance_m": 0.5}}
    df = read_table(pv.run_validity(tmp_path, tmp_path, bounds, episodes=EPISODES, duration_s=1.0, grid_durations=()),
                    BEYOND_VALIDITY)
    from risjam.protocol.evaluate import evaluate

    paper = read_table(evaluate(tmp_path / "runs" / "straight-cophase-N4", [1.0], EPISODES)[0], TEST_EPISODES)
    near, far = (df[df.model == m].sort_values("episode").mean_rate.to_numpy() for m in ("near", "far"))
    p = paper.sort_values("episode").mean_rate.to_numpy()
    assert (near < p).all()
    np.testing.assert_array_equal(far, p)


def test_the_committed_plan_cache_is_never_written_and_replans_are_reused(tiny, tmp_path, monkeypatch):
    root, _ = tiny
    committed = root / "runs" / "baseline3-N4"
    before = _digests(committed)
    bounds = {"evm": {"evm": 0.3}}
    pv.run_validity(root, tmp_path, bounds, episodes=2, duration_s=T, grid_durations=(), presets=())
    assert _digests(committed) == before
    replans = sorted(p.name for p in (tmp_path / pv.REPLAN_DIR).iterdir())
    assert replans == ["baseline3-N4-all", "baseline3-N4-evm"]
    cfg = json.loads((tmp_path / pv.REPLAN_DIR / "baseline3-N4-evm" / "config.json").read_text())
    assert cfg["scenario"]["evm"] == 0.3 and cfg["planner"]["max_iter"] == 5  # the run's recorded settings

    import risjam.systems.planner as planner

    def no_planning(*a, **k):
        raise AssertionError("re-planned although the plan is cached")

    monkeypatch.setattr(planner, "plan", no_planning)
    pv.run_validity(root, tmp_path, bounds, episodes=2, duration_s=T, grid_durations=(),
                    presets=())  # the same out: cached
    with pytest.raises(AssertionError, match="re-planned"):  # and the patch does bite where nothing is cached
        pv.run_validity(root, tmp_path / "other", bounds, episodes=2, duration_s=T, grid_durations=(), presets=())


def test_all_bounds_fly_the_grid_for_the_claims_systems_only(tiny, tmp_path):
    root, _ = tiny
    df = read_table(pv.run_validity(root, tmp_path, {"evm": {"evm": 0.1}}, episodes=2, duration_s=T,
                                    grid_durations=(2.0, T), replan=False), BEYOND_VALIDITY)
    grid = df[np.isclose(df.duration_s, 2.0)]
    assert set(grid.model) == {"all"}
    assert set(grid.algo) == {"td3", "baseline1", "straight-cophase"}  # not the planner
    assert (df.plan == "committed").all()


@pytest.mark.parametrize("bounds, needle", [({"evm": {"evm": 1.5}}, "evm"),
                                            ({"d": {"ris_min_distance_m": -1.0}}, "ris_min_distance_m"),
                                            ({"all": {"evm": 0.1}}, "all"), ({}, "bound")])
def test_a_bad_bound_is_an_error_before_any_rollout(tiny, tmp_path, bounds, needle):
    root, _ = tiny
    with pytest.raises(RisjamError, match=needle):
        pv.run_validity(root, tmp_path, bounds, episodes=2, duration_s=T)
    assert not any(tmp_path.iterdir())


def test_cli_rejects_a_bad_bound_in_one_line(tmp_path):
    r = runner.invoke(app, ["beyond", "validity", "--evm", "1.5", "--results", str(tmp_path)])
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "evm" in lines[0], r.output


# ------------------------------------------------------------------------------------------------ the statistics
def _episodes(rates: dict[tuple[str, int], list[float]], episodes: int = 50, duration: float = 30.0,
              seed: int = 0) -> pd.DataFrame:
    """Synthetic nominal test episodes: per (algo, N) a list of per-seed mean rates, plus small episode noise."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(0, 0.01, episodes)  # common random numbers: the same per episode for every system
    rows = []
    for (algo, n), per_seed in rates.items():
        for s, r in enumerate(per_seed):
            rate = r + noise
            rows.append(pd.DataFrame({"algo": algo, "n_elements": n, "seed": s, "duration_s": duration,
                                      "episode": np.arange(episodes), "mean_rate": rate,
                                      "final_distance": 50.0 + 0 * rate, "reached": 0, "nominal": True}))
    return pd.concat(rows, ignore_index=True)


def _validity_of(bounded: pd.DataFrame, model: str = "all") -> pd.DataFrame:
    return bounded.drop(columns="nominal").assign(plan="committed", model=model, ris_min_distance_m=10.0, evm=0.08,
                                                  noise_dbm=-109.0)


EMPTY_CONV = pd.DataFrame({"algo": pd.Series(dtype=str), "n_elements": pd.Series(dtype=int),
                           "seed": pd.Series(dtype=int)})


def test_a_flip_names_the_seed_that_causes_it():
    paper = _episodes({("td3", 20): [2.0, 2.1, 1.9, 2.0, 2.05], ("baseline1", 0): [1.0, 1.0, 1.05, 0.95, 1.0]})
    # under the bounds four TD3 seeds keep their lead, seed 4 loses all of it (it earned its rate at the RIS)
    bounded = _episodes({("td3", 20): [2.0, 2.1, 1.9, 2.0, -6.0], ("baseline1", 0): [1.0, 1.0, 1.05, 0.95, 1.0]})
    scores = system_scores(paper, 400)
    claims, _ = evaluate_claims(claims_for(scores), scores, EMPTY_CONV)
    row = claims.set_index("claim_id").loc["ris-rate-td3-20-30"]
    assert row.verdict == "Reproduced"
    out = sv.validity_claims(_validity_of(bounded), claims, EMPTY_CONV, n_boot=400).set_index("claim_id")
    r = out.loc["ris-rate-td3-20-30"]
    assert r.flipped and r.bounded_verdict == "Inconclusive"
    assert r.cause == "td3 N=20 seed 4"
    from risjam.stats.report import validity_markdown

    eff = sv.validity_effects(_validity_of(bounded), paper, 30.0, n_boot=200)
    md = validity_markdown(eff, out.reset_index())
    assert "| ris-rate-td3-20-30 |" in md and "td3 N=20 seed 4" in md and "**Inconclusive**" in md
    # an unchanged claim: not flipped, no cause
    same = sv.validity_claims(_validity_of(paper), claims, EMPTY_CONV, n_boot=400).set_index("claim_id")
    assert not same.flipped.any() and (same.cause == "").all()
    assert (same.bounded_verdict == claims.set_index("claim_id").verdict).all()


def test_effects_are_paired_differences_and_the_gap_is_against_the_replan():
    paper = _episodes({("td3", 20): [2.0, 2.2], ("baseline3", 20): [7.0]})
    bounded = _episodes({("td3", 20): [1.5, 1.9], ("baseline3", 20): [2.0]}, seed=1)
    val = _validity_of(bounded, "evm")
    replanned = val[val.algo == "baseline3"].assign(plan="replanned", mean_rate=lambda d: d.mean_rate + 1.0)
    val = pd.concat([val, replanned], ignore_index=True)
    eff = sv.validity_effects(val, paper, 30.0, n_boot=400).set_index(["algo", "plan"])
    td3 = eff.loc[("td3", "committed")]
    naive_b = bounded[bounded.algo == "td3"].mean_rate.mean()
    naive_p = paper[paper.algo == "td3"].mean_rate.mean()
    assert np.isclose(td3.rate, naive_b) and np.isclose(td3.paper_rate, naive_p)
    assert np.isclose(td3["diff"], naive_b - naive_p) and td3.ci_lo <= td3["diff"] <= td3.ci_hi
    planner = replanned.mean_rate.mean()
    assert np.isclose(td3.planner_rate, planner) and np.isclose(td3.fraction, naive_b / planner)
    b3 = eff.loc[("baseline3", "committed")]  # the committed plan under the bound, against the re-plan
    assert np.isclose(b3.fraction, bounded[bounded.algo == "baseline3"].mean_rate.mean() / planner)
    rp = eff.loc[("baseline3", "replanned")]  # the re-plan against the committed plan under the paper's model
    assert np.isclose(rp.paper_rate, 7.0, atol=0.01) and np.isclose(rp.rate, planner) and rp.fraction == 1.0


def test_the_gap_takes_the_better_of_the_two_plans():
    """A re-plan that earns less than the committed plan under the same bound (a local optimum) is not the
    reference: the gap is against the committed plan, and planner_plan says so."""
    paper = _episodes({("td3", 20): [2.0, 2.2], ("baseline3", 20): [7.0]})
    bounded = _episodes({("td3", 20): [1.5, 1.9], ("baseline3", 20): [3.0]}, seed=1)
    val = _validity_of(bounded, "all")
    worse = val[val.algo == "baseline3"].assign(plan="replanned", mean_rate=lambda d: d.mean_rate - 0.5)
    eff = sv.validity_effects(pd.concat([val, worse], ignore_index=True), paper, 30.0, n_boot=200)
    eff = eff.set_index(["algo", "plan"])
    committed = bounded[bounded.algo == "baseline3"].mean_rate.mean()
    assert (eff.planner_plan == "committed").all() and np.allclose(eff.planner_rate, committed)
    assert np.isclose(eff.loc[("td3", "committed")].fraction, bounded[bounded.algo == "td3"].mean_rate.mean()
                      / committed)
    assert eff.loc[("baseline3", "committed")].fraction == 1.0
    assert np.isclose(eff.loc[("baseline3", "replanned")].fraction, (committed - 0.5) / committed)


def test_the_cli_defaults_are_the_experiments_bounds():
    """`risjam beyond validity` spells its defaults out (Typer needs them at import); they must be BOUNDS and
    GRID_DURATIONS.  Bug caught: one of the two edited without the other."""
    import inspect

    from risjam.cli import beyond_validity_cmd

    params = inspect.signature(beyond_validity_cmd).parameters
    assert params["distance"].default == pv.BOUNDS["distance"]["ris_min_distance_m"]
    assert params["evm"].default == pv.BOUNDS["evm"]["evm"]
    assert params["noise_dbm"].default == pv.BOUNDS["noise"]["noise_dbm"]
    assert [float(t) for t in params["grid"].default.split(",")] == list(pv.GRID_DURATIONS)
    assert params["presets"].default.split(",") == list(pv.PRESET_MODELS)


def test_a_preset_model_has_the_preset_files_keys_and_stays_out_of_all():
    """The validated model is the preset file's keys, read from the file; "all" is still the union of the bounds.
    Bugs caught: the preset folded into "all", a preset named like a bound, an empty preset accepted."""
    import tomllib

    from risjam.scenario import preset_path

    named = pv.models(pv.BOUNDS, ("validated",))
    assert named["validated"] == tomllib.loads(preset_path("validated").read_text())
    assert named[pv.ALL] == pv.models(pv.BOUNDS)[pv.ALL] == {k: v for b in pv.BOUNDS.values() for k, v in b.items()}
    assert list(named) == [*pv.BOUNDS, pv.ALL, "validated"]
    with pytest.raises(RisjamError, match="name of a bound"):
        pv.models({"validated": {"evm": 0.1}}, ("validated",))
    with pytest.raises(RisjamError, match="sets no scenario key"):
        pv.models(pv.BOUNDS, ("paper",))


def test_the_validated_model_flies_what_the_test_protocol_flies_under_the_preset(tmp_path):
    """A fixed flight (the co-phased straight reference) re-tested under the validated model gives, episode for
    episode, what the test protocol gives for the same reference made under ``--scenario validated``. The flight
    starts within 10 m of the BS, the jammer and the RIS, so that every link bound binds, and EVM and noise do: each
    key reverted to the paper's value alone changes the protocol's rates. A straight flight from 5 m to 5 m never
    meets the floor, so for z_min_m the test checks that the scenario validity flies is the preset's, key for key.
    The reference: the protocol on a run whose own scenario is the preset. Bugs caught: a preset key dropped on the
    way to the simulator, the paper's model flown under the preset's name."""
    import tomllib

    from risjam.protocol.evaluate import evaluate
    from risjam.scenario import preset_path
    from risjam.storage.schema import TEST_STEPS
    from risjam.systems.untrained import reference_run

    shape = dict(n_x=2, n_y=2, horizon_s=2.0, q_start=[6.0, 0.0, 5.0], q_goal=[30.0, 0.0, 5.0],
                 q_jammer=[6.0, -6.0, 0.0], q_ris=[6.0, 6.0, 8.0])
    paper_default = load_scenario().to_dict()

    def protocol(root: Path, **keys):
        reference_run("straight-cophase", load_scenario(**{**shape, **keys}), root / "runs")
        paths = evaluate(root / "runs" / "straight-cophase-N4", [2.0], EPISODES)
        ep = read_table(paths[0], TEST_EPISODES)
        return ep[ep.nominal].sort_values("episode"), read_table(paths[1], TEST_STEPS)

    paper_root = tmp_path / "paper"
    protocol(paper_root)
    preset = tomllib.loads(preset_path("validated").read_text())
    want, _ = protocol(tmp_path / "preset", **preset)
    df = read_table(pv.run_validity(paper_root, tmp_path / "out", {"evm": {"evm": 0.0}}, episodes=EPISODES,
                                    duration_s=2.0, grid_durations=()), BEYOND_VALIDITY)
    got = df[df.model == "validated"].sort_values("episode")
    np.testing.assert_array_equal(got.mean_rate.to_numpy(), want.mean_rate.to_numpy())
    np.testing.assert_array_equal(got.final_distance.to_numpy(), want.final_distance.to_numpy())
    flown = pv.bounded(load_scenario(**shape), pv.models({}, ("validated",))["validated"])
    assert flown.to_dict() == load_scenario(path="validated", **shape).to_dict()
    for key in set(preset) - {"z_min_m"}:  # each other key binds on this flight
        other, _ = protocol(tmp_path / f"no-{key}", **{**preset, key: paper_default[key]})
        assert not np.array_equal(other.mean_rate.to_numpy(), want.mean_rate.to_numpy()), f"{key} does not bind"


def test_extend_flies_only_what_the_table_lacks_and_gives_the_rows_of_a_full_run(tiny, tmp_path, monkeypatch):
    """A table made without the preset, extended with it, equals the table made with it in one go (row for row;
    same machine), and the extension flies only the preset's cases.  Changed settings are refused and leave the
    table as it was.  Bugs caught: every case flown again, old rows dropped, a model's rows reused under other
    keys, a table of other episodes extended."""
    root, _ = tiny
    bounds = {"evm": {"evm": 0.3}}
    kw = dict(episodes=2, duration_s=T, grid_durations=(2.0,))
    full = read_table(pv.run_validity(root, tmp_path / "full", bounds, **kw), BEYOND_VALIDITY)
    part = tmp_path / "part"
    pv.run_validity(root, part, bounds, presets=(), inputs={"made": "by reproduce-all"}, **kw)
    flown = []
    real_fly = pv.fly

    def counting_fly(policy, sim, episodes):
        flown.append(sim.sc.z_min_m)
        return real_fly(policy, sim, episodes)

    monkeypatch.setattr(pv, "fly", counting_fly)
    ext = read_table(pv.run_validity(root, part, bounds, extend=True, **kw), BEYOND_VALIDITY)
    cols = ["model", "plan", "algo", "n_elements", "duration_s", "seed", "episode"]
    pd.testing.assert_frame_equal(ext.sort_values(cols).reset_index(drop=True),
                                  full.sort_values(cols).reset_index(drop=True), check_exact=True)
    assert flown and set(flown) == {5.0}  # only the validated model's flights (its 5 m floor)
    meta = json.loads((part / "beyond_validity.json").read_text())
    assert set(meta["models"]) == {"evm", "all", "validated"}
    assert meta["inputs"] == {"made": "by reproduce-all"}  # the same runs: the record of the inputs still holds
    before = (part / "beyond_validity.csv").read_bytes()
    with pytest.raises(RisjamError, match="episodes = 2, not 3"):
        pv.run_validity(root, part, bounds, extend=True, **{**kw, "episodes": 3})
    with pytest.raises(RisjamError, match="model 'evm' was"):
        pv.run_validity(root, part, {"evm": {"evm": 0.2}}, extend=True, **kw)
    assert (part / "beyond_validity.csv").read_bytes() == before
