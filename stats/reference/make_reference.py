#!/usr/bin/env python3
"""Reference values for the hilrig-stats unit tests.

This script is the source of every literal in stats/src/**/tests and stats/tests/*.rs that is
commented "scipy X.Y.Z / statsmodels A.B.C via stats/reference/make_reference.py". It is NOT
run by CI; rerun it by hand when a data set or a statistic changes and paste the printed lines.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install scipy numpy statsmodels
    /tmp/venv/bin/python stats/reference/make_reference.py

Produced with scipy 1.17.1, numpy 2.4.6, statsmodels 0.15.0 (Python 3).
"""

import numpy as np
import scipy
import scipy.stats as st
import statsmodels
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.proportion import proportion_confint

print(f"# scipy {scipy.__version__} / numpy {np.__version__} / statsmodels {statsmodels.__version__}")

# Data sets; the same literals are in stats/tests/reference.rs.
# PEAK_CLF / PEAK_PID: peak attitude error in degrees, unequal sizes, ties within and across groups.
PEAK_CLF = [3.1, 2.7, 4.0, 3.3, 2.9, 3.1, 5.2, 3.8, 2.5, 3.1, 4.4, 3.0]
PEAK_PID = [58.2, 61.0, 55.3, 49.9, 63.4, 57.7, 60.1, 52.8, 3.0]
# Overlapping integer-valued groups with many ties.
TIES_A = [1, 2, 2, 3, 3, 3, 4, 5, 6, 7]
TIES_B = [2, 3, 4, 4, 5, 6, 6, 7, 8, 9, 10, 10, 11]
# Small, no ties: the exact Mann-Whitney distribution applies.
SMALL_A = [1.2, 3.4, 0.5, 2.2, 4.1]
SMALL_B = [2.9, 5.5, 6.1, 3.8, 7.0, 4.6, 5.1]
# One small group against a larger one, no ties (exact, min(n1, n2) <= 8).
rng = np.random.default_rng(20240611)
LOPSIDED_A = [round(float(v), 4) for v in rng.normal(0.6, 1.0, 6)]
LOPSIDED_B = [round(float(v), 4) for v in rng.normal(0.0, 1.0, 30)]
assert len(set(LOPSIDED_A + LOPSIDED_B)) == 36
# Larger groups, rounded to two decimals so that ties occur (asymptotic path).
LARGE_A = [round(float(v), 2) for v in rng.normal(10.0, 2.0, 40)]
LARGE_B = [round(float(v), 2) for v in rng.normal(11.0, 3.0, 55)]
# One group with zero variance, the other not.
FLAT_A = [2.0, 2.0, 2.0, 2.0]
FLAT_B = [1.0, 2.0, 3.0, 4.0, 5.0]


def lit(x):
    return repr(float(x))


def vec(name, xs):
    print(f"const {name}: [f64; {len(xs)}] = [{', '.join(lit(v) for v in xs)}];")


print("\n// ---- data sets generated here ----")
vec("LOPSIDED_A", LOPSIDED_A)
vec("LOPSIDED_B", LOPSIDED_B)
vec("LARGE_A", LARGE_A)
vec("LARGE_B", LARGE_B)

print("\n// ---- descriptive: numpy mean / median / std(ddof=1), scipy trim_mean(x, 0.25) ----")
for name, xs in [("PEAK_CLF", PEAK_CLF), ("PEAK_PID", PEAK_PID), ("TIES_A", TIES_A),
                 ("TIES_B", TIES_B), ("SMALL_A", SMALL_A), ("LARGE_A", LARGE_A),
                 ("LARGE_B", LARGE_B)]:
    x = np.asarray(xs, dtype=float)
    print(f"{name}: mean {lit(np.mean(x))} median {lit(np.median(x))} "
          f"sd {lit(np.std(x, ddof=1))} iqm {lit(st.trim_mean(x, 0.25))}")

