"""The REPORT's generated section and the claims' files: ``claims.csv``, ``goal_reach.csv``, ``optimality_gap.csv``,
``convergence.csv``, the ``findings_*.csv`` and ``claims.md`` (:func:`write`), the Markdown of the verdict and measured
tables, and the splice of that block between the two markers of ``results/REPORT.md`` (:func:`splice_report`).

``python -m risjam.stats.report [--results DIR] [--out DIR] [--report results/REPORT.md]``; the old path
``python -m risjam.experiments.claims`` that committed REPORTs quote is an alias of this module (``risjam.compat``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.stats import findings as fd
from risjam.stats.aligned import aligned_markdown
from risjam.stats.claims import VERDICT_RULE, compute
from risjam.stats.envelope import envelope_markdown
from risjam.stats.markdown import interval, markdown_table, number, table
from risjam.stats.measures import PAPER_MAX_EPISODE, PLANNER_SYSTEM, measure
from risjam.stats.reference import reference_markdown
from risjam.stats.statistics import N_BOOT, is_learned, system_label


def to_markdown(tables: dict[str, pd.DataFrame]) -> str:
    parts = []
    for name, df in tables.items():
        if df.empty:
            continue
        cols = [c for c in df.columns if c not in ("algo", "n_elements")]
        parts.append(f"### {name}\n\n" + markdown_table(df[cols]))
    return "\n\n".join(parts) + "\n"


def _p(v: float) -> str:
    return "–" if not np.isfinite(v) else "< 0.001" if v < 0.001 else f"{v:.3f}"


def _seeds(v: float) -> str:
    return "–" if np.isnan(v) else "> 10000" if v == np.inf else f"{v:.0f}"


def calibration_markdown(cal: pd.DataFrame | None) -> str:
    """The rule's measured false-positive rates (calibration.csv), or a line saying they were not measured."""
    if cal is None or cal.empty:
        return ("Error rate of the rule: not measured on these results (the A/A nulls are fitted to systems with at "
                "least 3 seeds; risjam.stats.calibration).")
    wide = cal.pivot_table(index=["null", "kind"], columns=["rule", "seeds"], values="false_positive_rate",
                           sort=False)
    se = cal.pivot_table(index=["null", "kind"], columns=["rule", "seeds"], values="mc_se", sort=False)
    seeds = sorted(set(cal.seeds))
    rows = [[null, kind, *(f"{wide.loc[(null, kind), (rule, s)]:.1%} ± {se.loc[(null, kind), (rule, s)]:.1%}"
                           for rule in ("welch", "bootstrap") for s in seeds)] for null, kind in wide.index]
    head = ["A/A null fitted to", "kind", *(f"{'Welch (decides)' if rule == 'welch' else 'bootstrap (earlier)'}, "
                                           f"{s} seeds" for rule in ("welch", "bootstrap") for s in seeds)]
    trials = ", ".join(f"{r}: {int(cal[cal.rule == r].trials.iloc[0])}" for r in ("welch", "bootstrap"))
    return ("Error rate of the rule (calibration.csv): the fraction of A/A trials (two systems of equal true mean, "
            "or one against its own mean, drawn with the between-seed spread, the paired episode effect and the "
            "episode noise fitted to the committed test episodes at T = 30 s) in which the 95 % interval excludes 0; "
            f"nominal 5 %, ± its Monte-Carlo standard error; trials per cell {trials}.\n\n" + table(head, rows))


def first_seeds_markdown(claims: pd.DataFrame) -> str:
    """The claims whose verdict the runs adding seeds moved (``verdict_first_seeds``: each system's first run alone),
    with the counts; "" where no run adds seeds (every first-seeds column equals its own)."""
    first = claims.verdict_first_seeds
    if claims.empty or first.isna().any() or (claims["diff"].equals(claims.diff_first_seeds) and
                                              (claims.verdict == first).all()):
        return ""  # nothing added (or a table written before these columns)
    moved = claims[(claims.verdict != first).to_numpy(bool)]
    grown = claims[(claims["diff"] != claims.diff_first_seeds).to_numpy(bool)]
    rows = [[r.claim_id, r.system_a, r.system_b, f"{r.metric}, {r.duration}", f"{r.seeds_a}/{r.seeds_b}",
             number(r.diff_first_seeds), _p(r.p_first_seeds), r.verdict_first_seeds, number(r["diff"]),
             interval(r.ci_lo, r.ci_hi), _p(r.p_value), f"**{r.verdict}**"] for _, r in moved.iterrows()]
    counts = ", ".join(f"{a} → {b}: {n}" for (a, b), n in
                       moved.groupby(["verdict_first_seeds", "verdict"]).size().sort_index().items())
    return ("### Verdicts the added seeds moved\n\nEach claim decided again on each system's first run alone (its "
            "first seeds; the runs that `risjam results add-seeds` listed left out), by the same rule. "
            f"{len(moved)} of {len(claims)} verdicts moved" + (f" ({counts})" if counts else "") +
            f"; {len(grown)} of the {len(claims)} rest on more seeds than before (their A − B changed)." +
            ("\n\n" + table(["claim", "A", "B", "metric", "seeds A/B", "A − B, first seeds", "p", "verdict",
                               "A − B, all seeds", "95 % CI (Welch)", "p", "verdict"], rows) if rows else ""))


def _iqm_note(r) -> str:
    same = abs(r.iqm_diff - r["diff"]) <= 1e-9 * max(1.0, abs(r["diff"]))
    return "= mean" if same else number(r.iqm_diff)


