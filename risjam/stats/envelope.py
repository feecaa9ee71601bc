"""The reproduction retrained under the other envelope rule (issue #30 item 5; schemas ``ENVELOPE_SYSTEMS`` and
``ENVELOPE_CLAIMS``, ``results/envelope_systems.csv`` and ``results/envelope_claims.csv``).

The committed runs apply a request that breaks (1e)-(1f) under ``envelope_rule = "scale"``, our choice and a fault:
a saturated actor braking at V_min or climbing at the pitch limit has no effect on the flight and no gradient to
leave (``risjam.protocol.collapse``).  ``<results>/project`` holds systems trained and tested anew with
``--set envelope_rule=project`` on the paper's schedule (``risjam reproduce-all --profile paper --out
results/project --set envelope_rule=project --systems ...``).  Both trees are compared **on the same seeds**: the
committed tree is restricted to the (system, seed) pairs the project tree holds, so a system with ten committed
seeds and five retrained ones is compared on seeds 0-4.

* ``envelope_systems``: per system of the project tree and metric at T = 30 s (nominal jammer), the mean over seeds
  under each rule and project − scale by the claims' rule (``statistics.decide``): for a learned system Welch's t CI
  over per-seed means (the two trees are independent trainings, so the contrast is unpaired); for a planner or a
  reference, which has no training, the paired episode bootstrap over the same test episodes (the rule should not
  change a feasible flight).  For a learned system also its own objective, the return of the paper's eq-reward from
  q_0 at γ = 0.99 and undiscounted (``risjam.stats.returns`` on each tree's test steps; Welch over per-seed
  returns); its learner gap (``risjam.stats.gap_split``: its rate and return over the committed return-optimal
  plan's, which the rule does not move) and the paper reward's share of its log distance to the rate-optimal plan;
  and the collapsed seeds under each rule by the two collapse
  rules: frozen flights (``collapse.csv``, the test-time rule) and saturated actors (``collapse_diagnosis.csv``'s
  ``accel_saturation`` >= ``COLLAPSE_SATURATION``; NaN where a tree was not diagnosed).
* ``envelope_claims``: every claim both trees can decide (the project tree's systems only), by the same rule on
  each tree, and whether the verdict moved.

Pure functions over tables (:func:`system_rows`, :func:`claim_rows`), one reader (:func:`compute`), one writer
(:func:`write`; ``python -m risjam.stats.envelope``) and the REPORT's tables (:func:`envelope_markdown`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.stats.statistics import COLLAPSE_SATURATION, N_BOOT, decide, system_label

PROJECT_DIR = "project"  # <results>/project: the systems retrained under envelope_rule = "project"
DURATION_S = 30.0  # the training mission's T, at which the systems are compared
METRICS = ("mean_rate", "final_distance", "reached")  # Welch-compared per-seed test metrics
RETURN_METRICS = {"return": 0.99, "return_undiscounted": 1.0}  # a learner's own objective: eq-reward's return from q_0
# (risjam.stats.returns, the paper's reward) at the paper's γ and undiscounted, per seed; Welch-compared
GAPS = {"rate_gap": ("mean_rate", "return_plan_rate"), "return_gap": ("return", "return_plan_return")}
# the learner gap of risjam.stats.gap_split (a learner's rate and return over the return-optimal plan's) under each
# rule, on the same seeds; and reward_share, the paper reward's share of the log distance to the rate-optimal plan
COUNTS = ("frozen_seeds", "saturated_seeds")  # collapsed seeds under each rule (no CI: counts)
WORDS = ("Higher", "Lower", "Inconclusive")  # project − scale: its CI above 0, below 0, straddling it


def same_seeds(df: pd.DataFrame, keys: pd.DataFrame) -> pd.DataFrame:
    """The rows of ``df`` whose (algo, n_elements, seed) is among ``keys``'."""
    from risjam.stats.measures import of_seeds

    return df[of_seeds(df, keys)]


def _count(df: pd.DataFrame | None, algo: str, n: int, seeds: Sequence[int], flag: pd.Series | None) -> float:
    """How many of ``seeds`` of system (algo, n) ``flag`` marks in ``df`` (NaN without ``df`` or some seed's row)."""
    if df is None or flag is None:
        return float("nan")
    sel = (df.algo == algo) & (df.n_elements == n) & df.seed.isin(list(seeds))
    if int(sel.sum()) != len(seeds):
        return float("nan")
    return float(flag[sel].sum())