pairs = [("PEAK_CLF", PEAK_CLF, "PEAK_PID", PEAK_PID), ("TIES_A", TIES_A, "TIES_B", TIES_B),
         ("SMALL_A", SMALL_A, "SMALL_B", SMALL_B),
         ("LOPSIDED_A", LOPSIDED_A, "LOPSIDED_B", LOPSIDED_B),
         ("LARGE_A", LARGE_A, "LARGE_B", LARGE_B), ("FLAT_A", FLAT_A, "FLAT_B", FLAT_B)]

print("\n// ---- pairwise ----")
for an, a, bn, b in pairs:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    w = st.ttest_ind(a, b, equal_var=False)
    asym = st.mannwhitneyu(a, b, alternative="two-sided", method="asymptotic", use_continuity=True)
    ties = len(np.unique(np.concatenate([a, b]))) < len(a) + len(b)
    exact = None if ties else st.mannwhitneyu(a, b, alternative="two-sided", method="exact")
    auto = st.mannwhitneyu(a, b, alternative="two-sided", method="auto")
    na, nb = len(a), len(b)
    sp = np.sqrt(((na - 1) * np.var(a, ddof=1) + (nb - 1) * np.var(b, ddof=1)) / (na + nb - 2))
    d = (np.mean(a) - np.mean(b)) / sp
    # Cliff's delta from scipy's U of the first sample: delta = 2 U1 / (n1 n2) - 1.
    cliff = 2.0 * asym.statistic / (na * nb) - 1.0
    print(f"{an} vs {bn}: welch t {lit(w.statistic)} df {lit(w.df)} p {lit(w.pvalue)}")
    print(f"  mwu U1 {lit(asym.statistic)} p_asymptotic {lit(asym.pvalue)} "
          f"p_exact {lit(exact.pvalue) if exact else 'n/a (ties)'} p_auto {lit(auto.pvalue)}")
    print(f"  cohen_d {lit(d)} cliff {lit(cliff)}")

print("\n// ---- Kruskal-Wallis: scipy kruskal (tie-corrected H, chi-square p) ----")
for names in [("TIES_A", "TIES_B", "SMALL_A"), ("PEAK_CLF", "PEAK_PID"),
              ("SMALL_A", "SMALL_B", "FLAT_A"), ("LARGE_A", "LARGE_B", "LOPSIDED_A", "LOPSIDED_B")]:
    k = st.kruskal(*[globals()[n] for n in names])
    print(f"{' '.join(names)}: h {lit(k.statistic)} p {lit(k.pvalue)}")

print("\n// ---- Wilson interval: statsmodels proportion_confint(method='wilson'), alpha 0.05 ----")
for k, n in [(0, 10), (3, 10), (10, 10), (1, 200), (17, 50)]:
    lo, hi = proportion_confint(k, n, alpha=0.05, method="wilson")
    print(f"({k}, {n}, {lit(lo)}, {lit(hi)}),")
print(f"z_0.975 = {lit(st.norm.isf(0.025))}")

print("\n// ---- Holm: statsmodels multipletests(method='holm') ----")
for ps in [[0.01, 0.04, 0.03, 0.005, 0.2, 0.04], [0.5, 0.9, 0.001], [0.02]]:
    adj = multipletests(ps, method="holm")[1]
    print(f"{ps} -> [{', '.join(lit(v) for v in adj)}]")

print("\n// ---- bootstrap (percentile, 10000 resamples), scipy.stats.bootstrap ----")
# Monte Carlo references: our resampler uses a different RNG, so tests compare with a tolerance.
a = np.asarray(LARGE_A)
b = np.asarray(LARGE_B)
r = st.bootstrap((a,), np.mean, n_resamples=10000, method="percentile", confidence_level=0.95,
                 rng=np.random.default_rng(1))
print(f"mean LARGE_A: [{lit(r.confidence_interval.low)}, {lit(r.confidence_interval.high)}]")
r = st.bootstrap((a, b), lambda x, y, axis=-1: np.median(x, axis=axis) - np.median(y, axis=axis),
                 n_resamples=10000, method="percentile", confidence_level=0.95,
                 rng=np.random.default_rng(1))
print(f"median diff LARGE_A - LARGE_B: [{lit(r.confidence_interval.low)}, "
      f"{lit(r.confidence_interval.high)}]")