def claims_markdown(out: dict[str, object]) -> str:
    """The verdict tables as Markdown (rule first), from :func:`compute`'s output."""
    claims: pd.DataFrame = out["claims"]  # type: ignore[assignment]
    parts = [VERDICT_RULE, "Scores are per training seed: the mean over the test episodes at the nominal jammer (or "
             "its OLS slope over T, per second; or a training-curve statistic); A − B is the difference of the means "
             "over seeds; P(A better) counts seed pairs in the paper's direction (ties ½); the IQM column shows the "
             "interquartile-mean difference where it differs from the mean's."]
    parts.append(calibration_markdown(out.get("calibration")))
    head = ["claim", "paper says", "A", "B", "metric", "seeds A/B", "A − B", "95 % CI (Welch)", "p", "perm. p",
            "seeds for 80 %", "bootstrap CI", "P(A better)", "IQM A − B", "verdict", "bootstrap rule"]
    for group, title in (("paper", "### Claims of Sec. V"), ("reference", "### Learned systems vs the co-phased "
                                                                         "straight reference")):
        sub = claims[claims.group == group]
        if sub.empty:
            continue
        rows = [[r.claim_id, f"{r.statement} ({r.figure})", r.system_a, r.system_b,
                 f"{r.metric}, {r.duration} (A {r.paper_direction} B)", f"{r.seeds_a}/{r.seeds_b}", number(r["diff"]),
                 interval(r.ci_lo, r.ci_hi), _p(r.p_value), _p(r.p_perm), _seeds(r.seeds_needed),
                 interval(r.boot_lo, r.boot_hi), f"{r.p_improve:.2f}", _iqm_note(r), f"**{r.verdict}**",
                 r.verdict_bootstrap if r.verdict_bootstrap != r.verdict else "same"]
                for _, r in sub.iterrows()]
        if group == "reference":  # one statement for all: drop the column
            rows = [r[:1] + r[2:] for r in rows]
        counts = sub.verdict.value_counts().to_dict()
        moved = sub[sub.verdict != sub.verdict_bootstrap]
        cols = head if group == "paper" else head[:1] + head[2:]
        parts.append(f"{title}\n\n" + table(cols, rows) + "\n\nCounts: " +
                     ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) +
                     f". Verdicts that differ from the bootstrap rule's: {len(moved)} of {len(sub)}" +
                     (" (" + ", ".join(f"{a} → {b}: {n}" for (a, b), n in
                                       moved.groupby(["verdict_bootstrap", "verdict"]).size().sort_index().items()) + ")"
                      if len(moved) else "") + ".")
    traced = first_seeds_markdown(claims)  # "" where no run adds seeds
    if traced:
        parts.append(traced)
    skipped = out.get("skipped") or []
    if skipped:
        missing = sorted({s for _, why in skipped if why.startswith("no data for ")
                          for s in why.removeprefix("no data for ").split(", ")})
        other = [f"`{c.claim_id}` ({why})" for c, why in skipped if not why.startswith("no data for ")]
        parts.append(f"Not evaluated: {len(skipped)} claims"
                     + (f"; systems without data: {', '.join(missing)}" if missing else "")
                     + (f"; {'; '.join(other)}" if other else "") + ".")
    reach: pd.DataFrame = out["goal_reach"]  # type: ignore[assignment]
    if not reach.empty:
        rows = [[r.system, r.seeds, r.episodes, f"{r.reached:.3f}", interval(r.ci_lo, r.ci_hi) if r.seeds > 1 or
                 not is_learned(r.algo) else "unbounded (1 seed)", f"{r.seed_min:.3f}–{r.seed_max:.3f}"]
                for r in reach.itertuples(index=False)]
        t = reach.duration_s.iloc[0]
        parts.append(f"### Which systems respect (1b): test episodes ending within the goal radius at T = {t:g} s\n\n"
                     + table(["system", "seeds", "episodes/seed", "fraction reached", "95 % CI", "per-seed range"],
                              rows))
    gap: pd.DataFrame = out.get("optimality_gap", pd.DataFrame())  # type: ignore[assignment]
    if not gap.empty:
        parts.append(gap_markdown(gap, out.get("standoff")))  # type: ignore[arg-type]
    conv: pd.DataFrame = out["convergence"]  # type: ignore[assignment]
    if not conv.empty:
        rows = []
        for (algo, n), g in conv.groupby(["algo", "n_elements"], sort=False):
            label = system_label(algo, n)
            mx, c95 = g.max_reward_episode, g.conv95_episode
            sd = lambda x: f" ± {x.std(ddof=1):.0f}" if len(x) > 1 else ""  # noqa: E731
            rows.append([label, len(g), int(g.episodes.iloc[0]), int(g.window.iloc[0]),
                         f"{mx.median():.0f} [{mx.min()}–{mx.max()}]", PAPER_MAX_EPISODE.get(label, "–"),
                         f"{c95.median():.0f} [{c95.min()}–{c95.max()}]; {c95.mean():.0f}{sd(c95)}",
                         f"{g.final_level.mean():.1f}{sd(g.final_level)}",
                         int((g.final_level <= g.initial_level).sum())])
        parts.append("### Convergence per seed (Fig 4)\n\nmax-reward episode: the paper's statistic (episode of the "
                     "largest per-episode reward), median [range] over seeds; 95 %-rise episode: first episode at which "
                     "the trailing mean over w episodes has covered 95 % of the rise from its first-w to its last-w "
                     "level, median [range]; mean ± sd over seeds (Fig 4's panels give the medians); "
                     "final level: mean reward of the last w episodes; "
                     "no rise: seeds whose last-w level is not above their first-w level (their 95 %-rise episode "
                     "is w by definition). A curve that peaks and collapses reaches 95 % of its (low) final level "
                     "early: read the 95 %-rise episode together with the final level.\n\n" +
                     table(["system", "seeds", "episodes", "w", "max-reward episode", "paper", "95 %-rise episode",
                             "final level", "no rise"], rows))
    return "\n\n".join(parts) + "\n"


