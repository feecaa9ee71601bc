"""``risjam compare``: your runs against every system of a results directory, by the REPORT's verdict rule.

For each system A of the given runs, each system B of ``--results`` (the committed reproduction), each metric and each
mission duration T both were tested at: the difference A - B of the means over training seeds of the per-seed mean
test metric at the nominal jammer, its 95 % Welch t CI over seeds, Welch's p, the exact permutation p, the seeds
needed for 80 % power, the two-stage bootstrap CI as a description, P(A better) and the verdict -- the statistics of
the REPORT (``measures.system_scores``, ``measures.test_term``, ``statistics.decide``), so a user's agent is judged
exactly as the paper's systems are in the REPORT.

Better direction per metric: ``mean_rate`` higher, ``final_distance`` lower, ``reached`` (the fraction of test
episodes ending within the goal radius, 0-1) higher.  Verdict: **Better** when the Welch CI excludes 0 in that direction,
**Worse** when it excludes 0 the other way, **Inconclusive** otherwise -- always when a learned side has a single
training seed (its CI over seeds is unbounded).  A run whose ``config.json`` says ``"learned": false`` (a scripted
policy) has no training randomness: only its episodes are resampled.

One learned seed: the spread between training runs of A is unmeasured, so ``ci_lo`` / ``ci_hi`` are -inf / inf and
the verdict is Inconclusive; beside them ``ci_lo_within_seed`` / ``ci_hi_within_seed`` give the CI with A's one seed
held fixed (only its test episodes resampled, B as always), labelled "within A's seed": it says how well the test
measured this trained agent, not how another training run would do.  P(A better) is the probability that a seed of A
drawn at random beats one of B in the better direction, ties counting half (two systems that never reach q_F tie).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.stats.measures import system_scores, test_term
from risjam.stats.statistics import N_BOOT, contrast_stats, decide
from risjam.storage.schema import COMPARE, VERDICT_COLUMNS, write_table

#: metric -> +1 if higher is better, -1 if lower is better
DIRECTIONS = {"mean_rate": +1, "final_distance": -1, "reached": +1}
WORDS = ("Better", "Worse", "Inconclusive")
RULE = ("Verdict rule (as in the REPORT): **Better** only when the 95 % Welch t CI of A - B on the per-seed means "
        "excludes 0 in the metric's better direction (rate: higher, finishing distance: lower, goal reached: higher); "
        "**Worse** when it excludes 0 the other way; **Inconclusive** otherwise -- in particular whenever a learned "
        "system has a single training seed. A non-learning side (a planner, a reference, a --scripted policy) is a "
        "constant: one-sample t; with no learned side, the CI is the test episodes' bootstrap. Measured "
        "false-positive rate on A/A nulls fitted to the committed results: 0.9-5.1 % at 5 and 10 seeds "
        "(calibration.csv; the earlier two-stage bootstrap rule: 8-17 %). compare.csv keeps the bootstrap CI "
        "(boot_lo, boot_hi) and that rule's verdict (verdict_bootstrap) beside it. P(A better): the chance that a "
        "seed of A drawn at random beats a seed of B drawn at random in the better direction, ties counting half.")
ONE_SEED = ("A has a single training seed: its spread between training runs is unmeasured, so the CI over seeds is "
            "unbounded and the verdict Inconclusive.  \"within A's seed\" is the 95 % CI with that seed held fixed "
            "(only its test episodes resampled): how precisely the test measured this one trained agent, not how "
            "another training run would do.  Train more seeds (a mapping {seed: policy}) for a verdict; a policy "
            "without training randomness is scored with --scripted (learned=False), which resamples only its "
            "episodes.")


def _nominal(test: pd.DataFrame) -> pd.DataFrame:
    return test[test["nominal"].to_numpy(bool)]


def _run_scores(run: Path, n_boot: int) -> dict:
    """The scores of the systems of one run directory (its ``learned`` flag from config.json applied)."""
    from risjam.storage.gather import gather, tables

    runs = gather([run])
    if not runs:
        raise RisjamError(f"--run {run}: not a run directory")
    tabs = tables(runs)
    if "test_episodes" not in tabs:
        raise RisjamError(f"--run {run}: no test yet (run `risjam test --run {run}` or `risjam.evaluate`)")
    scores = system_scores(_nominal(tabs["test_episodes"]), n_boot)
    learned = runs[0].config.get("learned")
    if learned is not None:
        scores = {k: dataclasses.replace(s, learned=bool(learned)) for k, s in scores.items()}
    return scores


def compare(runs: Sequence[str | os.PathLike], results: str | os.PathLike = "results",
            metrics: Sequence[str] = tuple(DIRECTIONS), durations: Sequence[float] | None = None,
            n_boot: int = N_BOOT) -> pd.DataFrame:
    """The :data:`risjam.storage.schema.COMPARE` table of ``runs`` against every system of ``results`` (see the module)."""
    from risjam.storage.gather import load

    bad = [m for m in metrics if m not in DIRECTIONS]
    if bad or not metrics:
        raise RisjamError(f"--metric {','.join(metrics)}: choose from {', '.join(DIRECTIONS)}")
    if not runs:
        raise RisjamError("compare needs at least one --run DIR")
    if not Path(results).is_dir():
        raise RisjamError(f"--results {results}: no such directory")
    ref_tabs = load([results])
    if "test_episodes" not in ref_tabs:
        raise RisjamError(f"--results {results}: no test_episodes table to compare against")
    refs = system_scores(_nominal(ref_tabs["test_episodes"]), n_boot)
    rows, seen = [], {}
    for run in map(Path, runs):
        for name_a, a in _run_scores(run, n_boot).items():
            if name_a in seen:
                raise RisjamError(f"--run {seen[name_a]} and --run {run} both hold system {name_a}: give one of them "
                                  "another --label (risjam test --policy/--sb3 --label, risjam train --label)")
            seen[name_a] = run
            for name_b, b in refs.items():
                common = sorted(set(np.round(a.durations, 9)) & set(np.round(b.durations, 9)))
                if durations is not None:
                    common = [t for t in common if np.isclose(t, durations).any()]
                for metric in metrics:
                    d = DIRECTIONS[metric]
                    for t in common:
                        ta, tb = test_term(a, metric, t, [t]), test_term(b, metric, t, [t])
                        key = f"compare-{name_a}-{name_b}-{metric}-{t:g}"
                        st = decide([ta], [tb], d, key, WORDS)
                        within = (np.nan, np.nan)
                        if ta.learned and ta.point.size == 1:  # one seed: the CI with it held fixed, labelled so
                            w = contrast_stats([dataclasses.replace(ta, learned=False)], [tb], d, key)
                            within = (w["ci_lo"], w["ci_hi"])
                        ja = int(np.nonzero(np.isclose(a.durations, t))[0][0])
                        jb = int(np.nonzero(np.isclose(b.durations, t))[0][0])
                        rows.append({"system_a": name_a, "run": str(run), "system_b": name_b, "metric": metric,
                                     "duration_s": float(t), "seeds_a": ta.point.size, "seeds_b": tb.point.size,
                                     "episodes_a": int(a.episodes[:, ja].min()),
                                     "episodes_b": int(b.episodes[:, jb].min()),
                                     "mean_a": st["mean_a"], "mean_b": st["mean_b"], "diff": st["diff"],
                                     **{k: st[k] for k in VERDICT_COLUMNS}, "ci_lo_within_seed": within[0],
                                     "ci_hi_within_seed": within[1], "p_better": st["p_improve"],
                                     "verdict": st["verdict"], "verdict_bootstrap": st["verdict_bootstrap"]})
    if not rows:
        raise RisjamError(f"no mission duration T tested both by {', '.join(map(str, runs))} and by {results}")
    return pd.DataFrame(rows, columns=list(COMPARE.columns))


def _num(v: float, digits: int = 3) -> str:
    return "inf" if v == np.inf else "-inf" if v == -np.inf else f"{v:.{digits}f}"


def _ci(r) -> str:
    """The CI over seeds, and for one learned seed of A also the CI within that seed, labelled."""
    text = f"[{_num(r.ci_lo)}, {_num(r.ci_hi)}]"
    lo = getattr(r, "ci_lo_within_seed", np.nan)
    if not pd.isna(lo):
        text += f"; within A's seed [{_num(lo)}, {_num(r.ci_hi_within_seed)}]"
    return text


def _one_seed(df: pd.DataFrame) -> bool:
    return "ci_lo_within_seed" in df.columns and bool(df.ci_lo_within_seed.notna().any())


_NAMES = {"mean_rate": "rate (bit/s/Hz)", "final_distance": "finishing distance (m)", "reached": "goal reached (0-1)"}


def to_markdown(df: pd.DataFrame) -> str:
    """One markdown table per metric, then the verdict rule."""
    from risjam.stats.markdown import table

    blocks = []
    for metric in (m for m in DIRECTIONS if m in set(df.metric)):
        sub = df[df.metric == metric]
        head = ["A", "B", "T (s)", "seeds A/B", "episodes A/B", "mean A", "mean B", "A - B", "95 % CI (Welch)",
                "p (Welch)", "P(A better)", "verdict"]
        body = [(r.system_a, r.system_b, f"{r.duration_s:g}", f"{r.seeds_a}/{r.seeds_b}",
                 f"{r.episodes_a}/{r.episodes_b}", _num(r.mean_a), _num(r.mean_b), _num(r.diff),
                 _ci(r), "–" if np.isnan(r.p_value) else f"{r.p_value:.3f}", f"{r.p_better:.2f}", r.verdict)
                for r in sub.itertuples()]
        blocks.append(f"**{_NAMES[metric]}** ({'higher' if DIRECTIONS[metric] > 0 else 'lower'} is better)\n\n"
                      + table(head, body))
    return "\n\n".join(blocks) + "\n\n" + RULE + ("\n\n" + ONE_SEED if _one_seed(df) else "") + "\n"


def write(df: pd.DataFrame, out_dir: str | os.PathLike) -> tuple[Path, Path]:
    """``out_dir/compare.csv`` (schema :data:`risjam.storage.schema.COMPARE`) and ``out_dir/compare.md``, atomically."""
    from risjam.storage.atomic import atomic_write_text

    out = Path(out_dir)
    csv = write_table(df, out / "compare.csv", COMPARE)
    md = out / "compare.md"
    atomic_write_text(md, to_markdown(df))
    return csv, md


def summary_text(df: pd.DataFrame) -> str:
    """A plain-text version for the terminal: per metric, one line per (A, B, T)."""
    lines = []
    for metric in (m for m in DIRECTIONS if m in set(df.metric)):
        sub = df[df.metric == metric]
        lines.append(f"{_NAMES[metric]} ({'higher' if DIRECTIONS[metric] > 0 else 'lower'} is better): A - B, "
                     "95 % CI, P(A better)")
        w_a, w_b = max(map(len, sub.system_a)), max(map(len, sub.system_b))
        lines += [f"  {r.system_a:<{w_a}}  vs {r.system_b:<{w_b}}  T={r.duration_s:<4g} {_num(r.diff):>8}  "
                  f"{_ci(r)}  P={r.p_better:.2f}  {r.verdict}" for r in sub.itertuples()]
    if _one_seed(df):
        lines.append(ONE_SEED)
    lines.append("P(A better): a random seed of A against a random seed of B, ties counting half.")
    return "\n".join(lines)


def run_compare(runs: Sequence[str | os.PathLike], results: str | os.PathLike, out_dir: str | os.PathLike | None,
                metrics: Sequence[str] = tuple(DIRECTIONS), durations: Sequence[float] | None = None,
                echo: Callable[[str], None] = print) -> tuple[Path, Path]:
    """``risjam compare``: :func:`compare`, print it, write it to ``out_dir`` (default: the first run directory)."""
    df = compare(runs, results, metrics, durations)
    echo(summary_text(df))
    paths = write(df, Path(out_dir) if out_dir is not None else Path(runs[0]))
    echo(f"wrote {paths[0]}, {paths[1]}")
    return paths
