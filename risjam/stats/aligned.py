"""The rate-aligned learners (issue #32): the paper's claims judged again with learners whose reward asks for the rate,
and their distance to the optimum.

The systems are run directories under ``results/aligned/`` trained on the paper schedule (5 seeds x 3000 episodes)
with the best point of the reward ablation (``sensitivity/aligned``, :mod:`risjam.stats.ablation`), labelled
``<system>-aligned``: the learner options of :data:`ALIGNED_HP` (potential shaping, the clock, the terminal penalty
on d_{T_w}, reward scaling, γ = 0.997), everything else as the paper's systems.

Tables (schemas ``CLAIMS``, ``ABLATION`` and ``ALIGNED_OPTIMUM``):

* ``claims.csv``: every claim of Sec. V whose systems were trained aligned (:func:`aligned_claims`: the paper's
  claims with each system replaced by its aligned twin, group ``aligned``), decided by the same rule as the paper's
  block (``claims.evaluate_claims``: Welch's 95 % t CI on per-seed means); and per aligned system, the aligned learner
  against the paper's learner of the same system (group ``aligned-vs-paper``, Better / Worse / Inconclusive).
* ``seeds.csv`` (:func:`seeds_table`, schema ``ABLATION``): per system, seed and T, as the ablation's points.
* ``optimum.csv`` (:func:`optimum_table`): per aligned system at T, its rate over seeds (Welch CI) as a fraction of
  the rate-optimal plan of the same N on the paper's model (Baseline 3 with its 10 m RIS stand-off: the committed
  N = 20 plan, the N = 0 and N = 40 plans of ``optimal/paper``; it earns about half its rate within 10 m of the BS,
  where the path-loss model does not hold, so these fractions are of a plan, not of an admissible optimum), and its rate and its return under the aligned reward (``returns.default_specs``'s "aligned" at
  γ = 0.997, from the test trajectories) as fractions of the return-optimal plan under that reward
  (``gap/baseline3-aligned-return-N{0,20,40}``, where planned).

``python -m risjam.stats.aligned [RESULTS]`` writes the three to ``RESULTS/aligned/``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.stats.claims import SYSTEM_NAMES, Claim, evaluate_claims, paper_claims
from risjam.stats.measures import convergence_table, read_results, system_scores
from risjam.stats.returns import ALIGNED_GAMMA, default_specs, flight_returns, return_table, run_distance0
from risjam.stats.statistics import N_BOOT, Term, welch_contrast
from risjam.storage.gather import gather, tables
from risjam.storage.schema import ALIGNED_OPTIMUM, CLAIMS, TRAIN, validate, write_table

#: the learner options of the rate-aligned systems: the ablation's best point (``--hp`` of ``risjam train``)
ALIGNED_HP = {"shaping": "potential", "clock": True, "terminal": True, "terminal_penalty": 30.0,
              "reward_scale": 0.01, "gamma": ALIGNED_GAMMA}
ALIGNED_DIR = "aligned"
SUFFIX = "-aligned"
#: the paper's system -> its aligned twin (the systems that can be trained aligned: the learned ones)
TWINS = {SYSTEM_NAMES[k]: SYSTEM_NAMES[k].replace(" ", f"{SUFFIX} ", 1)
         for k in ("td3-20", "td3-40", "ddpg-20", "ddpg-40", "baseline1", "baseline2")}
#: the rate-optimal plan per N on the paper's model (10 m RIS stand-off; it earns half its rate within 10 m of the BS) (run directories relative to the results directory)
RATE_PLANS = {0: "optimal/paper/baseline3-N0", 20: "runs/baseline3-N20", 40: "optimal/paper/baseline3-N40"}
#: the return-optimal plan under the aligned reward per N (``--hp objective=return --hp reward=aligned``)
RETURN_PLANS = {n: f"gap/baseline3-aligned-return-N{n}" for n in (0, 20, 40)}
SEED_DURATIONS = (30.0, 40.0)  # the per-seed rows the REPORT shows
VS_PAPER = (("mean_rate", "30", +1), ("mean_rate", "mean", +1), ("final_distance", "30", -1),
            ("final_distance", "40", -1), ("reached", "30", +1), ("reached", "40", +1))


def _rename(side: Sequence[tuple[str, float]]) -> tuple[tuple[str, float], ...] | None:
    if any(s not in TWINS for s, _ in side):
        return None
    return tuple((TWINS[s], w) for s, w in side)


def aligned_claims(available: Sequence[str]) -> list[Claim]:
    """The paper's claims on the aligned twins (every system of the claim among ``available``), and each available
    twin against the paper's system."""
    out = []
    for c in paper_claims():
        a, b = _rename(c.side_a), _rename(c.side_b)
        if a is None or b is None or any(s not in available for s, _ in (*a, *b)):
            continue
        out.append(Claim(f"aligned-{c.claim_id}", c.figure, c.statement, c.metric, c.how, a, b, c.direction,
                         group="aligned"))
    n20, n40 = TWINS[SYSTEM_NAMES["td3-20"]], TWINS[SYSTEM_NAMES["td3-40"]]
    if n20 in available and n40 in available:  # Fig 7's N = 40 above N = 20, which the paper block reads as distance
        for how in ("30", "mean"):
            out.append(Claim(f"aligned-n40-rate-td3-{how}", "Fig 7", "a larger RIS (N = 40) gives TD3 a higher data "
                             "rate", "mean_rate", how, ((n40, 1.0),), ((n20, 1.0),), +1, group="aligned"))
    for paper, twin in TWINS.items():
        if twin not in available:
            continue
        for metric, how, direction in VS_PAPER:
            out.append(Claim(f"vs-paper-{twin.replace(' ', '').replace('=', '')}-{metric}-{how}", "issue #32",
                             "the rate-aligned learner beats the paper's learner of the same system", metric, how,
                             ((twin, 1.0),), ((paper, 1.0),), direction, group="aligned-vs-paper"))
    return out