def _near_plan(standoff: pd.DataFrame | None, duration_s: float) -> pd.DataFrame | None:
    """The rows of the stand-off table for the smallest stand-off of the sweep at T (the plan that passes the RIS)."""
    if standoff is None or standoff.empty:
        return None
    sweep = standoff[(standoff.plan == "sweep") & np.isclose(standoff.duration_s, duration_s)]
    if sweep.empty:
        return None
    return sweep[np.isclose(sweep.standoff_m, sweep.standoff_m.min())].set_index("system")


def gap_markdown(gap: pd.DataFrame, standoff: pd.DataFrame | None = None) -> str:
    """The optimality-gap table: each system against the committed (admissible) Baseline 3, and, when the stand-off
    sweep was run, beside it against the sweep's plan with the smallest stand-off (1 m: the paper's unbounded model,
    whose optimum is earned next to the RIS)."""
    t, ref = gap.duration_s.iloc[0], gap.planner_rate.iloc[0]
    near = _near_plan(standoff, t)
    rows = []
    for r in gap.itertuples(index=False):
        row = [r.system, r.seeds, f"{r.rate:.3f}", f"{r.fraction:.3f}", interval(r.ci_lo, r.ci_hi),
               f"{r.seed_min:.3f}–{r.seed_max:.3f}", f"{r.reached:.3f}"]
        if near is not None:
            n = near.loc[r.system] if r.system in near.index else None
            row += ["–", "–"] if n is None else [f"{n.fraction:.3f}", interval(n.ci_lo, n.ci_hi)]
        rows.append(row)
    head = ["system", "seeds", "rate", "fraction of Baseline 3", "95 % CI", "per-seed range", "reached (1b)"]
    text = (f"### Optimality gap: rate at T = {t:g} s as a fraction of Baseline 3's ({PLANNER_SYSTEM}, "
            f"{ref:.3f} bit/s/Hz)\n\nBaseline 3 is the committed plan, which keeps its RIS stand-off (planner "
            "setting ris_standoff_m, 10 m by default: outside the deep-null and near-field zone). fraction: ratio of "
            "the means over seeds and test episodes; 95 % CI: two-stage bootstrap (seeds, then the test episodes "
            "paired with the planner's); per-seed range: each seed's rate over the planner's; reached: the fraction "
            "of test episodes ending within the goal radius (1b).")
    if near is not None:
        s_m, near_rate = float(near.standoff_m.iloc[0]), float(near.planner_rate.iloc[0])
        text += (f" Beside it, labelled as what it is: the fraction of the stand-off sweep's {s_m:g} m plan "
                 f"({near_rate:.3f} bit/s/Hz), which earns most of its rate next to the RIS, where the paper's model "
                 "is not valid (sensitivity/standoff/standoff.csv).")
        head += [f"fraction of the {s_m:g} m plan", "95 % CI"]
    return text + "\n\n" + table(head, rows)


def all_tables(results: str | Path, n_boot: int = N_BOOT) -> dict[str, object]:
    """Every table the report is made of, once: :func:`compute`'s verdict tables, the stand-off table
    (:func:`standoff_of`), the validity findings (:func:`validity_tables`) and ``ris_proximity``
    (:func:`proximity`) and ``collapse`` (``measures.frozen_flights``); an entry is None where its inputs are absent."""
    tables = compute(results, n_boot)
    tables["standoff"] = standoff_of(results)
    tables.update(validity_tables(results, tables, n_boot))
    from risjam.stats.measures import frozen_flights
    from risjam.storage.gather import gathered_table

    steps = gathered_table(Path(results), "test_steps")  # read once: the proximity and the collapse tables
    tables["ris_proximity"] = proximity(results, steps)
    tables["collapse"] = None if steps is None else frozen_flights(steps)
    return tables


def gap_split_markdown(results: str | Path) -> str:
    """The gap split of ``gap_split.csv`` (``risjam.stats.gap_split``: written with the return-optimal plan's run;
    "" when absent)."""
    from risjam.storage.schema import GAP_SPLIT, has_table, read_table

    path = Path(results) / "gap_split.csv"
    if not has_table(path):
        return ""
    df = read_table(path, GAP_SPLIT)
    parts = []
    for model, g in df.groupby("model", sort=False):
        r0 = g.iloc[0]
        rows = [[system_label(r.algo, r.n_elements), r.seeds, f"{r.learner_rate:.3f}",
                 f"{r.rate_gap:.3f} [{r.rate_gap_min:.3f}, {r.rate_gap_max:.3f}]",
                 "–" if not np.isfinite(r.return_gap) else
                 f"{r.return_gap:.3f} [{r.return_gap_min:.3f}, {r.return_gap_max:.3f}]", f"{r.rate_vs_rate_plan:.3f}",
                 f"{np.log(r.reward_gap) / np.log(r.rate_vs_rate_plan):.0%}" if 0 < r.rate_vs_rate_plan < 1 else "–"]
                for r in g.itertuples(index=False)]
        ret = "" if not np.isfinite(r0.rate_plan_return) else f", return {r0.rate_plan_return:.1f}"
        parts.append(f"\n**{model} model** (T = {r0.duration_s:g} s): rate-optimal plan {r0.rate_plan_rate:.3f} bit/s/Hz"
                     f"{ret}; return-optimal plan {r0.return_plan_rate:.3f} bit/s/Hz, return {r0.return_plan_return:.1f}; "
                     f"reward gap {r0.reward_gap:.3f}.\n\n"
                     + table(["system", "seeds", "rate", "rate / return-optimal plan's [per-seed range]",
                              "return / return-optimal plan's [range]", "rate / rate-optimal plan's",
                              "reward's share of the log gap"], rows) + "\n")
    return ("\n### The gap to the optimum split: the paper's reward or the learner (gap_split.csv, Fig 17)\n\n"
            "reward gap = rate(return-optimal plan) / rate(rate-optimal plan): what a perfect learner of eq-reward "
            "(γ = 0.99) would earn; learner gap = the learner's rate (and return) over the return-optimal plan's; "
            "rate / rate-optimal plan's = reward gap × rate learner gap. The reward's share of the log gap is "
            "ln(reward gap) / ln(rate / rate-optimal plan's). Means over seeds; returns from the trajectory "
            "episodes (risjam.stats.returns).\n" + "".join(parts))


