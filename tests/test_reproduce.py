"""Test protocol and `reproduce-all --profile smoke` end to end; a second invocation does no work."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.image import imread

from risjam.protocol.evaluate import evaluate
from risjam.storage.gather import gathered_table, gathered_tables
from risjam.profiles import get_profile
from risjam.orchestration.reproduce import (
    BEYOND,
    PLANNED_SYSTEMS,
    REFERENCE_SYSTEMS,
    ROBUSTNESS_JAMMERS,
    SYSTEMS,
    TD3_B1,
    TRAINED_SYSTEMS,
    beyond_jobs,
    gathered_runs,
    reproduce_all,
    run_name,
)
from risjam.systems.training import load_policy
from risjam.storage.schema import (BEYOND_TABLES, CLAIMS, CONVERGENCE, GOAL_REACH, LANDMARKS, TEST_EPISODES, TEST_STEPS, TRAIN,
                           read_table)

# the systems' (algo, n_elements) as in the tables: Baseline 1 has N = 0, TD3 trained at b = 1 is "td3-b1"
TRAINED = {(a, 0 if a == "baseline1" else n) for a, n in TRAINED_SYSTEMS} | {("td3-b1", 20)}
ALL = TRAINED | set(REFERENCE_SYSTEMS) | set(PLANNED_SYSTEMS)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> tuple[Path, list[str]]:
    out = tmp_path_factory.mktemp("smoke")
    from risjam.stats.report import REPORT_BEGIN, REPORT_END

    (out / "REPORT.md").write_text(f"# hand-written\n\n{REPORT_BEGIN}\nstale\n{REPORT_END}\n\nmore prose\n")
    lines: list[str] = []
    reproduce_all(get_profile("smoke"), out, max_workers=2, echo=lines.append)
    print(lines[-1])  # "reproduce-all finished in ... s" (shown with -s)
    return out, lines


def test_every_table_valid_and_every_system_present(smoke):
    out, _ = smoke
    profile = get_profile("smoke")
    tabs = gathered_tables(out)  # each table is stored once, in its run: gathered from gathered.json's list
    train, eps, steps = tabs["train"], tabs["test_episodes"], tabs["test_steps"]
    read_table(out / "landmarks.csv", LANDMARKS)
    assert len(SYSTEMS) == len(ALL) == 11
    assert set(map(tuple, train[["algo", "n_elements"]].drop_duplicates().to_numpy())) == TRAINED
    assert len(train) == len(TRAINED) * profile.episodes * len(profile.seeds)  # smoke: b1's short schedule = smoke's
    nominal = eps[(eps.jammer_x == -25) & (eps.jammer_y == -25)]
    assert set(map(tuple, nominal[["algo", "n_elements"]].drop_duplicates().to_numpy())) == ALL
    assert len(nominal) == len(ALL) * len(profile.durations_s) * profile.test_episodes
    moved = eps[(eps.jammer_x != -25) | (eps.jammer_y != -25)]
    assert set(moved.algo) == {"td3", "ddpg", "td3-b1"}
    assert len(moved) == 5 * len(ROBUSTNESS_JAMMERS) * len(profile.durations_s) * profile.test_episodes
    # the paper's protocol: the trajectory subset has 300 slots (δ = T/300) per (system, T, jammer, episode)
    per = steps.groupby(["algo", "n_elements", "duration_s", "jammer_x", "jammer_y", "episode"]).size()
    assert (per.to_numpy() == 300).all()
    last_t = steps.groupby(["algo", "duration_s"]).t.max().reset_index()
    assert np.allclose(last_t.t, last_t.duration_s)


def test_references_fly_the_same_protocol(smoke):
    """The three references: no training, the same test episodes and T as the trained systems, one flight."""
    out, _ = smoke
    profile = get_profile("smoke")
    eps, steps = gathered_table(out, "test_episodes"), gathered_table(out, "test_steps")
    refs = eps[eps.algo.isin([a for a, _ in REFERENCE_SYSTEMS])]
    td3 = eps[(eps.algo == "td3") & (eps.n_elements == 20) & (eps.jammer_x == -25)]
    key = ["duration_s", "episode"]
    assert set(map(tuple, refs[key].drop_duplicates().to_numpy())) == set(map(tuple, td3[key].to_numpy()))
    for algo, _ in REFERENCE_SYSTEMS:
        assert not (out / "runs" / run_name(algo, 20) / "train.csv").exists()
        assert (out / "runs" / run_name(algo, 20) / "test" / "DONE").is_file()
    wide = refs.pivot_table(index=key, columns="algo", values="final_distance")
    assert np.allclose(wide.to_numpy(), wide.to_numpy()[:, :1])  # one flight, three RIS settings
    reached = refs.groupby("duration_s").reached.mean().to_dict()
    assert reached == {5.0: 0.0, 30.0: 1.0, 40.0: 1.0}  # 343 m is out of reach in 5 s
    assert np.allclose(refs[refs.duration_s > 5].final_distance, 0.0, atol=1e-3)
    path = steps[steps.algo.isin([a for a, _ in REFERENCE_SYSTEMS])].pivot_table(
        index=["duration_s", "episode", "t"], columns="algo", values="x")
    assert np.allclose(path.to_numpy(), path.to_numpy()[:, :1])
    rate = refs[refs.duration_s == 30.0].groupby("algo").mean_rate.mean()
    assert rate["straight"] < rate["straight-cophase"] <= rate["straight-dinkelbach"] + 1e-9
    assert len(refs) == len(REFERENCE_SYSTEMS) * len(profile.durations_s) * profile.test_episodes


def test_claims_tables_written(smoke):
    out, _ = smoke
    claims = read_table(out / "claims.csv", CLAIMS)
    reach = read_table(out / "goal_reach.csv", GOAL_REACH)
    conv = read_table(out / "convergence.csv", CONVERGENCE)
    assert len(reach) == len(SYSTEMS) and len(conv) == len(TRAINED)
    assert set(claims.group) == {"paper", "reference"}
    assert set(claims.verdict) <= {"Reproduced", "Contradicted", "Inconclusive", "Better", "Worse"}
    assert (claims[claims.group == "paper"].verdict == "Inconclusive").all()  # smoke trains one seed
    assert "Verdict rule" in (out / "claims.md").read_text()


def test_report_section_regenerated_and_prose_kept(smoke):
    """reproduce-all rewrites a report's generated section from the gathered CSVs (verdicts, optimality gap to the
    planner, the beyond-the-paper findings) and keeps the hand-written text around it."""
    from risjam.stats.report import generated_section, report_block
    from risjam.storage.schema import FINDINGS_TABLES, OPTIMALITY_GAP

    out, _ = smoke
    text = (out / "REPORT.md").read_text()
    assert text.startswith("# hand-written\n") and text.endswith("more prose\n") and "stale" not in text
    assert generated_section(out / "REPORT.md") == report_block(out).strip("\n")
    gap = read_table(out / "optimality_gap.csv", OPTIMALITY_GAP)
    assert "baseline3" not in set(gap.algo) and len(gap) == len(SYSTEMS) - 1
    assert "## Beyond the paper" in text and "Not run" not in text  # all four experiments ran in smoke
    for table in FINDINGS_TABLES.values():
        read_table(out / f"{table.name}.csv", table)


def test_all_figures_rendered_nonblank(smoke):
    out, _ = smoke
    for k in range(4, 16):
        img = imread(out / "figures" / f"fig{k}.png")
        assert img.std() > 0.05, f"fig{k} looks blank"
        assert (out / "figures" / f"fig{k}.pdf").stat().st_size > 1000


def test_planner_and_b1_systems(smoke):
    """Baseline 3 plans with the smoke planner settings and flies the protocol; td3-N20-b1 trains with 1-bit phases."""
    import json

    out, _ = smoke
    profile = get_profile("smoke")
    planner = out / "runs" / "baseline3-N20"
    config = json.loads((planner / "config.json").read_text())
    assert config["algo"] == "baseline3" and config["planner"]["draws"] == 1 and config["planner"]["max_iter"] == 5
    assert sorted(p.name for p in (planner / "plans").iterdir()) == sorted(f"T{t:g}.npz" for t in profile.durations_s)
    b1 = json.loads((out / "runs" / TD3_B1.name / "config.json").read_text())
    assert b1["algo"] == "td3" and b1["scenario"]["phase_bits"] == 1 and b1["profile"]["episodes"] == profile.episodes
    assert get_profile("paper").short_episodes == 1500 and TD3_B1.profile(get_profile("paper")).episodes == 1500
    assert TD3_B1.profile(get_profile("paper")).seeds == get_profile("paper").seeds


def test_beyond_tables_written(smoke):
    out, _ = smoke
    tabs = {name: read_table(out / f"{name}.csv", table) for name, table in BEYOND_TABLES.items()}
    assert set(tabs) == {"beyond_csi", "beyond_phase_bits", "beyond_jammer_motion", "beyond_ris_size",
                         "beyond_validity"}
    val = tabs["beyond_validity"]
    assert set(map(tuple, val[["algo", "n_elements"]].drop_duplicates().to_numpy())) == ALL
    assert set(val.model) == {"distance", "evm", "noise", "all", "validated"}  # the bounds, all, the preset
    assert set(val[val.plan == "replanned"].algo) == {"baseline3"}
    assert sorted(val[val.model == "all"].duration_s.unique()) == sorted(get_profile("smoke").durations_s)
    assert (out / "findings_validity.csv").is_file() and (out / "validity_claims.csv").is_file()
    bits = tabs["beyond_phase_bits"]
    b1 = bits[bits.algo == "td3-b1"]
    assert len(b1) and (b1.trained_phase_bits == 1).all() and set(b1.phase_bits) == {0, 1, 2}
    assert (bits[bits.algo == "td3"].trained_phase_bits == 0).all()
    motion = tabs["beyond_jammer_motion"]
    assert set(map(tuple, motion[["algo", "n_elements"]].drop_duplicates().to_numpy())) == ALL
    assert set(motion.jammer_motion) == {"static", "gauss_markov", "patrol"}
    assert set(tabs["beyond_csi"].algo) == {"baseline2"} and set(tabs["beyond_ris_size"].n_elements) == {20, 40}
    assert (motion.groupby(["algo", "n_elements", "jammer_motion"]).size() == get_profile("smoke").test_episodes).all()


def _state(out: Path) -> dict:
    """(mtime, bytes) of everything reproduce-all computes: the run directories and the beyond tables."""
    files = [p for p in (out / "runs").rglob("*") if p.is_file()] + sorted(out.glob("beyond_*"))
    return {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in files}


def test_second_invocation_does_no_work(smoke):
    out, _ = smoke
    before = _state(out)
    lines: list[str] = []
    reproduce_all(get_profile("smoke"), out, max_workers=2, echo=lines.append)
    assert sum(" skipped" in ln and ln.startswith("[") for ln in lines) == len(SYSTEMS)
    assert sum("up to date, skipped" in ln for ln in lines) == len(BEYOND)
    assert not any("completed" in ln or "submitted" in ln for ln in lines)
    assert _state(out) == before


def test_beyond_table_recomputed_when_its_record_differs(smoke):
    """A beyond table is recomputed iff the settings / input runs recorded beside it differ from the wanted ones."""
    import json

    out, _ = smoke
    profile = get_profile("smoke")
    runs = gathered_runs(out / "runs", profile, {})
    assert beyond_jobs(runs, out, profile, lambda s: None) == []
    record = out / "beyond_csi.json"
    kept = record.read_text()
    meta = json.loads(kept)
    meta["inputs"]["settings"]["episodes"] += 1  # made with other settings
    record.write_text(json.dumps(meta))
    assert [j.name for j in beyond_jobs(runs, out, profile, lambda s: None)] == ["beyond-csi"]
    meta = json.loads(kept)
    meta["inputs"]["runs"][0]["policy"] = "0" * 40  # made from another policy
    record.write_text(json.dumps(meta))
    assert [j.name for j in beyond_jobs(runs, out, profile, lambda s: None)] == ["beyond-csi"]
    record.write_text(kept)
    (out / "beyond_ris_size.json").unlink()  # no record: recomputed, and re-recorded
    before = _state(out)
    lines: list[str] = []
    reproduce_all(profile, out, max_workers=2, echo=lines.append)
    assert any("beyond-ris-size completed" in ln for ln in lines), lines
    assert sum("up to date, skipped" in ln for ln in lines) == len(BEYOND) - 1
    after = _state(out)
    changed = {p for p in after if after[p] != before.get(p)}
    assert changed == {out / "beyond_ris_size.csv", out / "beyond_ris_size.json"}
    assert after[out / "beyond_ris_size.csv"][1] == before[out / "beyond_ris_size.csv"][1]  # deterministic
    assert beyond_jobs(runs, out, profile, lambda s: None) == []


def test_test_protocol_is_noise_free_and_deterministic(smoke, tmp_path):
    out, _ = smoke
    run = out / "runs" / run_name("td3", 20)
    a = evaluate(run, [5.0, 10.0], 6, trajectory_episodes=2, out_dir=tmp_path / "a")
    b = evaluate(run, [5.0, 10.0], 6, trajectory_episodes=2, out_dir=tmp_path / "b")
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes()
    eps = pd.read_csv(a[0])
    assert eps.groupby("duration_s").size().to_dict() == {5.0: 6, 10.0: 6}
    # mean rate is sum rate over the 300 slots of every T
    assert np.allclose(eps.mean_rate * 300, eps.sum_rate)
    steps = pd.read_csv(a[1])
    assert steps.episode.nunique() == 2
    # the last slot's distance equals the episode's final distance
    last = steps.sort_values("t").groupby(["duration_s", "episode"]).tail(1).set_index(["duration_s", "episode"])
    merged = eps.set_index(["duration_s", "episode"]).join(last[["distance_to_goal"]], how="inner")
    assert np.allclose(merged.final_distance, merged.distance_to_goal)


def test_policy_is_noise_free(smoke):
    out, _ = smoke
    policy = load_policy(out / "runs" / run_name("ddpg", 40))
    obs = np.random.default_rng(0).standard_normal((1, 5, policy.obs_dim)).astype(np.float32)
    assert np.array_equal(policy.act(obs), policy.act(obs))
    assert policy.act(obs).shape == (1, 5, 43)


def test_runs_adding_seeds_stay_listed_and_only_validity_flies_them(smoke, tmp_path):
    """More seeds of a system (``risjam results add-seeds``) through reproduce-all: left out (with a notice) until
    listed; once listed, kept right after their system with the same index, so the verdicts get their seeds.
    Validity extends its table by their cases only: a planted value in a kept row survives (a recomputation would
    restore it); the other beyond tables are untouched; a further invocation does no work.  Bugs caught: the added
    run re-sorted or given its default test (index rewritten), validity recomputed, csi re-run on the new seeds."""
    import json
    import shutil

    from risjam.orchestration.reproduce import system_job
    from risjam.storage.gather import INDEX, add_seeds, indexed_runs
    from risjam.storage.schema import BEYOND_VALIDITY, write_table

    src, _ = smoke
    out = tmp_path / "results"
    shutil.copytree(src, out)
    profile = get_profile("smoke")
    b1 = next(s for s in SYSTEMS if s.algo == "baseline1")
    run = Path(system_job("baseline1", b1.n, profile.replace(seeds=(7,)).to_dict(), {}, str(out / "runs" / "more")))
    notes: list[str] = []
    assert run not in [r.path for r in gathered_runs(out / "runs", profile, {}, notice=notes.append)]
    assert len(notes) == 1 and "more seeds of baseline1-N0, not listed" in notes[0]

    add_seeds(out, [run])
    index = (out / INDEX).read_bytes()
    names = [r.path.name for r in indexed_runs(out)]
    assert names[names.index(b1.name) + 1] == b1.name  # the added run right after its system
    validity = read_table(out / "beyond_validity.csv", BEYOND_VALIDITY)
    planted = validity.copy()
    planted.loc[0, "mean_rate"] = -1.0  # a kept row: survives an extension, not a recomputation
    write_table(planted, out / "beyond_validity.csv", BEYOND_VALIDITY)
    before = _state(out)
    lines: list[str] = []
    reproduce_all(profile, out, max_workers=2, echo=lines.append)
    assert (out / INDEX).read_bytes() == index
    assert sum("up to date, skipped" in ln for ln in lines) == len(BEYOND) - 1, lines
    assert any("beyond-validity completed" in ln for ln in lines), lines
    after = _state(out)
    changed = {p for p in after if after[p] != before.get(p)}
    assert changed and {p.name.split(".")[0] for p in changed} == {"beyond_validity"}  # its .csv(.gz), .json
    got = read_table(out / "beyond_validity.csv", BEYOND_VALIDITY)
    new = (got.algo == "baseline1") & (got.seed == 7)
    assert new.any() and set(got[new].model) == set(validity.model)
    pd.testing.assert_frame_equal(got[~new].reset_index(drop=True), planted)  # every old row kept, none re-flown
    claims = read_table(out / "claims.csv", CLAIMS)  # the verdicts have the added seed
    assert set(claims.loc[claims.system_b == "baseline1 N=0", "seeds_b"]) == {2}
    record = json.loads((out / "beyond_validity.json").read_text())["inputs"]["runs"]
    assert [r["run"] for r in record].count("runs/more/baseline1-N0") == 1

    lines = []
    before = _state(out)
    reproduce_all(profile, out, max_workers=2, echo=lines.append)
    assert sum("up to date, skipped" in ln for ln in lines) == len(BEYOND)
    assert _state(out) == before and (out / INDEX).read_bytes() == index
