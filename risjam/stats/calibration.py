"""The verdict rule's measured error rate: A/A nulls fitted to the committed test episodes, run through the rule.

A null is two systems with the same true mean (or one system against a constant equal to its mean), drawn like the
data: each seed's level from the between-seed spread, each test episode from a shared (paired) episode effect plus
episode noise, the same decomposition the data give (:func:`fit_null`)::

    x[s, e] = m_s + c_e + eps[s, e],   m_s ~ N(mu, sd_seed^2)  (or, collapsed with probability p, N(mu_c, sd_c^2)),
    c_e ~ N(0, sd_shared^2) shared by every seed and system (common random numbers), eps ~ N(0, sd_noise^2)

Three kinds (:data:`NULL_SPECS`), each fitted at T = 30 s: *two-sample* (A vs B, normal seeds), *collapsed* (A vs B,
20 % of seeds flying a collapsed flight: a mixture), *one-sample* (a learned system against a non-learning run, and a
slope against 0).  Episodes are simulated at :data:`SIM_EPISODES` per seed with the noise scaled so that the standard
error of a seed's mean equals the data's (the episode stage is ≤ 5 % of the seed spread, so this keeps the result and
saves 10x).  Two rules are run on the same draws: **welch** (the calibrated rule, :func:`statistics.welch_contrast`
and :func:`statistics.verdict`) and **bootstrap** (the earlier rule, the two-stage percentile bootstrap of
:func:`statistics.contrast_stats`, vectorised over trials here with the same scheme: seeds resampled per system,
then test episodes with one shared resampling).  A trial is a false positive when the 95 % interval excludes 0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import pandas as pd

from risjam.stats.statistics import CI_LEVEL, resample_counts, tail_probability

#: episodes per simulated seed (noise rescaled to the data's standard error of a seed mean)
SIM_EPISODES = 50
#: a seed is in the collapsed component when its score is more than this many MADs from the median over seeds
COLLAPSE_MADS = 10.0
#: the nulls of the committed table: (system, metric, kind); fitted at T = 30 s on the nominal jammer's test episodes
NULL_SPECS = (("baseline2 N=20", "mean_rate", "two-sample"), ("baseline1 N=0", "mean_rate", "two-sample"),
              ("td3 N=40", "final_distance", "two-sample"), ("td3 N=20", "final_distance", "collapsed"),
              ("td3 N=20", "mean_rate", "one-sample"))
KINDS = ("two-sample", "collapsed", "one-sample")
RULES = ("welch", "bootstrap")
CALIBRATION_SEED = 20261221


@dataclass(frozen=True)
class Null:
    """An A/A null's parameters (module docstring); the standard errors are per seed mean over ``episodes``."""

    name: str
    kind: str
    mean: float
    sd_seed: float
    sd_shared: float  # SD of the shared episode effect c_e
    sd_noise: float  # SD of the episode noise eps
    episodes: int  # test episodes per seed in the data
    collapse_p: float = 0.0
    collapse_mean: float = 0.0
    collapse_sd: float = 0.0

    @property
    def true_mean(self) -> float:
        return (1 - self.collapse_p) * self.mean + self.collapse_p * self.collapse_mean


def fit_null(values: np.ndarray, name: str, kind: str, collapse_p: float = 0.2) -> Null:
    """Fit a null to one system's outcomes ``values`` (S seeds, E paired test episodes).

    m_s = the seed means; c_e = the mean over seeds of x[s, e] - m_s; eps the rest.  ``collapsed``: seeds more than
    :data:`COLLAPSE_MADS` MADs from the median form the collapsed component (its mean and SD; the SD of the healthy
    seeds if there is one collapsed seed), drawn with probability ``collapse_p``; the others fit N(mean, sd_seed).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    x = np.asarray(values, float)
    m = x.mean(axis=1)
    r = x - m[:, None]
    c = r.mean(axis=0)
    eps = r - c[None, :]
    sd_shared, sd_noise = float(c.std(ddof=1)), float(eps.std(ddof=1))
    if kind != "collapsed":
        return Null(name, kind, float(m.mean()), float(m.std(ddof=1)), sd_shared, sd_noise, x.shape[1])
    med = np.median(m)
    mad = np.median(np.abs(m - med))
    out = np.abs(m - med) > COLLAPSE_MADS * max(mad, 1e-12)
    if not out.any() or out.all() or (~out).sum() < 2:
        raise ValueError(f"{name}: no collapsed component among the seeds {np.round(m, 3).tolist()}")
    healthy, coll = m[~out], m[out]
    sd_h = float(healthy.std(ddof=1))
    return Null(name, kind, float(healthy.mean()), sd_h, sd_shared, sd_noise, x.shape[1], collapse_p,
                float(coll.mean()), float(coll.std(ddof=1)) if coll.size > 1 else sd_h)


def _seed_levels(null: Null, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    levels = null.mean + null.sd_seed * rng.standard_normal(shape)
    if null.collapse_p > 0:
        hit = rng.random(shape) < null.collapse_p
        levels = np.where(hit, null.collapse_mean + null.collapse_sd * rng.standard_normal(shape), levels)
    return levels


def draw(null: Null, seeds: int, trials: int, rng: np.random.Generator, episodes: int = SIM_EPISODES
         ) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-episode outcomes (trials, seeds, episodes) of system A and, for a two-sample kind, of system B (None for
    one-sample: B is the constant :attr:`Null.true_mean`).  The episode effect c_e is shared by A and B."""
    scale = np.sqrt(episodes / null.episodes)  # the SE of a seed mean as in the data
    c = null.sd_shared * scale * rng.standard_normal((trials, 1, episodes))
    sides = []
    for _ in range(1 if null.kind == "one-sample" else 2):
        m = _seed_levels(null, (trials, seeds, 1), rng)
        sides.append(m + c + null.sd_noise * scale * rng.standard_normal((trials, seeds, episodes)))
    return sides[0], (sides[1] if len(sides) > 1 else None)


