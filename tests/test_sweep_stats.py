"""The sweep summary's statistics are scipy.stats' (binomtest, spearmanr, the t quantile), without importing it.

scipy.stats takes about a second to import here, a tenth of the in-process paper sweep; the summary and
the replay's calibration take the same figures from scipy.special. These tests hold them to scipy.stats.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import binomtest, rankdata, spearmanr
from scipy.stats import t as student_t

from fieldkit.study.sweep_summary import _ranks, sign_test_p, spearman, spread, summarize


def test_sign_test_is_the_exact_binomial_test():
    for n in range(1, 161):
        for better in range(n + 1):
            assert sign_test_p(better, n - better) == pytest.approx(binomtest(better, n, 0.5).pvalue, rel=1e-10,
                                                                  abs=1e-300), (better, n)
    assert sign_test_p(0, 0) is None
    assert sign_test_p(17, 3) == pytest.approx(0.002576, abs=1e-6)  # 17 of 20: the paper-sized example


def test_spearman_is_scipys_with_ties_and_extremes():
    rng = np.random.default_rng(11)
    for i in range(400):
        n = int(rng.integers(3, 50))
        x = rng.integers(0, 5, n).astype(float) if i % 2 else rng.normal(size=n)  # many ties, or none
        y = rng.normal(size=n) + (x if i % 3 == 0 else 0.0)
        if np.ptp(x) == 0:
            continue
        assert np.array_equal(_ranks(x), rankdata(x))
        rho, p = spearman(x, y)
        ref = spearmanr(x, y)
        assert rho == pytest.approx(ref.statistic, abs=1e-12) and p == pytest.approx(ref.pvalue, rel=1e-9)
    assert spearman([1, 2, 3, 4], [2, 4, 6, 9]) == (pytest.approx(1.0), 0.0)
    assert spearman([1, 2, 3], [3, 2, 1]) == (pytest.approx(-1.0), 0.0)
    rho, p = spearman([1, 2, 3], [5, 5, 5])  # one side constant: no correlation to speak of
    assert np.isnan(rho) and np.isnan(p)


def test_spread_interval_is_the_t_interval():
    x = np.array([1.0, 2.5, 2.0, 4.0, 3.5])
    half = student_t.ppf(0.975, 4) * x.std(ddof=1) / np.sqrt(5)
    assert spread(x)["ci95"] == pytest.approx([x.mean() - half, x.mean() + half], rel=1e-12)


def test_summary_does_not_import_scipy_stats():
    """A sweep's summary in a new process: the figures, and scipy.stats never imported."""
    code = (
        "import sys\n"
        "from fieldkit.study.sweep_summary import summarize\n"
        "rows = [dict(scale=s, seed=0, controller=c, mae_m=m, effort_n=e) for s, m1, m2 in "
        "((1.0, 0.5, 0.4), (1.5, 0.6, 0.45), (2.0, 0.8, 0.5), (2.5, 1.0, 0.55)) "
        "for c, m, e in (('mpc', m1, 10.0), ('mpc-cbf', m2, 10.5))]\n"
        "s = summarize(rows)\n"
        "print(s['sign_test_p'], s['trend']['spearman_rho'], 'scipy.stats' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0.125", "1.0", "False"]


def test_summary_figures_agree_with_scipy_stats():
    """The sweep summary's sign test and both Spearman tests, against scipy.stats on the same pairs."""
    rng = np.random.default_rng(5)
    rows = [dict(scale=float(s), seed=k, controller=c, mae_m=float(m), effort_n=10.0 + rng.random())
            for s in np.linspace(0.7, 2.5, 9) for k in range(3)
            for c, m in (("mpc", 0.5 + 0.1 * s + 0.02 * rng.random()), ("mpc-cbf", 0.45 + 0.05 * s + 0.05 * rng.random()))]
    s = summarize(rows)
    assert s["pairs"] == 27
    assert s["sign_test_p"] == pytest.approx(binomtest(s["better"], s["pairs"], 0.5).pvalue, rel=1e-10)
    base = {(r["scale"], r["seed"]): r["mae_m"] for r in rows if r["controller"] == "mpc"}
    pairs = [(r["scale"], 100 * (base[(r["scale"], r["seed"])] - r["mae_m"]) / base[(r["scale"], r["seed"])])
             for r in rows if r["controller"] == "mpc-cbf"]
    ref_all = spearmanr([a for a, _ in pairs], [b for _, b in pairs])
    scales = sorted({a for a, _ in pairs})
    ref = spearmanr(scales, [np.mean([b for a, b in pairs if a == sc]) for sc in scales])
    t = s["trend"]
    assert t["pairs_spearman_rho"] == pytest.approx(ref_all.statistic, abs=1e-12)
    assert t["pairs_spearman_p"] == pytest.approx(ref_all.pvalue, rel=1e-9)
    assert t["spearman_rho"] == pytest.approx(ref.statistic, abs=1e-12)
    assert t["spearman_p"] == pytest.approx(ref.pvalue, rel=1e-9)