def _gain_cell(r) -> str:
    """A signed gain with its CI: ``+0.123 [+0.100, +0.146]``."""
    if not (np.isfinite(r.gain_ci_lo) and np.isfinite(r.gain_ci_hi)):
        return f"{r.gain:+.3f} {interval(r.gain_ci_lo, r.gain_ci_hi)}"
    return f"{r.gain:+.3f} [{r.gain_ci_lo:+.3f}, {r.gain_ci_hi:+.3f}]"


def ris_gain_markdown(results: str | Path, duration_s: float = 30.0) -> str:
    """The RIS gain of the optimal flight beside the learners' (``ris_gain_optimal.csv``, ``risjam.stats.ris_gain``;
    "" when absent): every system at T = ``duration_s``, then the gains at every T."""
    from risjam.stats.ris_gain import NONE, TABLE
    from risjam.storage.schema import RIS_GAIN_OPTIMAL, has_table, read_table

    path = Path(results) / TABLE
    if not has_table(path):
        return ""
    df = read_table(path, RIS_GAIN_OPTIMAL)
    at = df[np.isclose(df.duration_s, duration_s)]
    rows = [[r.model, system_label(r.algo, r.n_elements), r.seeds,
             f"{r.rate:.3f} {interval(r.rate_ci_lo, r.rate_ci_hi)}", f"{r.final_distance:.1f}", f"{r.reached:.3f}",
             *(("–", "–") if r.reference == NONE else (f"{_gain_cell(r)} vs {r.reference}", r.verdict))]
            for r in at.itertuples(index=False)]
    gains = df[df.reference != NONE].sort_values(["learned", "model"], kind="stable")  # the plans' columns first
    wide = {(m, system_label(a, n)): g.set_index("duration_s")
            for (m, a, n), g in gains.groupby(["model", "algo", "n_elements"], sort=False)}
    durations = sorted(set(gains.duration_s))
    per_t = [[f"{t:g}", *(_gain_cell(g.loc[t]) if t in g.index else "–" for g in wide.values())] for t in durations]
    return ("\n### The RIS gain of the optimal flight (ris_gain_optimal.csv)\n\n"
            "The planner (Baseline 3, one non-learned plan per model and N, the same settings and test episodes) at "
            "N = 0 (no RIS: Baseline 1's physics), 20 and 40; its RIS gain is planner(N) − planner(0), with the "
            "paired episode-bootstrap 95 % CI. The learners' RIS gain is theirs over Baseline 1 (N = 0), with the "
            "Welch t CI over per-seed means (the claims' ris-rate rule); they were trained and tested on the paper's "
            "model only. Verdict: Gain / Loss when the CI excludes 0 on that side. The planner's CI covers its test "
            "episodes only: each plan is a local optimiser's, a lower bound of its model's optimum, so a Loss is a "
            "plan at N that found a worse local optimum than the plan at N = 0. rate: mean over seeds and test "
            "episodes with its 95 % CI (planner: episode bootstrap; learners: Welch t over seeds); final distance, "
            "m; reached: fraction of test episodes within the goal radius (1b).\n\n"
            f"At T = {duration_s:g} s:\n\n"
            + table(["model", "system", "seeds", "rate [95 % CI]", "final distance", "reached",
                     "RIS gain [95 % CI]", "verdict"], rows)
            + "\n\nThe RIS gain at every T (bit/s/Hz, 95 % CI):\n\n"
            + table(["T (s)", *(f"{s} ({m})" for m, s in wide)], per_t) + "\n")


def collapse_diagnosis_of(results: str | Path) -> pd.DataFrame | None:
    """``collapse_diagnosis.csv`` (``risjam.protocol.collapse``; None when absent)."""
    from risjam.storage.schema import COLLAPSE_DIAGNOSIS, read_optional

    return read_optional(Path(results) / "collapse_diagnosis.csv", COLLAPSE_DIAGNOSIS)


def collapse_markdown(df: pd.DataFrame | None, diagnosis: pd.DataFrame | None = None) -> str:
    """The collapsed seeds of ``collapse.csv``, with why (``collapse_diagnosis.csv``) where it was run ("" when
    absent)."""
    if df is None or df.empty:
        return ""
    key = ["algo", "n_elements", "seed"]
    diag = None
    if diagnosis is not None and not diagnosis.empty:
        diag = df[key + ["collapsed"]].merge(diagnosis, on=key, how="inner")
    rows = []
    for r in df[df.collapsed].itertuples(index=False):
        row = [system_label(r.algo, r.n_elements), r.seed, f"{r.frozen_share:.2f}", r.identical_to or "–"]
        if diag is not None:
            d = diag[(diag.algo == r.algo) & (diag.n_elements == r.n_elements) & (diag.seed == r.seed)]
            row += (["–"] * 5 if d.empty else
                    [f"{d.accel_saturation.iloc[0]:.2f}", f"{d.dead_share.iloc[0]:.2f}", d.lock.iloc[0],
                     f"{d.live_noise.iloc[0]:.3f}", f"{d.live_noise_project.iloc[0]:.3f}"])
        rows.append(row)
    head = ["system", "seed", "frozen share", "identical flight to (1e-3 m)"]
    why = ""
    if diag is not None:
        head += ["accel. saturation", "dead share", "bound held", "exploration that moves", "… under project"]
        c, o = diag[diag.collapsed], diag[~diag.collapsed]
        locks = ", ".join(f"{k} {v}" for k, v in c.lock.value_counts().items())
        why = (f"\n\nWhy (collapse_diagnosis.csv, risjam.protocol.collapse: the final actor on its own flight, "
               f"{int(diag.duration_s.iloc[0]):d} s): every collapsed seed's acceleration request sits at the tanh "
               f"bound in at least {c.accel_saturation.min():.0%} of its components, and in {c.dead_share.min():.0%}–"
               f"{c.dead_share.max():.0%} of its slots the mobility model applies none of it (the other seeds: "
               f"at most {o.dead_share.max():.0%}). The bound it sits on ({locks}) makes the whole request infeasible "
               "for every fraction s > 0 under envelope_rule = \"scale\", so the UAV coasts; of the exploration "
               f"draws at those states only {c.live_noise.min():.1%}–{c.live_noise.max():.1%} move the UAV, so the "
               "critic sees one transition for every action and the actor gets no gradient to leave. Under "
               f"envelope_rule = \"project\" {c.live_noise_project.min():.1%}–{c.live_noise_project.max():.1%} of "
               "the same draws would move it.")
    return (f"\n### Collapsed policies: flights the policy no longer steers (T = {df.duration_s.iloc[0]:g} s)\n\n"
            f"{int(df.collapsed.sum())} of {len(df)} learned seeds fly at constant velocity (applied acceleration "
            "< 1e-3 m/s² on every axis) in at least half of their slots. Every other seed's frozen share "
            f"is at most {df[~df.collapsed].frozen_share.max():.2f}. Every row: collapse.csv.{why}\n\n"
            + table(head, rows) + "\n")


