"""Beyond the paper (Figs 12-15) as numbers with CIs, computed from the ``beyond_*.csv`` tables alone (Fig 16:
:mod:`risjam.stats.validity`).

The figures show the four beyond-the-paper experiments (``risjam.protocol.beyond``); this module states what they
show as tables a reader can check, for the REPORT's "Beyond the paper" section (``report.report_block``) and as
``findings_*.csv`` (schemas in :mod:`risjam.storage.schema`), so no number of that section is typed by hand:

* :func:`csi_crossovers`: how bad Baseline 2's CSI may get (NMSE in dB, or delay in slots) before a CSI-free system
  (TD3, the co-phased straight flight; ``statistics.CSI_FREE_ALGOS``) is as good: the level at which Baseline 2's
  mean-rate curve falls to the CSI-free system's mean rate (``statistics.crossover``, linear between grid points).
* :func:`phase_bit_losses`: the rate lost with b-bit RIS phases, and whether training with the quantiser
  (``td3-b1``) recovers it.
* :func:`jammer_motion_effects`: the change of rate and finishing distance against a moving jammer.
* :func:`ris_size_gains`: the rate per RIS size N along a fixed flight and the gain of co-phased / Dinkelbach phases
  over θ = 0; :func:`smallest_gain_n` is the smallest N whose gain CI excludes 0.

**Statistics** (:mod:`risjam.stats.statistics`, shared with the claims; formatting: :mod:`risjam.stats.markdown`): the unit of
evidence is the training seed.  95 % percentile-bootstrap CIs, two-stage: each learned system's training seeds are
resampled with replacement (independently per system: different training runs), then the test episodes with the same
indices for every system, seed and setting (episode e has the same fading everywhere: common random numbers, so the
episode stage is paired; the episodes used are those present for every system compared).  A difference within one
policy (b bits vs continuous, moving vs static jammer) is taken per seed and episode before resampling.  Non-learned
systems (the reference flights) have no seed stage.  A learned system with one seed makes the CI unbounded.  A
crossover replicate may lie outside the grid (Baseline 2 already below at the best CSI: -inf; never below: +inf), so
its CI is made of order statistics (no interpolation) and an endpoint outside the grid is written as such
("< -30 dB", "> 0 dB").
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from risjam.errors import RisjamError
from risjam.stats.markdown import interval, number, table
from risjam.stats.proximity import PROXIMITY_RADII_M, node_proximity_of
from risjam.stats.statistics import (BOOT_SEED, CI_LEVEL, CSI_FREE_ALGOS, N_BOOT, at_duration, common_episodes,
                                     crossover, difference, episode_counts, episode_term, is_learned, outcome_cube,
                                     pick_duration, system_label, tail_probability)
from risjam.storage.schema import (BEYOND_TABLES, FINDINGS_CSI, FINDINGS_JAMMER_MOTION, FINDINGS_PHASE_BITS,
                                   FINDINGS_RIS_SIZE, has_table, read_table)

IMPAIRMENT_UNITS = {"nmse_db": "dB", "delay_slots": "slots"}
_MOTION = ["jammer_motion", "jammer_speed_mps", "jammer_memory", "jammer_patrol_radius_m"]
#: RIS-size gains: phase setting -> the θ = 0 flight it is compared with (same straight flight, same episodes)
GAINS = {"straight-cophase": "straight", "straight-dinkelbach": "straight"}


# =====================================================================================================================
# Cubes of outcomes and their bootstrap
# =====================================================================================================================
def _curve_replicates(values: np.ndarray, counts: np.ndarray, learned: bool, rng: np.random.Generator
                      ) -> np.ndarray:
    """Two-stage replicates (n_boot, L) of a curve's mean over seeds and episodes: one seed draw per replicate for the
    whole curve (a seed's policy flies every setting); a single learned seed keeps its seed (episode stage only)."""
    per_seed = np.einsum("be,lse->bls", counts, values) / values.shape[2]
    s = values.shape[1]
    if not learned or s < 2:
        return per_seed.mean(axis=2)
    pick = rng.integers(0, s, size=(counts.shape[0], s))
    return np.take_along_axis(per_seed, pick[:, None, :], axis=2).mean(axis=2)


def _rng(key: str) -> np.random.Generator:
    return np.random.default_rng([BOOT_SEED, zlib.crc32(key.encode())])


# =====================================================================================================================
# 1. What CSI is worth
# =====================================================================================================================
def _crossing(x: np.ndarray, y: np.ndarray, level: float) -> float:
    """``crossover`` with the grid ends made explicit: -inf if y is at or below ``level`` at the best CSI (x[0]),
    +inf if it never falls to it within the grid."""
    if y[0] <= level:
        return -np.inf
    c = crossover(x, y, level)
    return np.inf if c is None else c




def csi_crossovers(beyond_csi: pd.DataFrame, test_episodes: pd.DataFrame, duration_s: float = 30.0,
                   n_boot: int = N_BOOT) -> pd.DataFrame:
    """Per Baseline 2 system, impairment and CSI-free system of ``test_episodes`` (nominal jammer, T =
    ``duration_s``): the impairment level where Baseline 2's mean rate falls to the CSI-free one's, its 95 % CI
    (order statistics of the two-stage replicates; ±inf: outside the grid, see :func:`_crossing`), the fractions of
    replicates already below at the best CSI and with no crossover in the grid.  A single learned seed: the
    crossover CI is unbounded (``single_seed``) and the fractions are over the episode stage alone."""
    rows = []
    b2 = at_duration(beyond_csi, duration_s)
    test = at_duration(test_episodes, duration_s)
    free = test[test["nominal"] & test["algo"].isin(CSI_FREE_ALGOS)]
    for (algo, n, imp), g in b2.groupby(["algo", "n_elements", "impairment"], sort=True):
        levels = np.sort(g["level"].unique())
        for (f_algo, f_n), fg in free.groupby(["algo", "n_elements"], sort=True):
            episodes = common_episodes(g, fg)
            if episodes.size == 0:
                continue
            counts = episode_counts(duration_s, episodes.size, n_boot)
            curve = outcome_cube(g, ["level"], [(lv,) for lv in levels], episodes)
            ref = outcome_cube(fg, [], [()], episodes)
            f_learned = is_learned(str(f_algo))
            key = f"csi-{algo}-{n}-{imp}-{f_algo}-{f_n}"
            rng = _rng(key)
            y_boot = _curve_replicates(curve, counts, True, rng)
            r_boot = _curve_replicates(ref, counts, f_learned, rng)[:, 0]
            x, y, level = levels, curve.mean(axis=(1, 2)), float(ref.mean())
            boot = np.array([_crossing(x, yb, rb) for yb, rb in zip(y_boot, r_boot)])
            single = curve.shape[1] < 2 or (f_learned and ref.shape[1] < 2)
            a = tail_probability(CI_LEVEL)
            lo, hi = (-np.inf, np.inf) if single else np.quantile(boot, [a, 1 - a], method="inverted_cdf")
            rows.append({"system": system_label(algo, n), "algo": algo, "n_elements": n, "impairment": imp,
                         "free_system": system_label(f_algo, f_n), "free_algo": f_algo, "free_n_elements": f_n,
                         "duration_s": duration_s, "seeds": curve.shape[1], "free_seeds": ref.shape[1],
                         "episodes": episodes.size, "grid_lo": float(x[0]), "grid_hi": float(x[-1]),
                         "best_rate": float(y[0]), "free_rate": level, "crossover": _crossing(x, y, level),
                         "ci_lo": float(lo), "ci_hi": float(hi), "below_at_best": bool(y[0] <= level),
                         "frac_below_at_best": float(np.mean(boot == -np.inf)),
                         "frac_no_crossover": float(np.mean(boot == np.inf)), "single_seed": bool(single)})
    return pd.DataFrame(rows, columns=list(FINDINGS_CSI.columns))


# =====================================================================================================================
# 2. Discrete RIS phases
# =====================================================================================================================


def phase_bit_losses(beyond_phase_bits: pd.DataFrame, duration_s: float = 30.0, n_boot: int = N_BOOT
                     ) -> pd.DataFrame:
    """Per RIS system (trained with ``trained_phase_bits``) and tested b > 0: its rate at b minus its rate with
    continuous phases (b = 0), paired per seed and episode (same policy, same fading); and for a system trained at
    b > 0 (``td3-b1``), its rate at that b minus the continuous-trained system's (same base algorithm and N) at the
    same b (different training runs: seeds resampled independently).  ``diff`` with its two-stage 95 % CI."""
    df = at_duration(beyond_phase_bits, duration_s)
    systems = {k: g for k, g in df.groupby(["algo", "n_elements", "trained_phase_bits"], sort=True)}
    rows = []
    for (algo, n, tb), g in systems.items():
        tested = sorted(int(b) for b in g["phase_bits"].unique())
        learned = is_learned(str(algo))
        base = {"system": system_label(algo, n), "algo": algo, "n_elements": n, "trained_phase_bits": tb,
                "duration_s": duration_s}
        if 0 in tested:
            episodes = common_episodes(g)
            counts = episode_counts(duration_s, episodes.size, n_boot)
            bits = [b for b in tested if b > 0]
            cube = outcome_cube(g, ["phase_bits"], [(0,), *[(b,) for b in bits]], episodes)
            for i, b in enumerate(bits, start=1):
                d, lo, hi = difference(episode_term(base["system"], cube[i] - cube[0], counts, learned), None,
                                        f"bits-{algo}-{n}-{tb}-{b}")
                rows.append({**base, "phase_bits": b, "reference": "same policy, continuous phases",
                             "seeds": cube.shape[1], "reference_seeds": cube.shape[1], "episodes": episodes.size,
                             "rate": float(cube[i].mean()), "reference_rate": float(cube[0].mean()), "diff": d,
                             "ci_lo": lo, "ci_hi": hi})
        ref_key = (str(algo).removesuffix(f"-b{tb}"), n, 0)
        if tb > 0 and tb in tested and ref_key in systems and tb in set(systems[ref_key]["phase_bits"]):
            mine, other = g[g["phase_bits"] == tb], systems[ref_key][systems[ref_key]["phase_bits"] == tb]
            episodes = common_episodes(mine, other)
            counts = episode_counts(duration_s, episodes.size, n_boot)
            a, b = (outcome_cube(x, [], [()], episodes)[0] for x in (mine, other))
            ref_label = system_label(*ref_key[:2])
            d, lo, hi = difference(episode_term(base["system"], a, counts, learned),
                                    episode_term(ref_label, b, counts, is_learned(ref_key[0])), f"bits-{algo}-{n}-vs-cont")
            rows.append({**base, "phase_bits": tb, "reference": f"{ref_label} trained with continuous phases",
                         "seeds": a.shape[0], "reference_seeds": b.shape[0], "episodes": episodes.size,
                         "rate": float(a.mean()), "reference_rate": float(b.mean()), "diff": d, "ci_lo": lo,
                         "ci_hi": hi})
    return pd.DataFrame(rows, columns=list(FINDINGS_PHASE_BITS.columns))


# =====================================================================================================================
# 3. A moving jammer
# =====================================================================================================================


def jammer_motion_effects(beyond_jammer_motion: pd.DataFrame, duration_s: float = 30.0, n_boot: int = N_BOOT
                          ) -> pd.DataFrame:
    """Per system and moving-jammer setting: the change (moving - static) of the mean rate and of the finishing
    distance, paired per seed and episode (same policy, same fading), with its two-stage 95 % CI.  The static jammer
    ignores the motion parameters: its first parameter set is the reference."""
    df = at_duration(beyond_jammer_motion, duration_s)
    rows = []
    for (algo, n), g in df.groupby(["algo", "n_elements"], sort=True):
        settings = list(g[_MOTION].drop_duplicates().sort_values(_MOTION).itertuples(index=False, name=None))
        static = [s for s in settings if s[0] == "static"]
        moving = [s for s in settings if s[0] != "static"]
        if not static or not moving:
            continue
        is_static = np.logical_and.reduce([g[c].to_numpy() == v for c, v in zip(_MOTION, static[0])])
        episodes = common_episodes(g[is_static | (g["jammer_motion"] != "static").to_numpy()])
        counts = episode_counts(duration_s, episodes.size, n_boot)
        learned = is_learned(str(algo))
        for metric in ("mean_rate", "final_distance"):
            cube = outcome_cube(g, _MOTION, [static[0], *moving], episodes, metric)
            for i, s in enumerate(moving, start=1):
                d, lo, hi = difference(episode_term(system_label(algo, n), cube[i] - cube[0], counts, learned), None,
                                        f"motion-{algo}-{n}-{s}-{metric}")
                rows.append({"system": system_label(algo, n), "algo": algo, "n_elements": n, **dict(zip(_MOTION, s)),
                             "metric": metric, "duration_s": duration_s, "seeds": cube.shape[1],
                             "episodes": episodes.size, "static": float(cube[0].mean()),
                             "moving": float(cube[i].mean()), "diff": d, "ci_lo": lo, "ci_hi": hi})
    return pd.DataFrame(rows, columns=list(FINDINGS_JAMMER_MOTION.columns))


# =====================================================================================================================
# 4. The RIS size
# =====================================================================================================================


def ris_size_gains(beyond_ris_size: pd.DataFrame, duration_s: float = 30.0, n_boot: int = N_BOOT) -> pd.DataFrame:
    """Per RIS shape (N = n_x n_y): the mean rate of every phase setting along its fixed flight (``quantity`` =
    "rate"; Baseline 2's replayed flight has its training seeds), and the gain of each of :data:`GAINS` over θ = 0
    on the same straight flight and episodes ("gain over straight"), with two-stage 95 % CIs."""
    df = at_duration(beyond_ris_size, duration_s)
    rows = []
    for (nx, ny), g in df.groupby(["n_x", "n_y"], sort=True):
        systems = {k: s for k, s in g.groupby(["algo", "flight"], sort=True)}
        for (algo, flight), s in systems.items():
            episodes = common_episodes(s)
            v = outcome_cube(s, [], [()], episodes)[0]
            d, lo, hi = difference(episode_term(str(algo), v, episode_counts(duration_s, episodes.size, n_boot),
                                          is_learned(str(algo))), None, f"size-{algo}-{flight}-{nx}x{ny}")
            rows.append({"algo": algo, "flight": flight, "n_elements": nx * ny, "n_x": nx, "n_y": ny,
                         "quantity": "rate", "duration_s": duration_s, "seeds": v.shape[0], "episodes": episodes.size,
                         "value": d, "ci_lo": lo, "ci_hi": hi, "excludes_zero": bool(lo > 0 or hi < 0)})
        for algo, ref in GAINS.items():
            a, b = systems.get((algo, "straight")), systems.get((ref, "straight"))
            if a is None or b is None:
                continue
            episodes = common_episodes(a, b)
            seeds = np.intersect1d(a["seed"].unique(), b["seed"].unique())
            va, vb = (outcome_cube(x[x["seed"].isin(seeds)], [], [()], episodes)[0] for x in (a, b))
            d, lo, hi = difference(episode_term(algo, va - vb, episode_counts(duration_s, episodes.size, n_boot),
                                          is_learned(algo)), None, f"gain-{algo}-{nx}x{ny}")
            rows.append({"algo": algo, "flight": "straight", "n_elements": nx * ny, "n_x": nx, "n_y": ny,
                         "quantity": f"gain over {ref}", "duration_s": duration_s, "seeds": seeds.size,
                         "episodes": episodes.size, "value": d, "ci_lo": lo, "ci_hi": hi,
                         "excludes_zero": bool(lo > 0 or hi < 0)})
    return pd.DataFrame(rows, columns=list(FINDINGS_RIS_SIZE.columns))


def smallest_gain_n(gains: pd.DataFrame) -> dict[str, int | None]:
    """Per phase setting of :data:`GAINS`: the smallest N whose gain CI (:func:`ris_size_gains`) excludes 0, None if
    no N of the grid does."""
    out: dict[str, int | None] = {}
    sub = gains[gains["quantity"].str.startswith("gain")]
    for algo, g in sub.groupby("algo", sort=True):
        hit = g[g["excludes_zero"]].sort_values("n_elements")
        out[str(algo)] = int(hit["n_elements"].iloc[0]) if len(hit) else None
    return out


# =====================================================================================================================
# All of them, and the Markdown
# =====================================================================================================================
#: findings table -> the beyond CSV it is made from
SOURCES = {"findings_csi": "beyond_csi", "findings_phase_bits": "beyond_phase_bits",
           "findings_jammer_motion": "beyond_jammer_motion", "findings_ris_size": "beyond_ris_size"}


def gathered_test_episodes(results: Path) -> pd.DataFrame:
    """The test_episodes table of a results directory (gathered from its runs, or its old top-level file)."""
    from risjam.storage.gather import gathered_table

    test = gathered_table(results, "test_episodes")
    if test is None:
        raise RisjamError(f"missing test_episodes CSV: {results / 'test_episodes.csv'}")
    return test


def compute(results: str | Path, n_boot: int = N_BOOT) -> dict[str, pd.DataFrame | None]:
    """Every findings table of a results directory, at the figures' T (30 s when tested, else the largest); None for
    an experiment whose ``beyond_*.csv`` is absent."""
    results = Path(results)
    out: dict[str, pd.DataFrame | None] = {}
    for name, source in SOURCES.items():
        path = results / f"{source}.csv"  # or .csv.gz
        if not has_table(path):
            out[name] = None
            continue
        df = read_table(path, BEYOND_TABLES[source])
        t = pick_duration(df)
        if name == "findings_csi":
            out[name] = csi_crossovers(df, gathered_test_episodes(results), t, n_boot)
        else:
            fn = {"findings_phase_bits": phase_bit_losses, "findings_jammer_motion": jammer_motion_effects,
                  "findings_ris_size": ris_size_gains}[name]
            out[name] = fn(df, t, n_boot)
    return out


def _crossing_text(v: float, grid_lo: float, grid_hi: float, unit: str, point: bool = False) -> str:
    if v == -np.inf:
        return f"≤ {grid_lo:g} {unit}" if point else f"< {grid_lo:g} {unit}"
    if v == np.inf:
        return f"> {grid_hi:g} {unit}"
    return f"{number(v)} {unit}"


def _csi_markdown(df: pd.DataFrame) -> str:
    rows = []
    for r in df.itertuples(index=False):
        u = IMPAIRMENT_UNITS.get(r.impairment, "")
        ci = "unbounded (1 seed)" if r.single_seed else (
            f"[{_crossing_text(r.ci_lo, r.grid_lo, r.grid_hi, u)}, {_crossing_text(r.ci_hi, r.grid_lo, r.grid_hi, u)}]")
        rows.append([r.system, r.impairment, r.free_system, f"{r.seeds}/{r.free_seeds}", f"{r.best_rate:.3f}",
                     f"{r.free_rate:.3f}", _crossing_text(r.crossover, r.grid_lo, r.grid_hi, u, point=True), ci,
                     f"{r.frac_below_at_best:.2f}", f"{r.frac_no_crossover:.2f}"])
    return ("### What CSI is worth (Fig 12): where a CSI-free system overtakes Baseline 2\n\n"
            "Baseline 2 (Dinkelbach phases from CSI of every link) is flown with estimated CSI (NMSE ε², dB) or "
            "outdated CSI (k slots old); crossover: the level at which its mean-rate curve (linear between grid "
            "points) falls to a CSI-free system's mean rate at the nominal jammer (from the test episodes). 95 % CI: "
            "two-stage bootstrap (each learned system's seeds independently, then the test episodes with common "
            "indices), the crossover recomputed per replicate; an endpoint outside the grid is written as such "
            "(≤ the best CSI: Baseline 2 is already below there; > the worst: it never falls so far). The last two "
            "columns are the fractions of replicates below at the best CSI and with no crossover in the grid (with a "
            "single learned seed, over the episode stage alone: its CI is unbounded).\n\n"
            + table(["Baseline 2", "impairment", "CSI-free system", "seeds", "rate at best CSI", "CSI-free rate",
                     "crossover", "95 % CI", "P(below at best)", "P(no crossover)"], rows))


def _phase_bits_markdown(df: pd.DataFrame) -> str:
    rows = [[r.system + (f" (trained b={r.trained_phase_bits})" if r.trained_phase_bits else ""), r.phase_bits,
             r.reference, f"{r.seeds}/{r.reference_seeds}", f"{r.rate:.3f}", f"{r.reference_rate:.3f}",
             number(r.diff), interval(r.ci_lo, r.ci_hi)] for r in df.itertuples(index=False)]
    return ("### Discrete RIS phases (Fig 13): rate lost with b-bit phase shifters\n\n"
            "Each system tested with b-bit phases against the same policy with continuous phases: the difference is "
            "taken per seed and test episode (same policy, same fading), then resampled two-stage (seeds, then "
            "episodes). A system trained with b-bit phases is also compared at that b with the continuous-trained "
            "system (different training runs: each one's seeds resampled independently, episodes paired): a "
            "positive difference is loss recovered by training with the quantiser.\n\n"
            + table(["system", "b (test)", "compared with", "seeds", "rate", "reference rate", "difference",
                     "95 % CI"], rows))


def _motion_markdown(df: pd.DataFrame) -> str:
    def setting(r) -> str:
        if r.jammer_motion == "gauss_markov":
            return f"Gauss-Markov {r.jammer_speed_mps:g} m/s, α={r.jammer_memory:g}"
        if r.jammer_motion == "patrol":
            return f"patrol {r.jammer_speed_mps:g} m/s, R={r.jammer_patrol_radius_m:g} m"
        return str(r.jammer_motion)

    rows = [[r.system, setting(r), r.metric, r.seeds, f"{r.static:.3f}", f"{r.moving:.3f}", number(r.diff),
             interval(r.ci_lo, r.ci_hi)] for r in df.itertuples(index=False)]
    return ("### A moving jammer (Fig 14): change against the static jammer\n\n"
            "Moving minus static, per seed and test episode (same policy, same fading draws), then resampled "
            "two-stage (seeds, then episodes); mean_rate in bit/s/Hz, final_distance in m.\n\n"
            + table(["system", "jammer", "metric", "seeds", "static", "moving", "moving − static", "95 % CI"], rows))


def _ris_size_markdown(df: pd.DataFrame) -> str:
    rows = [[r.algo, r.flight, r.n_elements, r.quantity, r.seeds, number(r.value), interval(r.ci_lo, r.ci_hi)]
            for r in df.sort_values(["quantity", "algo", "flight", "n_elements"],
                                   ascending=[False, True, True, True]).itertuples(index=False)]
    first = smallest_gain_n(df)
    note = "; ".join(f"{a}: N = {n}" if n is not None else f"{a}: none in the grid" for a, n in first.items())
    return ("### The RIS size (Fig 15): rate along a fixed flight, and the gain of setting the phases\n\n"
            "Rates at each N along a fixed flight (the references' straight flight; Baseline 2's trained flight "
            "replayed open loop, so only its phases see the new N); gain: co-phased or Dinkelbach phases minus θ = 0 "
            "on the same straight flight and test episodes (paired); 95 % CI two-stage (seeds of a learned flight, "
            "then episodes; the references have no seed stage).\n\n"
            + table(["system", "flight", "N", "quantity", "seeds", "value", "95 % CI"], rows)
            + (f"\n\nSmallest N whose gain CI excludes 0: {note}." if note else ""))


_MARKDOWN = {"findings_csi": _csi_markdown, "findings_phase_bits": _phase_bits_markdown,
             "findings_jammer_motion": _motion_markdown, "findings_ris_size": _ris_size_markdown}


def tables_markdown(tables: dict[str, pd.DataFrame | None]) -> str:
    """The Markdown of :func:`compute`'s tables: one part per experiment, a one-line note for one not run."""
    parts = []
    for name, df in tables.items():
        if df is None:
            parts.append(f"Not run: {SOURCES[name]}.csv absent.")
        elif df.empty:
            parts.append(f"{SOURCES[name]}.csv: nothing to compare (no pair of systems or settings at one T).")
        else:
            parts.append(_MARKDOWN[name](df))
    return "\n\n".join(parts) + "\n"


def findings_markdown(results_dir: str | Path, n_boot: int = N_BOOT) -> str:
    """The "Beyond the paper" tables of a results directory as Markdown (see :func:`tables_markdown`)."""
    return tables_markdown(compute(results_dir, n_boot))


# =====================================================================================================================
# Where each system earns its rate: distance to the RIS (from the per-slot test table)
# =====================================================================================================================
def ris_proximity(steps: pd.DataFrame, q_ris: Sequence[float], nominal_only: bool = True) -> pd.DataFrame:
    """Per (algo, n_elements, seed, duration_s) of a ``test_steps`` table: the closest approach to q_R (m) and the
    share of the summed rate R_U^t earned in slots within 2 / 5 / 10 / 20 m of q_R (schema ``RIS_PROXIMITY``).

    The ``ris`` rows of :func:`risjam.stats.proximity.node_proximity_of` (which measures every node), in the columns
    of ``RIS_PROXIMITY``.  Why: the far-field RIS model and ideal hardware let a flight earn most of its rate next to
    the RIS (Baseline 3 planned with a 1 m stand-off, T = 30 s: 1.4 m from q_R), where neither holds.
    ``nominal_only``: only rows flown against the scenario's jammer.  Pure; rows sorted by the key.
    """
    out = node_proximity_of(steps, {"ris": q_ris}, nominal_only=nominal_only)
    return out[["algo", "n_elements", "seed", "duration_s", "episodes", "closest_m",
                *(f"share_{r}m" for r in PROXIMITY_RADII_M)]].reset_index(drop=True)
