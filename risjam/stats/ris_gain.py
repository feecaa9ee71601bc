"""The RIS gain of the optimal flight beside the learners' RIS gains (issue #31 item 2; schema ``RIS_GAIN_OPTIMAL``,
``results/ris_gain_optimal.csv``).

Without it "no learner gets the RIS gain" has no reference: Baseline 3's rate mixes what the RIS adds and what the
flight earns.  The planner plans N = 0 (``ris = false``: Baseline 1's physics), N = 20 and N = 40 under each model,
with the same settings and test protocol, so per model and T

* planner gain = rate(baseline3 N) - rate(baseline3 N=0), with a paired episode-bootstrap CI (the same 500 test
  episodes, fading keys (TEST_STREAM, e), for every system: common random numbers; one non-learned run, no seed
  stage);
* a learner's gain = rate(learner N) - rate(baseline1 N=0), with the REPORT's Welch t CI over per-seed means
  (``statistics.decide``, as the claims ``ris-rate-*``; the learners are those of the gathered reproduction, trained
  and tested on the paper's model).

Where the plans are: ``<results>/optimal/<model>/baseline3-N<n>/`` (``risjam baseline planner --N <n> --profile
paper --scenario <model> --out <results>/optimal/<model>``; ``--N 0`` plans without the RIS), and for the paper's
model at N = 20 the committed Baseline 3, ``<results>/runs/baseline3-N20``, when ``optimal/paper`` has none.  Every
plan of a model must have been made on that model (its preset, ``risjam/presets/<model>.toml``, at its N) with the
same planner settings as the model's other plans, or the table is not written.  Pure functions over tables
(:func:`planner_rows`, :func:`learner_rows`), one reader (:func:`compute`) and one writer (:func:`write`;
``python -m risjam.stats.ris_gain``).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.stats.statistics import (N_BOOT, Term, common_episodes, decide, episode_counts, episode_term,
                                     is_learned, system_label)
from risjam.storage.gather import GatheredRun, gather, indexed_runs, tables
from risjam.storage.schema import RIS_GAIN_OPTIMAL, validate, write_table

OPTIMAL_DIR = "optimal"  # <results>/optimal/<model>/baseline3-N<n>
PLANNER = "baseline3"
COMMITTED_PLAN = ("paper", 20, "runs/baseline3-N20")  # the committed Baseline 3: the paper's model at N = 20
LEARNER_MODEL = "paper"  # the model the gathered learners were trained and tested on
LEARNER_REFERENCE = ("baseline1", 0)  # the learners' system without the RIS
GAIN_WORDS = ("Gain", "Loss", "Inconclusive")  # verdict on the gain's CI, in the direction "the RIS raises the rate"
NONE = "none"  # the reference and verdict of a reference's own row
TABLE = "ris_gain_optimal.csv"
_RUN = re.compile(rf"^{PLANNER}-N(\d+)$")


def planner_runs(results: str | Path) -> dict[str, dict[int, Path]]:
    """The plans of the table: model -> N -> run directory (``optimal/<model>/baseline3-N<n>``, and the committed
    Baseline 3 for the paper's model at N = 20 when ``optimal/paper`` has no N = 20 plan).  A model directory with
    no N = 0 plan is a RisjamError (there is no gain to take without it)."""
    results = Path(results)
    root = results / OPTIMAL_DIR
    found: dict[str, dict[int, Path]] = {}
    for model_dir in sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []:
        runs = {int(m.group(1)): p for p in sorted(model_dir.iterdir())
                if (m := _RUN.match(p.name)) and (p / "config.json").is_file()}
        if runs:
            found[model_dir.name] = runs
    model, n, rel = COMMITTED_PLAN
    if model in found and n not in found[model] and (results / rel / "config.json").is_file():
        found[model][n] = results / rel
    if not found:
        raise RisjamError(f"ris gain: no plans in {root} (plan them with `risjam baseline planner --N 0 --profile "
                          f"paper --scenario paper --out {root / 'paper'}`, and N = 20, 40)")
    for model, runs in found.items():
        if 0 not in runs:
            raise RisjamError(f"ris gain: model {model!r} has plans at N = {', '.join(map(str, sorted(runs)))} but no "
                              f"N = 0 plan ({root / model / (PLANNER + '-N0')}): plan it with `risjam baseline "
                              f"planner --N 0 --profile paper --scenario {model} --out {root / model}`")
    return found


def check_plans(model: str, runs: Mapping[int, GatheredRun]) -> None:
    """Every plan of ``model`` is Baseline 3 made on that model's preset at its N (N = 0: ``ris = false``), and all
    share one set of planner settings: otherwise their difference is not the RIS's (a RisjamError naming the run)."""
    from risjam.scenario import load_scenario, scenario_from_record

    settings = None
    for n, run in sorted(runs.items()):
        config = run.config
        where = f"ris gain: {run.path.name} of model {model!r}"
        if config.get("algo") != PLANNER or int(config.get("n_elements", -1)) != n:
            raise RisjamError(f"{where} is not Baseline 3 at N = {n} (algo {config.get('algo')!r}, "
                              f"n_elements {config.get('n_elements')!r})")
        made = scenario_from_record(config["scenario"])
        want = load_scenario({"N": n} if n else {}, path=model)
        want = want if n else want.replace(ris=False, n_x=made.n_x, n_y=made.n_y)  # no RIS: its size is moot
        if made != want:
            diff = sorted(k for k, v in made.to_dict().items() if want.to_dict()[k] != v)
            raise RisjamError(f"{where} was not planned on the {model!r} preset (differs in {', '.join(diff)})")
        if settings is not None and config.get("planner") != settings:
            raise RisjamError(f"{where}: planner settings differ from the model's other plans")
        settings = config.get("planner")


def _nominal(episodes: pd.DataFrame) -> pd.DataFrame:
    return episodes[episodes["nominal"].astype(bool)]


def _row(model: str, algo: str, n: int, duration: float, term: Term, sub: pd.DataFrame, key: str) -> dict:
    """The columns of one system at T from its term (per-seed rates with episode replicates) and its episodes."""
    rate = decide([term], [], +1, key)
    return {"model": model, "algo": algo, "n_elements": int(n), "duration_s": float(duration),
            "learned": int(term.learned), "seeds": int(term.point.size),
            "episodes": int(sub.groupby("seed")["episode"].nunique().min()), "rate": float(term.point.mean()),
            "rate_ci_lo": float(rate["ci_lo"]), "rate_ci_hi": float(rate["ci_hi"]),
            "final_distance": float(sub["final_distance"].mean()), "reached": float(sub["reached"].mean())}


def _gain(row: dict, term: Term, reference: Term, name: str, key: str) -> dict:
    """``row`` with the gain over ``reference`` (statistics.decide: Welch over seeds, or the paired episode
    bootstrap when neither side is learned)."""
    g = decide([term], [reference], +1, key, GAIN_WORDS)
    return {**row, "reference": name, "reference_rate": float(reference.point.mean()), "gain": float(g["diff"]),
            "gain_ci_lo": float(g["ci_lo"]), "gain_ci_hi": float(g["ci_hi"]), "gain_p": float(g["p_value"]),
            "verdict": str(g["verdict"])}


def _reference(row: dict) -> dict:
    nan = float("nan")
    return {**row, "reference": NONE, "reference_rate": nan, "gain": nan, "gain_ci_lo": nan, "gain_ci_hi": nan,
            "gain_p": nan, "verdict": NONE}


def planner_rows(model: str, episodes: Mapping[int, pd.DataFrame], n_boot: int = N_BOOT) -> list[dict]:
    """The planner's rows of one model: per N (``episodes``: N -> its test_episodes table) and T, its mean rate with
    the episode-bootstrap CI, final distance and goal reach, and its gain over N = 0 on the paired test episodes."""
    if 0 not in episodes:
        raise RisjamError(f"ris gain: model {model!r} has no N = 0 plan")
    nominal = {n: _nominal(e) for n, e in episodes.items()}
    durations = sorted(set.intersection(*(set(np.round(e["duration_s"].unique(), 9)) for e in nominal.values())))
    if not durations:
        raise RisjamError(f"ris gain: the plans of model {model!r} share no tested T")
    rows = []
    for dur in durations:
        at = {n: e[np.isclose(e["duration_s"], dur)] for n, e in nominal.items()}
        common = common_episodes(*at.values())
        if common.size == 0:
            raise RisjamError(f"ris gain: the plans of model {model!r} share no test episode at T = {dur:g} s")
        counts = episode_counts(dur, common.size, n_boot)
        terms = {}
        for n, sub in at.items():
            if sub["seed"].nunique() != 1:
                raise RisjamError(f"ris gain: the plan of model {model!r} at N = {n} has {sub['seed'].nunique()} seeds")
            values = sub.set_index("episode")["mean_rate"].reindex(common).to_numpy(float)[None, :]
            terms[n] = episode_term(system_label(PLANNER, n), values, counts, learned=False)
        for n in sorted(at):
            sub = at[n][at[n]["episode"].isin(common)]
            key = f"ris-gain-{model}-{PLANNER}-{n}-{dur:g}"
            row = _row(model, PLANNER, n, dur, terms[n], sub, key)
            rows.append(_reference(row) if n == 0 else _gain(row, terms[n], terms[0], system_label(PLANNER, 0), key))
    return rows


def learner_rows(nominal: pd.DataFrame, durations: Sequence[float], model: str = LEARNER_MODEL,
                 n_boot: int = N_BOOT) -> list[dict]:
    """The learners' rows at the T of ``durations`` (``nominal``: gathered test episodes at the nominal jammer):
    Baseline 1 (the reference) and every learned system with a RIS, each with its gain over Baseline 1 by the
    REPORT's rule (``statistics.decide`` on per-seed means, as the claims ``ris-rate-*``)."""
    from risjam.stats.measures import system_scores, test_term

    scores = system_scores(nominal, n_boot)
    ref_name = system_label(*LEARNER_REFERENCE)
    if ref_name not in scores:
        return []
    systems = [(s.algo, s.n_elements) for s in scores.values() if s.learned and s.n_elements > 0]
    rows = []
    for dur in durations:
        if not np.isclose(scores[ref_name].durations, dur).any():
            continue
        ref = test_term(scores[ref_name], "mean_rate", float(dur), [float(dur)])
        at = nominal[np.isclose(nominal["duration_s"], dur)]
        pick = lambda a, n: at[(at["algo"] == a) & (at["n_elements"] == n)]  # noqa: E731
        rows.append(_reference(_row(model, *LEARNER_REFERENCE, dur, ref, pick(*LEARNER_REFERENCE),
                                    f"ris-gain-{ref_name}-{dur:g}")))
        for algo, n in sorted(systems):
            sc = scores[system_label(algo, n)]
            if not np.isclose(sc.durations, dur).any():
                continue
            term = test_term(sc, "mean_rate", float(dur), [float(dur)])
            key = f"ris-gain-{algo}-{n}-{dur:g}"
            rows.append(_gain(_row(model, algo, n, dur, term, pick(algo, n), key), term, ref, ref_name, key))
    return rows


def _check_learner_model(results: Path, model: str) -> None:
    """The gathered learned runs were trained on ``model`` (its preset; the RIS keys and phase bits aside)."""
    from risjam.scenario import load_scenario, scenario_from_record

    want = load_scenario(path=model)
    for run in indexed_runs(results) or []:
        if not is_learned(str(run.config.get("algo"))):
            continue
        made = scenario_from_record(run.config["scenario"])
        made = made.replace(ris=want.ris, n_x=want.n_x, n_y=want.n_y, phase_bits=want.phase_bits)
        if made != want:
            raise RisjamError(f"ris gain: the learned run {run.path.name} was not trained on the {model!r} model")


def compute(results: str | Path, n_boot: int = N_BOOT) -> pd.DataFrame:
    """The ``RIS_GAIN_OPTIMAL`` table of ``results``: the plans of :func:`planner_runs` (checked by
    :func:`check_plans`) and the learners of its ``gathered.json`` on the paper's model, at the plans' T."""
    results = Path(results)
    rows: list[dict] = []
    plan_durations: set[float] = set()
    for model, dirs in planner_runs(results).items():
        runs = {}
        for n, d in dirs.items():
            found = [r for r in gather([d]) if r.test_dir is not None]
            if not found:
                raise RisjamError(f"ris gain: {d.name} of model {model!r} has no test (run the test protocol on it)")
            runs[n] = found[0]
        check_plans(model, runs)
        episodes = {n: tables([r], names=("test_episodes",))["test_episodes"] for n, r in runs.items()}
        model_rows = planner_rows(model, episodes, n_boot)
        rows += model_rows
        if model == LEARNER_MODEL:
            plan_durations |= {r["duration_s"] for r in model_rows}
    if plan_durations and indexed_runs(results):
        from risjam.stats.measures import read_results

        _check_learner_model(results, LEARNER_MODEL)
        _, nominal, _ = read_results(results)
        rows += learner_rows(nominal, sorted(plan_durations), LEARNER_MODEL, n_boot)
    df = pd.DataFrame(rows, columns=list(RIS_GAIN_OPTIMAL.columns))
    return validate(df.sort_values(["model", "learned", "duration_s", "algo", "n_elements"], kind="stable",
                                   ignore_index=True), RIS_GAIN_OPTIMAL, where="ris gain")


def write(results: str | Path, n_boot: int = N_BOOT) -> Path:
    """Write ``results/ris_gain_optimal.csv`` (atomically: nothing is written when any input is missing or wrong)."""
    return write_table(compute(results, n_boot), Path(results) / TABLE, RIS_GAIN_OPTIMAL)


def _main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m risjam.stats.ris_gain", description=__doc__.split("\n")[0])
    ap.add_argument("results", nargs="?", type=Path, default=Path("results"),
                    help="results directory (default: results)")
    args = ap.parse_args(argv)
    try:
        path = write(args.results)
    except RisjamError as exc:
        print(f"risjam: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    from risjam.storage.schema import read_table

    df = read_table(path, RIS_GAIN_OPTIMAL)
    print(f"wrote {path}")
    cols = ["model", "algo", "n_elements", "duration_s", "rate", "final_distance", "reached", "gain", "gain_ci_lo",
            "gain_ci_hi", "verdict"]
    print(df[cols].to_string(index=False, float_format="%.3f"))


if __name__ == "__main__":  # pragma: no cover
    _main()