ABLATION_DIR = Path("sensitivity") / "aligned"
SUMMARY_HEAD = ["point", "T (s)", "seeds", "rate", "vs first", "p", "verdict", "reached", "seeds reaching",
                "closest BS", "closest RIS", "collapsed"]


def _summary_rows(summ: pd.DataFrame) -> list[list[object]]:
    """The rows of an ``ABLATION_SUMMARY`` table as the REPORT shows them."""
    ci = lambda m, lo, hi: f"{m:.3f} [{lo:.3f}, {hi:.3f}]" if np.isfinite(lo) else f"{m:.3f}"  # noqa: E731
    return [[r.point, f"{r.duration_s:g}", r.seeds, ci(r.rate, r.rate_lo, r.rate_hi),
             "–" if r.verdict == "reference" else f"{r.vs_paper:+.3f} [{r.vs_paper_lo:+.3f}, {r.vs_paper_hi:+.3f}]",
             "–" if r.verdict == "reference" else f"{r.vs_paper_p:.2f}", r.verdict, f"{r.reached:.2f}",
             f"{r.seeds_reaching}/{r.seeds}", f"{r.closest_bs_m:.1f}", f"{r.closest_ris_m:.1f}", r.collapsed_seeds]
            for r in summ.itertuples(index=False)]


#: the heading and the sentence of each committed pair (risjam.stats.ablation.PAIRS), by its directory
_PAIR_TEXT = {
    "sensitivity/aligned-project": (
        "The aligned learner under each envelope rule (sensitivity/aligned-project, TD3 N=20, 3 seeds × 1500)",
        "The reward ablation's γ = 0.997 point (envelope_rule = \"scale\") and the same point trained with "
        "envelope_rule = \"project\""),
    "sensitivity/ddpg-remedy": (
        "A saturation remedy for DDPG (sensitivity/ddpg-remedy, DDPG N=40 under \"project\", 3 seeds × 1500)",
        "DDPG N=40 under envelope_rule = \"project\" (the envelope pair's point) and the same with the actor's "
        "pre-activation penalty λ (1/B) Σ ||x||² at λ = 1 (learner option pre_activation_weight)"),
    **{f"sensitivity/ddpg-remedy-paper/ddpg-N{n}": (
        f"The saturation remedy on the paper schedule (sensitivity/ddpg-remedy-paper, DDPG N={n} under \"project\", "
        "5 seeds × 3000)",
        f"The project tree's DDPG N={n} (the paper learner under envelope_rule = \"project\", seeds 0–4) and the "
        "same system, seeds and schedule with the actor's pre-activation penalty at λ = 1; the per-seed rows at "
        "T = 30 s", (30.0,)) for n in (20, 40)},
}


def pair_markdown(results: str | Path, where: str) -> str:
    """One committed pair of training points (``where``: its directory of ablation tables; "" when absent): summary
    and per seed."""
    from risjam.storage.schema import ABLATION, ABLATION_SUMMARY, has_table, read_table

    base = Path(results) / where
    if not (has_table(base / "ablation.csv") and has_table(base / "ablation_summary.csv")):
        return ""
    heading, sentence, *shown = _PAIR_TEXT[where]  # shown: the durations of the per-seed rows (default: all)
    per, summ = read_table(base / "ablation.csv", ABLATION), read_table(base / "ablation_summary.csv", ABLATION_SUMMARY)
    if shown:
        per = per[per.duration_s.isin(shown[0])]
    seeds = [[r.point, r.seed, f"{r.duration_s:g}", f"{r.rate:.3f}", f"{r.reached:.2f}", f"{r.median_distance_m:.1f}",
              f"{r.frozen_share:.2f}", f"{r.accel_saturation_last100:.2f}"] for r in per.itertuples(index=False)]
    return (f"\n### {heading}\n\n{sentence}; vs first: rate − the first point's, Welch 95 % CI, p and verdict.\n\n"
            + table(SUMMARY_HEAD, _summary_rows(summ)) + "\n\nPer seed:\n\n"
            + table(["point", "seed", "T (s)", "rate", "reached", "median distance", "frozen share",
                     "accel. saturation"], seeds) + "\n")


def envelope_pair_markdown(results: str | Path) -> str:
    """Every committed pair of :data:`risjam.stats.ablation.PAIRS` (the aligned learner under each envelope rule,
    the DDPG saturation remedy), those whose tables exist."""
    from risjam.stats.ablation import PAIRS

    return "".join(pair_markdown(results, where) for where, _, _ in PAIRS)