def welch_rejects(a: np.ndarray, b: np.ndarray | None, const: float = 0.0, level: float = CI_LEVEL) -> np.ndarray:
    """Per trial: does Welch's CI of mean_s(a) - mean_s(b) (or - ``const``) exclude 0?  a, b: (trials, seeds, E)."""
    from scipy import stats as sps

    ma = a.mean(axis=2)
    n = ma.shape[1]
    va = ma.var(axis=1, ddof=1) / n
    diff = ma.mean(axis=1) - (const if b is None else b.mean(axis=2).mean(axis=1))
    if b is None:
        var, df = va, np.full_like(va, n - 1.0)
    else:
        mb = b.mean(axis=2)
        vb = mb.var(axis=1, ddof=1) / mb.shape[1]
        var = va + vb
        df = var ** 2 / (va ** 2 / (n - 1) + vb ** 2 / (mb.shape[1] - 1))
    half = sps.t.ppf(1.0 - tail_probability(level), df) * np.sqrt(var)
    return (diff - half > 0) | (diff + half < 0)


def bootstrap_rejects(a: np.ndarray, b: np.ndarray | None, rng: np.random.Generator, const: float = 0.0,
                      n_boot: int = 1000, level: float = CI_LEVEL, chunk: int = 100) -> np.ndarray:
    """Per trial: does the two-stage percentile bootstrap CI (the earlier rule) exclude 0?

    As :func:`statistics.contrast_stats`: one episode resampling (counts) shared by every seed and system, then each
    system's seeds resampled with replacement, independently per system."""
    trials, seeds, episodes = a.shape
    counts = resample_counts(rng, episodes, n_boot)
    q = tail_probability(level)
    out = np.zeros(trials, bool)
    for lo in range(0, trials, chunk):
        sl = slice(lo, lo + chunk)
        boot = np.zeros((a[sl].shape[0], n_boot))
        for side, w in ((a, 1.0), (b, -1.0)):
            if side is None:
                continue
            reps = np.einsum("be,tse->tbs", counts, side[sl]) / episodes  # (t, n_boot, seeds)
            pick = rng.integers(0, seeds, size=reps.shape)
            boot += w * np.take_along_axis(reps, pick, axis=2).mean(axis=2)
        boot -= const if b is None else 0.0
        ci_lo, ci_hi = np.quantile(boot, [q, 1 - q], axis=1)
        out[sl] = (ci_lo > 0) | (ci_hi < 0)
    return out


def false_positives(null: Null, seeds: int, trials: int, rng: np.random.Generator, rules=RULES,
                    boot_trials: int | None = None, n_boot: int = 1000) -> dict[str, tuple[float, float, int]]:
    """rule -> (false-positive rate, its Monte-Carlo standard error, trials) at ``seeds`` seeds per system."""
    a, b = draw(null, seeds, trials, rng)
    const = null.true_mean if b is None else 0.0
    out = {}
    for rule in rules:
        if rule == "welch":
            rej = welch_rejects(a, b, const)
        else:
            k = boot_trials or trials
            rej = bootstrap_rejects(a[:k], None if b is None else b[:k], rng, const, n_boot)
        p = float(rej.mean())
        out[rule] = (p, float(np.sqrt(max(p * (1 - p), 1e-12) / rej.size)), int(rej.size))
    return out


def fitted_nulls(nominal: pd.DataFrame, duration_s: float = 30.0) -> list[Null]:
    """The nulls of :data:`NULL_SPECS` fitted to a nominal test-episode table: those whose system has 3 or more
    seeds (and, for a collapsed null, a collapsed seed)."""
    from risjam.stats.statistics import at_duration, system_label

    at = at_duration(nominal, duration_s)
    out = []
    for system, metric, kind in NULL_SPECS:
        g = at[[system_label(a, n) == system for a, n in zip(at.algo, at.n_elements)]]
        if g.seed.nunique() < 3:
            continue
        wide = g.pivot_table(index="seed", columns="episode", values=metric).dropna(axis=1)
        try:
            out.append(fit_null(wide.to_numpy(float), f"{system} {metric}", kind))
        except ValueError:  # a "collapsed" null on seeds without a collapsed one: not this kind of data
            continue
    return out


def calibration_table(nominal: pd.DataFrame, seeds: tuple[int, ...] = (5, 10), trials: int = 20_000,
                      boot_trials: int = 2000, n_boot: int = 1000, seed: int = CALIBRATION_SEED) -> pd.DataFrame:
    """``calibration.csv`` (schema ``CALIBRATION``): each fitted null x seeds x rule, its false-positive rate."""
    rows = []
    for k, null in enumerate(fitted_nulls(nominal)):
        for s in seeds:
            rng = np.random.default_rng([seed, k, s])
            fp = false_positives(null, s, trials, rng, boot_trials=boot_trials, n_boot=n_boot)
            for rule, (rate, se, n) in fp.items():
                rows.append({"null": null.name, "kind": null.kind, "seeds": s, "rule": rule, "trials": n,
                             "false_positive_rate": rate, "mc_se": se, **{f"fit_{k2}": v for k2, v in asdict(null).items()
                                                                       if k2 not in ("name", "kind")}})
    from risjam.storage.schema import CALIBRATION

    return pd.DataFrame(rows, columns=list(CALIBRATION.columns))


def scaled(null: Null, **kw) -> Null:
    """``null`` with some parameters replaced (for tests and what-ifs)."""
    return replace(null, **kw)