def _return_term(df: pd.DataFrame | None, sc, gamma: float, duration_s: float):
    """A learned system's per-seed return of the paper's reward at ``gamma`` (a ``RETURNS`` frame) as a Welch term
    over ``sc``'s seeds (None without ``df`` or some seed's row).  Its replicates repeat the point: only Welch's CI,
    over seeds, decides a learned contrast."""
    from risjam.stats.statistics import Term

    if df is None:
        return None
    sel = df[(df.algo == sc.algo) & (df.n_elements == sc.n_elements) & (df.reward == "paper")
             & np.isclose(df.gamma, gamma) & np.isclose(df.duration_s, duration_s)].set_index("seed")
    seeds = [int(x) for x in sc.seeds]
    if not set(seeds) <= set(sel.index):
        return None
    v = sel.loc[seeds, "episode_return"].to_numpy(float)
    return Term(sc.system, 1.0, v, np.tile(v, (sc.replicates["mean_rate"].shape[0], 1)), True)


def reward_share(reward_gap: float, rate_gap: float) -> float:
    """The paper reward's share of the log distance between a learner and the rate-optimal plan:
    log(reward gap) / log(reward gap x rate gap), as in the REPORT's gap-split section (1 - it is the learner's)."""
    return float(np.log(reward_gap) / np.log(reward_gap * rate_gap))


def _gap_rows(by_metric: dict[str, dict], plans: dict[str, float]) -> list[dict]:
    """The learner-gap rows of one learned system from its ``mean_rate`` and ``return`` rows: each divided by the
    return-optimal plan's value (a constant, so Welch's CI and p scale with it), and the reward's share."""
    out = {}
    for m, (base, plan) in GAPS.items():
        if base not in by_metric:
            continue
        r, c = by_metric[base], plans[plan]
        out[m] = {**r, "metric": m, **{k: r[k] / c for k in ("scale", "project", "diff", "ci_lo", "ci_hi")}}
    if "rate_gap" in out:
        rg = plans["return_plan_rate"] / plans["rate_plan_rate"]
        share = {k: reward_share(rg, out["rate_gap"][k]) for k in ("scale", "project")}
        out["reward_share"] = {**out["rate_gap"], "metric": "reward_share", **share,
                               "diff": share["project"] - share["scale"], "ci_lo": np.nan, "ci_hi": np.nan,
                               "p_value": np.nan, "verdict": "none"}
    return list(out.values())


def system_rows(scale: dict, project: dict, collapse: tuple, diagnosis: tuple, returns: tuple = (None, None),
                plans: dict[str, float] | None = None, duration_s: float = DURATION_S) -> pd.DataFrame:
    """The ``ENVELOPE_SYSTEMS`` rows: ``scale`` / ``project`` are ``measures.system_scores`` of the two trees on the
    same seeds; ``collapse`` / ``diagnosis`` / ``returns`` the (scale, project) ``collapse.csv`` /
    ``collapse_diagnosis.csv`` / ``RETURNS`` frames (None where absent); ``plans`` the two plans' numbers of the gap
    split (``rate_plan_rate``, ``return_plan_rate``, ``return_plan_return``; None: no gap rows)."""
    from risjam.stats.measures import test_term

    rows = []
    for name, p in project.items():
        if name not in scale:
            continue
        s = scale[name]
        if not (np.isclose(p.durations, duration_s).any() and np.isclose(s.durations, duration_s).any()):
            continue
        base = {"algo": p.algo, "n_elements": p.n_elements, "duration_s": duration_s, "seeds": int(p.seeds.size)}

        def contrast(m: str, a, b) -> dict:
            d = decide([a], [b], +1, f"envelope-{name}-{m}", WORDS)
            return {**base, "metric": m, "scale": float(b.point.mean()), "project": float(a.point.mean()),
                    "diff": d["diff"], "ci_lo": d["ci_lo"], "ci_hi": d["ci_hi"], "p_value": d["p_value"],
                    "verdict": d["verdict"]}

        mine = {m: contrast(m, test_term(p, m, duration_s, [duration_s]), test_term(s, m, duration_s, [duration_s]))
                for m in METRICS}
        rows += mine.values()
        if not p.learned:
            continue
        for m, gamma in RETURN_METRICS.items():
            b, a = (_return_term(df, sc, gamma, duration_s) for df, sc in zip(returns, (s, p)))
            if a is not None and b is not None:
                mine[m] = contrast(m, a, b)
                rows.append(mine[m])
        if plans is not None:
            rows += _gap_rows(mine, plans)
        seeds = [int(x) for x in p.seeds]
        flags = [(c, None if c is None else c.collapsed.astype(bool)) for c in collapse]
        sats = [(g, None if g is None else g.accel_saturation >= COLLAPSE_SATURATION) for g in diagnosis]
        for m, pair in (("frozen_seeds", flags), ("saturated_seeds", sats)):
            (cs, fs), (cp, fp) = pair
            vs, vp = _count(cs, p.algo, p.n_elements, seeds, fs), _count(cp, p.algo, p.n_elements, seeds, fp)
            rows.append({**base, "metric": m, "scale": vs, "project": vp, "diff": vp - vs, "ci_lo": np.nan,
                         "ci_hi": np.nan, "p_value": np.nan, "verdict": "none"})
    from risjam.storage.schema import ENVELOPE_SYSTEMS

    return pd.DataFrame(rows, columns=list(ENVELOPE_SYSTEMS.columns))