def aligned_runs(results: str | Path):
    """The complete, tested run directories under ``results/aligned`` (``GatheredRun``s)."""
    base = Path(results) / ALIGNED_DIR
    runs = [r for r in gather([base]) if r.test_dir is not None] if base.is_dir() else []
    if not runs:
        raise RisjamError(f"{base}: no tested rate-aligned run (train with risjam train --label <system>-aligned, "
                          "then risjam test --run)")
    for r in runs:  # the block judges the ablation's point and nothing else
        hp = r.config.get("hyperparameters", {})
        off = {k: hp.get(k) for k, v in ALIGNED_HP.items() if hp.get(k) != v}
        if off:
            raise RisjamError(f"{r.path}: not trained with the aligned options (differs in {off})")
    return runs


def claims_table(results: str | Path, n_boot: int = N_BOOT) -> tuple[pd.DataFrame, list[tuple[Claim, str]]]:
    """The ``CLAIMS`` rows of :func:`aligned_claims` and the claims skipped (with the reason)."""
    tabs = tables(aligned_runs(results), names=("train", "test_episodes"))
    mine = tabs["test_episodes"]
    _, paper_nominal, _ = read_results(Path(results))
    nominal = pd.concat([paper_nominal, mine[mine.nominal]], ignore_index=True)
    scores = system_scores(nominal, n_boot)
    train = tabs.get("train")
    if train is None:
        train = TRAIN.empty()
    available = [s for s in TWINS.values() if s in scores]
    table, skipped = evaluate_claims(aligned_claims(available), scores, convergence_table(train))
    return validate(table, CLAIMS, where="aligned claims"), skipped


def _plan(results: Path, rel: str | None, duration_s: float) -> tuple[float, float, str]:
    """(mean rate on the test episodes, aligned return of the trajectories, path) of a plan at T; NaN if absent."""
    if rel is None or not (results / rel).is_dir():
        return np.nan, np.nan, ""
    runs = [r for r in gather([results / rel]) if r.test_dir is not None]
    if not runs:
        return np.nan, np.nan, ""
    tabs = tables(runs, names=("test_episodes", "test_steps"))
    eps = tabs["test_episodes"]
    eps = eps[eps.nominal & np.isclose(eps.duration_s, duration_s)]
    if eps.empty:  # not planned at this T
        return np.nan, np.nan, ""
    ret = _aligned_returns(tabs["test_steps"], runs[0].config, duration_s)
    return float(eps.mean_rate.mean()), float(ret.episode_return.mean()), rel