def ablation_markdown(results: str | Path) -> str:
    """The rate-aligned reward ablation (``sensitivity/aligned/ablation*.csv``, ``risjam.stats.ablation``; "" when
    absent): per point and T the mean over seeds with its Welch CI and the contrast with the paper's point, then
    every seed."""
    from risjam.storage.schema import ABLATION, ABLATION_SUMMARY, has_table, read_table

    base = Path(results) / ABLATION_DIR
    if not (has_table(base / "ablation.csv") and has_table(base / "ablation_summary.csv")):
        return ""
    from risjam.stats.ablation import COMMITTED_POINTS

    per, summ = read_table(base / "ablation.csv", ABLATION), read_table(base / "ablation_summary.csv", ABLATION_SUMMARY)
    diag = collapse_diagnosis_of(base)  # the sweep's own diagnosis (risjam results diagnose-collapse), if run
    run_of = {label: Path(rel).relative_to(ABLATION_DIR).as_posix() for label, rel in COMMITTED_POINTS
              if Path(rel).is_relative_to(ABLATION_DIR)}

    def why(point: str, seed: int) -> list[str]:
        d = None if diag is None else diag[(diag.run == run_of.get(point)) & (diag.seed == seed)]
        return ["–", "–"] if d is None or d.empty else [f"{d.dead_share.iloc[0]:.2f}", d.lock.iloc[0]]
    rows = _summary_rows(summ)
    seeds = [[r.point, r.seed, f"{r.duration_s:g}", f"{r.rate:.3f}", f"{r.reached:.2f}", f"{r.median_distance_m:.1f}",
              f"{r.closest_bs_m:.1f}", f"{r.closest_ris_m:.1f}", f"{r.frozen_share:.2f}",
              f"{r.saturation_last100:.2f}",
              "–" if not np.isfinite(r.accel_saturation_last100) else f"{r.accel_saturation_last100:.2f}",
              *why(r.point, r.seed), "–" if not np.isfinite(r.job_s) else f"{r.job_s / 60:.0f}"]
             for r in per.itertuples(index=False)]
    return ("\n### The reward ablation: TD3 N=20 on rate-aligned rewards (sensitivity/aligned, 3 seeds)\n\n"
            "rate: mean over seeds [Welch 95 % t CI]; vs paper: rate − the paper point's, Welch 95 % CI, p and verdict "
            "(higher / lower / inconclusive); reached: mean share of test episodes ending within the goal radius, "
            "and the seeds with at least half; closest approaches over the trajectory episodes (m); collapsed: "
            "frozen share ≥ 0.5.\n\n"
            + table(["point", "T (s)", "seeds", "rate", "vs paper", *SUMMARY_HEAD[5:]], rows)
            + "\n\nPer seed (saturation over the last 100 training episodes; dead share and bound held: the final "
              "actor on the training mission, sensitivity/aligned/collapse_diagnosis.csv; job minutes: training and "
              "test of the 3-seed ensemble, where recorded):\n\n"
            + table(["point", "seed", "T (s)", "rate", "reached", "median distance", "closest BS", "closest RIS",
                     "frozen share", "saturation", "accel. saturation", "dead share", "bound held", "job min"], seeds) + "\n")


def write(results: str | Path, out_dir: str | Path | None = None, n_boot: int = N_BOOT,
          report: str | Path | None = None) -> dict[str, Path]:
    """Compute every verdict of ``results`` and write claims.csv, goal_reach.csv, optimality_gap.csv, convergence.csv,
    the findings_*.csv of the beyond experiments that were run (``risjam.stats.findings``, ``risjam.stats.validity``),
    ris_proximity.csv and claims.md; with ``report``, also rewrite that report's generated section
    (:func:`splice_report`) from the same tables."""
    from risjam.storage.atomic import atomic_write_text
    from risjam.storage.schema import (CALIBRATION, CLAIMS, COLLAPSE, CONVERGENCE, FINDINGS_TABLES, FINDINGS_VALIDITY,
                                       GOAL_REACH, OPTIMALITY_GAP, RIS_PROXIMITY, VALIDITY_CLAIMS, write_table)

    results = Path(results)
    out_dir = Path(out_dir) if out_dir is not None else results
    tables = all_tables(results, n_boot)
    findings = fd.compute(results, n_boot)
    schemas = {"claims": CLAIMS, "goal_reach": GOAL_REACH, "optimality_gap": OPTIMALITY_GAP,
               "convergence": CONVERGENCE, "calibration": CALIBRATION, **{name: FINDINGS_TABLES[name] for name in findings},
               "findings_validity": FINDINGS_VALIDITY, "validity_claims": VALIDITY_CLAIMS,
               "ris_proximity": RIS_PROXIMITY, "collapse": COLLAPSE}
    paths = {}
    for name, schema in schemas.items():  # the beyond findings only for the experiments that were run
        df = findings[name] if name in findings else tables[name]
        if df is not None:
            paths[name] = write_table(df, out_dir / f"{name}.csv", schema)
    md = out_dir / "claims.md"
    atomic_write_text(md, claims_markdown(tables))
    paths["markdown"] = md
    if report is not None:
        paths["report"] = splice_report(report, report_block(results, n_boot, tables, findings))
    return paths


#: the generated part of a report: everything between these two lines is :func:`report_block`'s output
#: (its text is part of every committed REPORT, so it keeps the module path of its time, an alias: risjam.compat)
REPORT_BEGIN = "<!-- generated from the CSVs by `python -m risjam.experiments.claims --report`: do not edit below -->"
REPORT_END = "<!-- end of the generated tables -->"