def claim_rows(scale: pd.DataFrame, project: pd.DataFrame) -> pd.DataFrame:
    """The ``ENVELOPE_CLAIMS`` rows from the two trees' claims tables (``claims.evaluate_claims`` on the same
    seeds): the claims both decide, with the verdict under each rule."""
    from risjam.storage.schema import ENVELOPE_CLAIMS

    keep = ["claim_id", "group", "system_a", "system_b", "metric", "duration", "seeds_a", "seeds_b"]
    s = scale.set_index("claim_id")
    rows = []
    for r in project.itertuples(index=False):
        if r.claim_id not in s.index:
            continue
        b = s.loc[r.claim_id]
        rows.append({**{k: getattr(r, k) for k in keep}, "diff_scale": b["diff"], "p_scale": b.p_value,
                     "verdict_scale": b.verdict, "diff_project": r.diff, "ci_lo_project": r.ci_lo,
                     "ci_hi_project": r.ci_hi, "p_project": r.p_value, "verdict_project": r.verdict,
                     "moved": int(b.verdict != r.verdict)})
    return pd.DataFrame(rows, columns=list(ENVELOPE_CLAIMS.columns))


def compute(results: str | Path, project: str | Path | None = None, n_boot: int = N_BOOT
            ) -> dict[str, pd.DataFrame]:
    """Both tables for ``results`` (the committed tree, ``scale``) against ``project`` (default
    ``results/project``).  A project tree without a gathered test, or one not made under ``"project"``, is a
    RisjamError (the comparison would be of nothing, or of the wrong thing)."""
    from risjam.stats import returns
    from risjam.stats.claims import claims_for, evaluate_claims
    from risjam.stats.measures import convergence_table, read_results, system_scores
    from risjam.storage.gather import indexed_runs
    from risjam.storage.schema import COLLAPSE, COLLAPSE_DIAGNOSIS, TRAIN, read_optional

    results = Path(results)
    project = Path(project) if project is not None else results / PROJECT_DIR
    runs = indexed_runs(project)
    if not runs:
        raise RisjamError(f"{project} has no gathered runs (run risjam reproduce-all --out {project} first)")
    rules = {r.config.get("scenario", {}).get("envelope_rule") for r in runs}
    if rules != {"project"}:
        raise RisjamError(f"{project} holds runs with envelope_rule {sorted(map(str, rules))}, not only 'project'")
    train_p, nominal_p, _ = read_results(project)
    train_s, nominal_s, _ = read_results(results)
    nominal_s = same_seeds(nominal_s, nominal_p)
    train_p = train_p if train_p is not None else TRAIN.empty()
    train_s = same_seeds(train_s, train_p) if train_s is not None else TRAIN.empty()
    scores_p, scores_s = system_scores(nominal_p, n_boot), system_scores(nominal_s, n_boot)
    claims = claims_for(scores_p)  # the same list for both trees: the project tree's systems decide which
    on_p, _ = evaluate_claims(claims, scores_p, convergence_table(train_p))
    on_s, _ = evaluate_claims(claims, scores_s, convergence_table(train_s))
    collapse = tuple(read_optional(d / "collapse.csv", COLLAPSE) for d in (results, project))
    diagnosis = tuple(read_optional(d / "collapse_diagnosis.csv", COLLAPSE_DIAGNOSIS) for d in (results, project))
    ret_p = returns.compute(project)
    ret = (same_seeds(returns.compute(results), ret_p), ret_p)
    rows = system_rows(scores_s, scores_p, collapse, diagnosis, ret, gap_plans(results))
    return {"systems": rows, "claims": claim_rows(on_s, on_p)}