def _aligned_returns(steps: pd.DataFrame, config: dict, duration_s: float) -> pd.DataFrame:
    """Per seed at T: the return of the aligned reward at γ = 0.997 from q_0 (``returns.flight_returns``)."""
    d0, zeta = run_distance0(config)
    spec = [s for s in default_specs(zeta) if s.reward == "aligned" and s.gamma == ALIGNED_GAMMA]
    table = return_table(flight_returns(steps[steps.nominal], d0, zeta, spec))
    return table[np.isclose(table.duration_s, duration_s)]


def _ci(values: np.ndarray) -> tuple[float, float]:
    if values.size < 2:
        return -np.inf, np.inf
    w = welch_contrast([Term("x", 1.0, values, None, True)])
    return float(w["t_lo"]), float(w["t_hi"])


def optimum_table(results: str | Path, durations: Sequence[float] = (30.0, 40.0)) -> pd.DataFrame:
    """The ``ALIGNED_OPTIMUM`` rows: per aligned system and T, its rate and return beside the plans (module docstring)."""
    results = Path(results)
    rows = []
    memo: dict[tuple[str | None, float], tuple[float, float, str]] = {}  # a plan's numbers, read once per (plan, T)

    def plan(rel: str | None, T: float) -> tuple[float, float, str]:
        if (rel, T) not in memo:
            memo[rel, T] = _plan(results, rel, T)
        return memo[rel, T]

    for run in aligned_runs(results):
        tabs = tables([run], names=("test_episodes", "test_steps"))
        eps = tabs["test_episodes"]
        algo, n = str(eps.algo.iloc[0]), int(eps.n_elements.iloc[0])
        for T in durations:
            at = eps[eps.nominal & np.isclose(eps.duration_s, T)]
            if at.empty:
                continue
            per_seed = at.groupby("seed", sort=True)
            rate = per_seed.mean_rate.mean().to_numpy()
            reached = per_seed.reached.mean().to_numpy()
            ret = _aligned_returns(tabs["test_steps"], run.config, T).set_index("seed").episode_return
            rate_plan, _, rate_dir = plan(RATE_PLANS.get(n), T)
            ret_plan_rate, ret_plan_return, ret_dir = plan(RETURN_PLANS.get(n), T)
            lo, hi = _ci(rate)
            rows.append({"algo": algo, "n_elements": n, "duration_s": float(T), "seeds": int(rate.size),
                         "rate": float(rate.mean()), "rate_lo": lo, "rate_hi": hi,
                         "reached": float(reached.mean()), "seeds_reaching": int((reached >= 0.5).sum()),
                         "rate_plan": rate_dir, "rate_plan_rate": rate_plan,
                         "of_rate_plan": float(rate.mean()) / rate_plan,
                         "of_rate_plan_lo": lo / rate_plan, "of_rate_plan_hi": hi / rate_plan,
                         "return_plan": ret_dir, "return_plan_rate": ret_plan_rate,
                         "reward_gap": ret_plan_rate / rate_plan,
                         "return_plan_return": ret_plan_return, "learner_return": float(ret.mean()),
                         "rate_of_return_plan": float(rate.mean()) / ret_plan_rate,
                         "return_of_return_plan": float(ret.mean()) / ret_plan_return})
    return validate(pd.DataFrame(rows, columns=list(ALIGNED_OPTIMUM.columns)), ALIGNED_OPTIMUM, where="aligned optimum")