def report_block(results: str | Path, n_boot: int = N_BOOT, tables: dict[str, object] | None = None,
                 findings: dict[str, pd.DataFrame | None] | None = None) -> str:
    """The generated part of ``REPORT.md``: the verdict tables (:func:`claims_markdown`), the beyond-the-paper
    findings (``findings.tables_markdown``; a "not run" line per absent ``beyond_*.csv``), the validity tables and the
    measured tables (:func:`to_markdown`, :func:`proximity_markdown`) and the reference check of TD3 / DDPG beside
    Stable-Baselines3 (``results/reference/``, when run: ``risjam.stats.reference``), computed from the CSVs of ``results``
    (``tables`` / ``findings``: :func:`all_tables`'s and ``findings.compute``'s output, if done already)."""
    tables = tables if tables is not None else all_tables(results, n_boot)
    verdicts = claims_markdown(tables)
    beyond = fd.tables_markdown(findings if findings is not None else fd.compute(results, n_boot))
    beyond += validity_markdown(tables.get("findings_validity"), tables.get("validity_claims"))
    return (verdicts + "\n## Beyond the paper\n\n" + beyond
            + "\n## Measured tables\n\n" + to_markdown(measure(results))
            + proximity_markdown(tables.get("ris_proximity"))
            + collapse_markdown(tables.get("collapse"), collapse_diagnosis_of(results))
            + gap_split_markdown(results) + ris_gain_markdown(results) + ablation_markdown(results)
            + envelope_pair_markdown(results) + aligned_markdown(results)
            + reference_markdown(results) + envelope_markdown(results))


def standoff_of(results: str | Path) -> pd.DataFrame | None:
    """The stand-off table (``risjam.stats.standoff.build``) when ``results`` holds the stand-off sweep, else None."""
    from risjam.stats import standoff

    sweep = Path(results) / standoff.STANDOFF_DIR / "runs"
    return standoff.build(results) if sweep.is_dir() else None


def validity_tables(results: str | Path, tables: dict[str, object], n_boot: int = N_BOOT
                    ) -> dict[str, pd.DataFrame | None]:
    """``findings_validity`` and ``validity_claims`` (:mod:`risjam.stats.validity`) when the validity experiment was
    run (both None otherwise); ``tables``: :func:`compute`'s output (the paper-model claims and convergence)."""
    from risjam.stats.statistics import pick_duration
    from risjam.stats.validity import read_validity, validity_claims, validity_effects

    validity = read_validity(results)
    if validity is None:
        return {"findings_validity": None, "validity_claims": None}
    test = fd.gathered_test_episodes(Path(results))
    return {"findings_validity": validity_effects(validity, test, pick_duration(validity), n_boot),
            "validity_claims": validity_claims(validity, tables["claims"], tables["convergence"], n_boot)}  # type: ignore[arg-type]


_MODEL_WORDS = {"distance": "R-U distance bound 10 m", "evm": "EVM 8 %", "noise": "σ² = −109 dBm", "all": "all bounds",
                "validated": "validated model"}


def validity_markdown(effects: pd.DataFrame | None, vclaims: pd.DataFrame | None) -> str:
    """The REPORT's Fig 16 tables: rates and optimality gaps per physical bound, and the claims decided again."""
    if effects is None or vclaims is None:
        return "\n### Which results survive a physically bounded model (Fig 16)\n\nNot run (no beyond_validity.csv).\n"
    t = effects.duration_s.iloc[0] if len(effects) else float("nan")
    from risjam.protocol.validity import ALL, BOUNDS, PRESET_MODELS

    models = [m for m in (*BOUNDS, ALL, *PRESET_MODELS) if m in set(effects.model)]  # the experiment's order
    rows = []
    for (system, plan), g in effects.groupby(["system", "plan"], sort=False):
        g = g.set_index("model")
        row = [system if plan == "committed" else f"{system} re-planned", f"{g.paper_rate.iloc[0]:.3f}"]
        for m in models:
            if m not in g.index:
                row.append("–")
                continue
            r = g.loc[m]
            frac = "" if not np.isfinite(r.fraction) else f"; {r.fraction:.2f} of Baseline 3"
            row.append(f"{r.rate:.3f} ({number(r['diff'])} {interval(r.ci_lo, r.ci_hi)}){frac}")
        rows.append(row)
    head = ["system", "paper model", *[_MODEL_WORDS.get(m, m) for m in models]]
    text = (f"\n### Which results survive a physically bounded model (Fig 16)\n\nMean rate at T = {t:g} s under each "
            "bound (bit/s/Hz), its change from the paper's model with the 95 % two-stage CI (paired per seed and test "
            "episode), and the fraction of the better Baseline 3 plan under that model (its committed plan or its "
            "re-plan for the model, whichever earns more: both are a local optimiser's plans, lower bounds of that "
            "model's optimum). Every cell: findings_validity.csv.\n\n" + table(head, rows) + "\n")
    tested = vclaims[vclaims.bounded_verdict != "Not re-tested"]
    flips = tested[tested.flipped]
    counts = ", ".join(f"{k} → {v}: {n}" for (k, v), n in
                       tested.groupby(["verdict", "bounded_verdict"]).size().sort_index().items())
    text += (f"\nThe claims decided again on the test episodes under all bounds (validity_claims.csv): "
             f"{len(tested)} re-tested, {len(vclaims) - len(tested)} training-curve claims not re-tested, "
             f"{len(flips)} {'verdict changes' if len(flips) == 1 else 'verdicts change'}. Paper model → bounded "
             f"model: {counts}.\n")
    if len(flips):
        rows = [[r.claim_id, r.system_a, r.system_b, f"{r.metric}, {r.duration}", f"{r.verdict}",
                 f"{number(r['diff'])} {interval(r.ci_lo, r.ci_hi)}", f"**{r.bounded_verdict}**",
                 f"{number(r.bounded_diff)} {interval(r.bounded_ci_lo, r.bounded_ci_hi)}", r.cause]
                for _, r in flips.iterrows()]
        text += "\n" + table(["claim", "A", "B", "metric", "paper model", "A − B, 95 % CI", "bounded model",
                              "A − B, 95 % CI", "seeds whose removal restores the paper-model verdict"], rows) + "\n"
    return text


