"""The verdict rule (Welch's t on per-seed means) against independent computations, and its measured error rate.

The calibration test draws A/A nulls of the three kinds (two-sample, collapsed seeds, one-sample) with parameters
fitted to the committed test episodes (``results/calibration.csv``'s ``fit_*`` columns, rounded here) and asserts
the calibrated rule's false-positive rate is at most 6 % at 5 and 10 seeds, while the earlier two-stage bootstrap
rule exceeds 8 % at 5 seeds on the same draws: the test fails on the rule the project had.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps

from risjam.stats import calibration as cal
from risjam.stats.statistics import Term, decide, permutation_p, seeds_needed, welch_contrast

# fitted to the committed results (calibration.csv, T = 30 s), rounded
NULLS = {
    "two-sample": cal.Null("baseline2 N=20 mean_rate", "two-sample", 1.955, 0.521, 0.069, 0.057, 500),
    "collapsed": cal.Null("td3 N=20 final_distance", "collapsed", 9.86, 3.87, 0.056, 0.111, 500,
                          collapse_p=0.2, collapse_mean=283.0, collapse_sd=3.87),
    "one-sample": cal.Null("td3 N=20 mean_rate", "one-sample", 1.370, 0.243, 0.045, 0.020, 500),
}
WELCH_TRIALS, BOOT_TRIALS = 20_000, 1500


def _term(x, weight=1.0, learned=True, name="s"):
    x = np.asarray(x, float)
    return Term(name, weight, x, np.broadcast_to(x, (50, x.size)), learned)


@pytest.mark.parametrize("kind", list(NULLS))
@pytest.mark.parametrize("seeds", [5, 10])
def test_welch_false_positive_rate_at_most_6_percent(kind, seeds):
    """MC standard error at 5 %: sqrt(0.05 * 0.95 / 20000) = 0.15 %, so 6 % is 6 standard errors above nominal."""
    rng = np.random.default_rng([7, seeds, list(NULLS).index(kind)])
    fp = cal.false_positives(NULLS[kind], seeds, WELCH_TRIALS, rng, rules=("welch",))
    rate, se, n = fp["welch"]
    assert n == WELCH_TRIALS and se < 0.002
    assert rate <= 0.06, f"{kind}, {seeds} seeds: Welch false positives {rate:.3%} ± {se:.3%}"


@pytest.mark.parametrize("kind", list(NULLS))
def test_bootstrap_rule_exceeds_8_percent(kind):
    """The earlier rule on the same kind of draws: 11.8-17.3 % at 5 seeds (calibration.csv); MC SE at 12 % over
    1500 trials is 0.8 %, so > 8 % holds by 5 standard errors.  This is what makes the test above able to fail."""
    rng = np.random.default_rng([11, list(NULLS).index(kind)])
    rate, se, _ = cal.false_positives(NULLS[kind], 5, BOOT_TRIALS, rng, rules=("bootstrap",), n_boot=500)["bootstrap"]
    assert rate > 0.08, f"{kind}: bootstrap false positives {rate:.3%} ± {se:.3%}"


def test_welch_rejects_matches_scipy_ttest():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 1, (400, 5, 4)), rng.normal(0.4, 2, (400, 7, 4))
    ours = cal.welch_rejects(a, b)
    ref = sps.ttest_ind(a.mean(axis=2), b.mean(axis=2), axis=1, equal_var=False).pvalue < 0.05
    assert (ours == ref).all() and 0 < ours.mean() < 1
    one = cal.welch_rejects(a, None, const=0.3)
    ref1 = sps.ttest_1samp(a.mean(axis=2), 0.3, axis=1).pvalue < 0.05
    assert (one == ref1).all()


def test_welch_contrast_matches_scipy_and_the_closed_form():
    x, y = np.array([1.2, 0.7, 1.9, 1.4, 1.1]), np.array([0.2, 0.9, 0.4, 0.1, 0.6, 0.3])
    w = welch_contrast([_term(x), _term(y, -1.0)])
    r = sps.ttest_ind(x, y, equal_var=False)
    assert w["p_value"] == pytest.approx(r.pvalue, rel=1e-10)
    ci = r.confidence_interval(0.95)
    assert (w["t_lo"], w["t_hi"]) == pytest.approx((ci.low, ci.high), rel=1e-10)
    # a non-learned term is a constant: the one-sample t
    c = welch_contrast([_term(x), _term([0.8], -1.0, learned=False)])
    assert c["p_value"] == pytest.approx(sps.ttest_1samp(x, 0.8).pvalue, rel=1e-10)
    # a four-system contrast: Var = sum w^2 s^2 / n, Welch-Satterthwaite df, by hand
    z, u = np.array([3.0, 2.5, 2.9]), np.array([1.0, 1.4, 0.8, 1.1])
    terms = [_term(x), _term(y, -1.0), _term(z), _term(u, -1.0)]
    a = np.array([np.var(v, ddof=1) / v.size for v in (x, y, z, u)])
    df = a.sum() ** 2 / np.sum(a ** 2 / (np.array([5, 6, 3, 4]) - 1))
    g = welch_contrast(terms)
    d = x.mean() - y.mean() + z.mean() - u.mean()
    assert g["df"] == pytest.approx(df) and g["se"] == pytest.approx(np.sqrt(a.sum()))
    assert g["t_hi"] - d == pytest.approx(sps.t.ppf(0.975, df) * np.sqrt(a.sum()))
    # one learned seed: the spread is unknown, the CI unbounded
    assert welch_contrast([_term([1.0]), _term(y, -1.0)])["t_lo"] == -np.inf


def test_permutation_p_matches_scipy_permutation_test():
    x, y = np.array([1.2, 0.7, 1.9, 1.4, 1.1]), np.array([0.2, 0.9, 0.4, 0.1, 0.6])
    ref = sps.permutation_test((x, y), lambda a, b: np.mean(a) - np.mean(b), permutation_type="independent",
                               n_resamples=np.inf, alternative="two-sided").pvalue
    assert permutation_p([_term(x), _term(y, -1.0)]) == pytest.approx(ref)
    d = x - 1.0
    ref1 = sps.permutation_test((d,), np.mean, permutation_type="samples", n_resamples=np.inf,
                                alternative="two-sided").pvalue
    assert permutation_p([_term(x), _term([1.0], -1.0, learned=False)]) == pytest.approx(ref1)
    # complete separation of 5 vs 5: 2 / C(10, 5)
    assert permutation_p([_term(x + 10), _term(y, -1.0)]) == pytest.approx(2 / 252)
    assert np.isnan(permutation_p([_term(x), _term(y, -1.0), _term(x), _term(y, -1.0)]))


def test_seeds_needed_against_monte_carlo_power():
    """At the returned n the simulated power of Welch's test is >= 80 %, at n - 1 it is below (MC SE 0.4 %)."""
    rng = np.random.default_rng(5)
    x, y = rng.normal(0, 1.0, 5), rng.normal(0, 0.5, 5)
    terms = [_term(x), _term(y, -1.0)]
    effect = 1.0
    n = int(seeds_needed(terms, effect))
    sx, sy = np.std(x, ddof=1), np.std(y, ddof=1)

    def power(k):
        a = rng.normal(effect, sx, (10_000, k))
        b = rng.normal(0.0, sy, (10_000, k))
        return float((sps.ttest_ind(a, b, axis=1, equal_var=False).pvalue < 0.05).mean())

    assert power(n) >= 0.79 and power(n - 1) < 0.81
    assert np.isnan(seeds_needed(terms, 0.0)) and np.isnan(seeds_needed([_term([1.0])], 1.0))