def aligned_markdown(results: str | Path) -> str:
    """The REPORT block of the rate-aligned systems from ``aligned/claims.csv`` and ``aligned/optimum.csv`` ("" when
    absent): each paper claim judged on the aligned twins beside its verdict in the paper block (claims.csv), the
    aligned learners against the paper's, and their fractions of the optimum."""
    from risjam.stats.markdown import table
    from risjam.storage.schema import has_table, read_optional, read_table

    results = Path(results)
    base = results / ALIGNED_DIR
    if not (has_table(base / "claims.csv") and has_table(base / "optimum.csv")):
        return ""
    claims, opt = read_table(base / "claims.csv", CLAIMS), read_table(base / "optimum.csv", ALIGNED_OPTIMUM)
    paper = read_optional(results / "claims.csv", CLAIMS)
    paper = paper.set_index("claim_id") if paper is not None else None
    f = lambda x: f"{x:+.3f}" if abs(x) < 10 else f"{x:+.1f}"  # noqa: E731
    p = lambda x: "–" if not np.isfinite(x) else f"{x:.2g}"  # noqa: E731

    def row(r, with_paper: bool) -> list[str]:
        out = [r.claim_id, r.duration, f"{r.system_a} − {r.system_b}", f"{r.seeds_a}/{r.seeds_b}",
               f"{f(r.diff)} [{f(r.ci_lo)}, {f(r.ci_hi)}]", p(r.p_value), r.verdict]
        if with_paper:
            key = r.claim_id.removeprefix("aligned-")
            out.append(paper.verdict[key] if paper is not None and key in paper.index else "–")
        return out
    d0, zeta = run_distance0(aligned_runs(results)[0].config)
    zeta_d0 = zeta * d0
    same = claims[claims.group == "aligned"]
    vs = claims[claims.group == "aligned-vs-paper"]
    ci = lambda m, lo, hi: f"{m:.3f} [{lo:.3f}, {hi:.3f}]" if np.isfinite(lo) else f"{m:.3f}"  # noqa: E731
    num = lambda x, k=3: "–" if not np.isfinite(x) else f"{x:.{k}f}"  # noqa: E731
    opt_rows = [[f"{r.algo} N={r.n_elements}", f"{r.duration_s:g}", r.seeds, ci(r.rate, r.rate_lo, r.rate_hi),
                 f"{r.reached:.2f}", f"{r.seeds_reaching}/{r.seeds}", num(r.rate_plan_rate),
                 ci(r.of_rate_plan, r.of_rate_plan_lo, r.of_rate_plan_hi), num(r.return_plan_rate), num(r.reward_gap),
                 num(r.rate_of_return_plan),
                 num(r.return_of_return_plan)] for r in opt.itertuples(index=False)]
    return ("\n### With a rate-aligned learner (aligned/, the paper schedule)\n\n"
            "The paper's claims judged again on systems trained with the reward ablation's γ = 0.997 point "
            "(potential shaping, clock, terminal penalty 30, reward scale 0.01; risjam.stats.aligned), by the same "
            "rule as the paper block (Welch's 95 % t CI on per-seed means). *paper block*: the verdict of the same claim "
            "on the paper's learners (claims.csv).\n\n"
            + table(["claim", "T", "A − B", "seeds", "diff [95 % CI]", "p", "verdict", "paper block"],
                    [row(r, True) for r in same.itertuples(index=False)])
            + "\n\nThe aligned learner against the paper's learner of the same system (Better / Worse / "
              "Inconclusive):\n\n"
            + table(["claim", "T", "A − B", "seeds", "diff [95 % CI]", "p", "verdict"],
                    [row(r, False) for r in vs.itertuples(index=False)])
            + "\n\nAgainst the optimum (aligned/optimum.csv): rate over seeds [Welch 95 % CI]; reached: mean share of "
              "test episodes ending within the goal radius, and the seeds with at least half; of plan: the rate as "
              "a fraction of the rate-optimal plan of the same N (paper model, 10 m RIS stand-off); reward gap: the "
              "return-optimal plan's rate over the rate-optimal plan's (what the aligned reward asks for); of return "
              "plan: rate and aligned return (γ = 0.997) as fractions of the return-optimal plan under the aligned "
              f"reward (– where not planned). The aligned return holds the constant ζ d_0 ({zeta_d0:.0f} here), so its "
              "fractions are near 1 for any flight that arrives; the rate fractions are the telling ones.\n\n"
            + table(["system", "T (s)", "seeds", "rate", "reached", "seeds reaching", "plan rate", "of plan",
                     "return plan rate", "reward gap", "rate of return plan", "return of return plan"], opt_rows) + "\n"
            + _seeds_markdown(base))