def proximity(results: str | Path, steps: pd.DataFrame | None = None) -> pd.DataFrame | None:
    """Where each system earns its rate: ``findings.ris_proximity`` of the gathered per-slot test trajectories
    (``steps``, read from ``results`` when not given) at the nominal jammer, with q_R from ``landmarks.csv``; None
    without either table."""
    from risjam.storage.gather import gathered_table
    from risjam.storage.schema import LANDMARKS, has_table, read_table

    results = Path(results)
    if not has_table(results / "landmarks.csv"):
        return None
    ris = read_table(results / "landmarks.csv", LANDMARKS).set_index("name")
    steps = gathered_table(results, "test_steps") if steps is None else steps
    if steps is None or "ris" not in ris.index:
        return None
    return fd.ris_proximity(steps, ris.loc["ris", ["x", "y", "z"]].to_numpy(float))


def carrier_wavelength_m(rho_db: float) -> float:
    """The wavelength at which ρ (dB) at 1 m is the free-space loss, (λ/4π)² = ρ: λ = 4π √ρ (−30 dB: 0.397 m)."""
    return 4 * np.pi * 10 ** (rho_db / 20)


def far_field_distance_m(n_x: int, n_y: int, spacing_wavelengths: float, rho_db: float) -> tuple[float, float]:
    """2D²/λ of an n_x × n_y array (D its diagonal, (n_x d, n_y d)) in wavelengths, and in metres at the carrier of
    :func:`carrier_wavelength_m`."""
    d2 = (n_x * spacing_wavelengths) ** 2 + (n_y * spacing_wavelengths) ** 2  # D² in λ²
    return 2 * d2, 2 * d2 * carrier_wavelength_m(rho_db)


def far_field_text() -> str:
    """The far-field distances of the paper's two arrays (5 × 4, 5 × 8) on the shipped scenario."""
    from risjam.scenario import load_scenario

    sc = load_scenario()
    lam_m = carrier_wavelength_m(sc.rho_db)
    parts = []
    for n_y in (4, 8):
        wl, m = far_field_distance_m(sc.n_x, n_y, sc.spacing_wavelengths, sc.rho_db)
        parts.append(f"{wl:.1f} λ = {m:.1f} m for N = {sc.n_x * n_y} ({sc.n_x} × {n_y})")
    return (" and ".join(parts) + f" at λ = {lam_m:.3f} m ({299.792458 / lam_m:.0f} MHz), the carrier at which "
            f"ρ = {sc.rho_db:g} dB at 1 m is the free-space loss")


def proximity_markdown(prox: pd.DataFrame | None, duration_s: float = 30.0) -> str:
    """The table of :func:`proximity` at T = ``duration_s``, one row per system and seed ("" when absent)."""
    if prox is None or prox.empty:
        return ""
    at = prox[np.isclose(prox.duration_s, duration_s)]
    rows = [[system_label(r.algo, r.n_elements), r.seed, r.episodes, f"{r.closest_m:.2f}",
             *(f"{getattr(r, f'share_{d}m'):.2f}" for d in fd.PROXIMITY_RADII_M)] for r in at.itertuples(index=False)]
    head = ["system", "seed", "episodes", "closest to q_R (m)",
            *(f"rate share within {d} m" for d in fd.PROXIMITY_RADII_M)]
    return (f"\n### Where each system earns its rate (T = {duration_s:g} s, nominal jammer, the trajectory episodes of "
            f"the test)\n\nThe far-field array model needs d ≳ 2D²/λ: {far_field_text()}. Every row: "
            "ris_proximity.csv.\n\n" + table(head, rows) + "\n")


def splice_report(report: str | Path, block: str) -> Path:
    """Replace the text between :data:`REPORT_BEGIN` and :data:`REPORT_END` in ``report`` by ``block`` (atomic; the
    hand-written rest is kept).  A report without both markers, in that order, is a RisjamError and is not touched."""
    from risjam.storage.atomic import atomic_write_text
    from risjam.errors import RisjamError

    report = Path(report)
    try:
        text = report.read_text(encoding="utf-8")
    except OSError as exc:
        raise RisjamError(f"cannot read report {report}: {exc.strerror or exc}") from None
    head, sep, rest = text.partition(REPORT_BEGIN + "\n")
    _, sep2, tail = rest.partition(REPORT_END)
    if not sep or not sep2:
        raise RisjamError(f"{report} has no generated section: it needs the line {REPORT_BEGIN!r} and, after it, "
                          f"{REPORT_END!r}")
    atomic_write_text(report, head + sep + "\n" + block.strip("\n") + "\n\n" + REPORT_END + tail)
    return report


def generated_section(report: str | Path) -> str:
    """The generated text of a report as :func:`splice_report` wrote it (for checking it against the CSVs)."""
    text = Path(report).read_text(encoding="utf-8")
    return text.partition(REPORT_BEGIN + "\n")[2].partition(REPORT_END)[0].strip("\n")


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m risjam.stats.report", description=__doc__.split("\n")[0])
    parser.add_argument("results_pos", nargs="?", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--results", default=None, help="results directory with the tidy CSVs (default: results)")
    parser.add_argument("--out", default=None, help="where to write claims.csv, goal_reach.csv, optimality_gap.csv, "
                        "convergence.csv, findings_*.csv, claims.md (default: the results directory)")
    parser.add_argument("--tables", action="store_true", help="also print the descriptive tables (per T, trends...)")
    parser.add_argument("--report", default=None, help="also rewrite the generated section of this report (e.g. "
                        "results/REPORT.md) with the verdict and measured tables")
    args = parser.parse_args(argv)
    results = Path(args.results or args.results_pos or "results")
    from risjam.errors import RisjamError

    try:
        paths = write(results, args.out, report=args.report)
    except RisjamError as exc:
        print(f"risjam: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    print(paths["markdown"].read_text())
    if args.tables:
        print(to_markdown(measure(results)))


if __name__ == "__main__":  # pragma: no cover
    main()