def gap_plans(results: Path, duration_s: float = DURATION_S) -> dict[str, float] | None:
    """The committed rate- and return-optimal plans' numbers of the gap split (``risjam.stats.gap_split``; the
    planner keeps (1e)-(1f), so the envelope rule moves neither plan); None when either plan run is absent."""
    from risjam.stats.gap_split import RATE_PLAN, RETURN_PLAN, plan_tables

    if not ((results / RATE_PLAN).is_dir() and (results / RETURN_PLAN).is_dir()):
        return None
    rate_rate, _, _ = plan_tables(results / RATE_PLAN, duration_s)
    ret_rate, ret_return, _ = plan_tables(results / RETURN_PLAN, duration_s)
    return {"rate_plan_rate": rate_rate, "return_plan_rate": ret_rate, "return_plan_return": ret_return}


def write(results: str | Path, project: str | Path | None = None) -> list[Path]:
    """Write :func:`compute`'s tables to ``results/envelope_systems.csv`` and ``results/envelope_claims.csv``,
    atomically; return the files written."""
    from risjam.storage.schema import ENVELOPE_CLAIMS, ENVELOPE_SYSTEMS, write_table

    out = compute(results, project)
    return [write_table(out["systems"], Path(results) / "envelope_systems.csv", ENVELOPE_SYSTEMS),
            write_table(out["claims"], Path(results) / "envelope_claims.csv", ENVELOPE_CLAIMS)]


def _count_cell(r) -> str:
    return "–" if not (np.isfinite(r.scale) and np.isfinite(r.project)) else f"{r.scale:.0f} → {r.project:.0f}"