def _seeds_markdown(base: Path) -> str:
    """Per seed (``aligned/seeds.csv``), with the dead share and the bound held from ``aligned/collapse_diagnosis.csv``
    (``risjam results diagnose-collapse results/aligned``) where it was run."""
    from risjam.stats.markdown import table
    from risjam.storage.schema import ABLATION, COLLAPSE_DIAGNOSIS, has_table, read_optional, read_table

    if not has_table(base / "seeds.csv"):
        return ""
    per = read_table(base / "seeds.csv", ABLATION)
    diag = read_optional(base / "collapse_diagnosis.csv", COLLAPSE_DIAGNOSIS)

    def why(system: str, seed: int) -> list[str]:
        if diag is None:
            return ["–", "–"]
        algo, n = system.split(" N=")
        d = diag[(diag.run == f"{algo}-N{n}") & (diag.seed == seed)]
        return ["–", "–"] if d.empty else [f"{d.dead_share.iloc[0]:.2f}", d.lock.iloc[0]]
    rows = [[r.point, r.seed, f"{r.duration_s:g}", f"{r.rate:.3f}", f"{r.reached:.2f}", f"{r.median_distance_m:.1f}",
             f"{r.closest_bs_m:.1f}", f"{r.closest_ris_m:.1f}", f"{r.frozen_share:.2f}",
             f"{r.accel_saturation_last100:.2f}", *why(r.point, r.seed)]
            for r in per[per.duration_s.isin(SEED_DURATIONS)].itertuples(index=False)]
    return ("\nPer seed (aligned/seeds.csv; accel. saturation over the last 100 training episodes; dead share and bound "
            "held: the final actor on the training mission, aligned/collapse_diagnosis.csv):\n\n"
            + table(["system", "seed", "T (s)", "rate", "reached", "median distance", "closest BS", "closest RIS",
                     "frozen share", "accel. saturation", "dead share", "bound held"], rows) + "\n")


def seeds_table(results: str | Path) -> pd.DataFrame:
    """Per aligned system, seed and T: the ablation's per-seed columns (``ablation.point_rows``, schema
    ``ABLATION``; ``point`` is the system): rate, goal reach, distances, closest approaches, collapse statistics."""
    from risjam.stats.ablation import point_rows
    from risjam.storage.schema import ABLATION

    rows = []
    for run in aligned_runs(results):
        config = run.config
        rows += point_rows(f"{config.get('label', config['algo'])} N={config['n_elements']}", run.path)
    return validate(pd.DataFrame(rows, columns=list(ABLATION.columns)), ABLATION, where="aligned seeds")


def write(results: str | Path, n_boot: int = N_BOOT) -> list[Path]:
    """``results/aligned/claims.csv``, ``optimum.csv`` and ``seeds.csv``."""
    from risjam.storage.schema import ABLATION

    results = Path(results)
    claims, skipped = claims_table(results, n_boot)
    for c, why in skipped:
        print(f"aligned: skipped {c.claim_id}: {why}", file=sys.stderr)
    out = results / ALIGNED_DIR
    return [write_table(claims, out / "claims.csv", CLAIMS),
            write_table(optimum_table(results), out / "optimum.csv", ALIGNED_OPTIMUM),
            write_table(seeds_table(results), out / "seeds.csv", ABLATION)]


def _main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m risjam.stats.aligned", description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="?", default="results")
    args = ap.parse_args(argv)
    try:
        for path in write(args.results):
            print(path)
    except RisjamError as e:
        sys.exit(f"error: {e}")


if __name__ == "__main__":
    _main()