def test_decide_rule_columns_and_fallbacks():
    x, y = np.array([1.2, 1.3, 1.25, 1.28, 1.22]), np.array([0.2, 0.3, 0.25, 0.28, 0.21])
    st = decide([_term(x)], [_term(y)], +1, "k")
    assert st["verdict"] == "Reproduced" and st["verdict_bootstrap"] == "Reproduced"
    assert st["ci_lo"] > 0 and st["p_value"] < 1e-6 and st["p_perm"] == pytest.approx(2 / 252)
    assert decide([_term(x)], [_term(y)], -1, "k")["verdict"] == "Contradicted"
    # one seed: unbounded, inconclusive by both rules
    one = decide([_term([1.2])], [_term(y)], +1, "k")
    assert one["verdict"] == "Inconclusive" and one["ci_lo"] == -np.inf
    # no learned side: the episode bootstrap's interval decides
    ref = decide([_term([1.2], learned=False)], [_term([0.2], learned=False)], +1, "k")
    assert (ref["ci_lo"], ref["ci_hi"]) == (ref["boot_lo"], ref["boot_hi"])


def test_fit_null_recovers_known_parameters():
    """Many seeds and episodes drawn from known parameters: the fit recovers them within their sampling error."""
    null = cal.Null("x", "two-sample", 2.0, 0.5, 0.2, 0.3, 400)
    rng = np.random.default_rng(9)
    a, _ = cal.draw(null, 300, 1, rng, episodes=400)
    fit = cal.fit_null(a[0], "x", "two-sample")
    assert fit.mean == pytest.approx(2.0, abs=0.1)
    assert fit.sd_seed == pytest.approx(0.5, rel=0.12)
    assert fit.sd_shared == pytest.approx(0.2, rel=0.15)
    assert fit.sd_noise == pytest.approx(0.3, rel=0.02)
    m = np.array([[10.0] * 3, [12.0] * 3, [9.0] * 3, [11.0] * 3, [280.0] * 3]) + np.array([0.0, 0.1, -0.1])
    col = cal.fit_null(m, "y", "collapsed")
    assert col.collapse_mean == pytest.approx(280.0) and col.mean == pytest.approx(10.5) and col.collapse_p == 0.2


def test_vectorised_welch_is_the_rule_that_decides():
    """The calibration's vectorised rule rejects exactly when ``decide`` (the claims' rule) gives a firm verdict."""
    rng = np.random.default_rng(13)
    a, b = cal.draw(NULLS["two-sample"], 5, 120, rng, episodes=4)
    a[::2] += 1.5 * NULLS["two-sample"].sd_seed  # every other trial a real difference: both outcomes are common
    vec = cal.welch_rejects(a, b)
    firm = np.array([decide([_term(a[t].mean(axis=1))], [_term(b[t].mean(axis=1))], +1, "k")["verdict"]
                     != "Inconclusive" for t in range(a.shape[0])])
    assert (vec == firm).all() and 10 < firm.sum() < len(firm) - 10