def envelope_markdown(results: str | Path) -> str:
    """The REPORT's tables of the retrained tree (``envelope_systems.csv``, ``envelope_claims.csv``; "" when
    absent): per system, each metric under both rules with project − scale; the claims both trees decide."""
    from risjam.stats.markdown import interval, number, table
    from risjam.storage.schema import ENVELOPE_CLAIMS, ENVELOPE_SYSTEMS, has_table, read_table

    results = Path(results)
    if not (has_table(results / "envelope_systems.csv") and has_table(results / "envelope_claims.csv")):
        return ""
    sysd = read_table(results / "envelope_systems.csv", ENVELOPE_SYSTEMS)
    claims = read_table(results / "envelope_claims.csv", ENVELOPE_CLAIMS)
    rows, gaps = [], []
    for (algo, n), g in sysd.groupby(["algo", "n_elements"], sort=False):
        m = g.set_index("metric")
        cells = [system_label(algo, n), int(m.seeds.iloc[0])]
        for k in METRICS:
            r = m.loc[k]
            p = f", p = {r.p_value:.2g}" if np.isfinite(r.p_value) else ""
            cells += [f"{number(r.scale)} → {number(r.project)}",
                      f"{number(r['diff'])} {interval(r.ci_lo, r.ci_hi)}{p}, {r.verdict}"]
        if "return" in m.index:  # a learner's own objective
            r = m.loc["return"]
            cells += [f"{r.scale:.0f} → {r.project:.0f}",
                      f"{r['diff']:+.0f} [{r.ci_lo:+.0f}, {r.ci_hi:+.0f}], {r.verdict}"]
        else:
            cells += ["–", "–"]
        cells += [_count_cell(m.loc[k]) if k in m.index else "–" for k in COUNTS]  # none without a learner
        rows.append(cells)
        if "rate_gap" in m.index:  # a learned system, with the plans of the gap split
            cells = [system_label(algo, n), int(m.seeds.iloc[0])]
            for k in ("rate_gap", "return_gap"):
                r = m.loc[k] if k in m.index else None
                cells += ["–", "–"] if r is None else [
                    f"{number(r.scale)} → {number(r.project)}",
                    f"{number(r['diff'])} {interval(r.ci_lo, r.ci_hi)}, {r.verdict}"]
            r = m.loc["reward_share"]
            cells.append(f"{100 * r.scale:.0f} % → {100 * r.project:.0f} %")
            gaps.append(cells)
    head = ["system", "seeds", "rate, scale → project", "project − scale (95 % CI)", "final distance (m)",
            "project − scale", "reached", "project − scale", "return (γ = 0.99)", "project − scale",
            "frozen seeds", "saturated seeds"]
    gap_text = "" if not gaps else (
        "\n\nThe learner gap under each rule (section \"The paper's reward or our learner?\"; the committed plans, "
        "which keep (1e)–(1f) under both rules): a learner's rate and return over the return-optimal plan's, on the "
        "same seeds, and the paper reward's share of the log distance to the rate-optimal plan, log(reward gap) / "
        "log(reward gap × rate gap).\n\n"
        + table(["system", "seeds", "rate / return plan's", "project − scale (95 % CI)", "return / return plan's",
                 "project − scale", "reward's share, scale → project"], gaps))
    moved = int(claims.moved.sum())
    crow = [[r.claim_id, r.system_a, r.system_b, f"{r.metric}, {r.duration}", f"{r.seeds_a}/{r.seeds_b}",
             number(r.diff_scale), r.verdict_scale, number(r.diff_project),
             interval(r.ci_lo_project, r.ci_hi_project), f"**{r.verdict_project}**" if r.moved else r.verdict_project]
            for r in claims.itertuples(index=False)]
    return ("\n### Retrained under envelope_rule = \"project\" (results/project)\n\n"
            "Each system below trained and tested anew on the paper's schedule with `--set envelope_rule=project`, "
            "against the committed runs (\"scale\") on the same seeds (envelope_systems.csv, envelope_claims.csv; "
            f"T = {DURATION_S:g} s, nominal jammer). The CI is Welch's t over per-seed means for a learned system and the "
            "paired episode bootstrap for a planner or a reference (no training: flown again). Return: a learner's own "
            "objective, the discounted return of eq-reward from q_0 (returns.csv's paper row at γ = 0.99). Frozen seeds: collapse.csv's rule; saturated seeds: the final "
            f"actor's acceleration saturation ≥ {COLLAPSE_SATURATION:g} (collapse_diagnosis.csv; – where a tree was "
            "not diagnosed).\n\n" + table(head, rows) + gap_text
            + f"\n\nThe claims both trees decide: {moved} of {len(claims)} verdicts moved (in bold).\n\n"
            + table(["claim", "A", "B", "metric", "seeds A/B", "A − B, scale", "verdict", "A − B, project",
                     "95 % CI", "verdict"], crow) + "\n")


def _main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m risjam.stats.envelope", description=__doc__.split("\n")[0])
    ap.add_argument("results", nargs="?", type=Path, default=Path("results"), help="results directory (default: results)")
    ap.add_argument("--project", type=Path, default=None, help=f"the retrained tree (default: RESULTS/{PROJECT_DIR})")
    args = ap.parse_args(argv)
    try:
        paths = write(args.results, args.project)
    except RisjamError as exc:
        print(f"risjam: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    print("wrote " + ", ".join(map(str, paths)))
    from risjam.storage.schema import ENVELOPE_SYSTEMS, read_table

    df = read_table(paths[0], ENVELOPE_SYSTEMS)
    df.insert(0, "system", [system_label(a, n) for a, n in zip(df.algo, df.n_elements)])
    print(df.drop(columns=["algo", "n_elements"]).to_string(index=False, float_format="%.3f"))


if __name__ == "__main__":  # pragma: no cover
    _main()
