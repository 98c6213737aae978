"""Parameter intervals: the width formula by hand, and the calibration against a Monte Carlo spread.

Checking that the truth lies inside an interval cannot catch an interval that
is twice too wide. Two checks pin the width instead:

* :func:`sandwich_covariance` on a one-parameter problem small enough to
  work out by hand: the CR2 leverage correction, the Newey–West lag across
  neighbouring segments of one run (not across a break) and the
  Satterthwaite degrees of freedom of the t quantile (taken from
  ``scipy.stats``, not from fieldkit);
* a seeded batch of short identification runs (the simulator's truth known):
  the 95 % intervals cover the truth in 90–98 % of the cases, and the
  estimates' spread around the truth matches the reported standard errors.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fieldkit.sysid.covariance import sandwich_covariance


def _t975(dof: float) -> float:
    from scipy import stats

    return float(stats.t.ppf(0.975, dof))


# one parameter, three segments of two residuals each
A = np.array([[[1.0, 0.0]], [[0.0, 2.0]], [[1.0, 1.0]]])   # (G, p, M): ‖A_s‖² = 1, 4, 2; H = 7
R = np.array([[0.5, 9.0], [3.0, -1.0], [0.2, 0.1]])        # A_s·r_s = 0.5, −2, 0.3


def _scores() -> np.ndarray:
    # leverage λ_s = ‖A_s‖² / H = 1/7, 4/7, 2/7; for a rank-one projector (I − P_s)^(−1/2) inflates the residual
    # component along A_s by (1 − λ_s)^(−1/2), so g_s = (A_s·r_s) / √(1 − λ_s)
    return np.array([0.5 / math.sqrt(6 / 7), -2.0 / math.sqrt(3 / 7), 0.3 / math.sqrt(5 / 7)])


def test_sandwich_by_hand_one_run():
    g = _scores()
    cov = sandwich_covariance(A, R, np.array([False, True, True]), n_nuisance=0, lags=1)
    # Ω = Σ g² + (1 − 1/2)·Σ_{neighbours} 2 g_s g_{s−1};  cov = Ω / H²
    omega = np.sum(g**2) + g[0] * g[1] + g[1] * g[2]
    assert cov.cov[0, 0] == pytest.approx(omega / 49.0, rel=1e-12)
    assert cov.hessian[0, 0] == pytest.approx(7.0, rel=1e-14)
    # ν = (Σ ‖A_s‖²)² / Σ ‖A_s‖⁴ = 49 / 21; t with ν − 1 = 4/3 degrees of freedom (within [1, G − 1])
    assert cov.dof[0] == pytest.approx(49 / 21 - 1, rel=1e-12)
    assert cov.t95[0] == pytest.approx(_t975(49 / 21 - 1), rel=1e-9)
    # textbook s² H⁻¹ with s² = Σ r² / (N − p) = 91.3 / 5
    assert cov.cov_iid[0, 0] == pytest.approx(91.3 / 5 / 7, rel=1e-12)


def test_sandwich_by_hand_no_lag_across_a_break():
    g = _scores()
    # segment 3 starts a new run: only the pair (1, 2) is correlated
    cov = sandwich_covariance(A, R, np.array([False, True, False]), lags=1)
    assert cov.cov[0, 0] == pytest.approx((np.sum(g**2) + g[0] * g[1]) / 49.0, rel=1e-12)
    cov0 = sandwich_covariance(A, R, np.array([False, True, True]), lags=0)
    assert cov0.cov[0, 0] == pytest.approx(np.sum(g**2) / 49.0, rel=1e-12)


def test_sandwich_by_hand_two_lags_and_nuisances():
    g = _scores()
    cov = sandwich_covariance(A, R, np.array([False, True, True]), lags=2, n_nuisance=2, n_obs=6)
    # weights 1 − l/(L+1): 2/3 for lag 1, 1/3 for lag 2, each on both g_s g_{s−l} and its transpose
    omega = np.sum(g**2) + 2 * (2 / 3) * (g[0] * g[1] + g[1] * g[2]) + 2 * (1 / 3) * g[0] * g[2]
    assert cov.cov[0, 0] == pytest.approx(omega / 49.0, rel=1e-12)
    # N − K = 6 − (1 + 2)
    assert cov.cov_iid[0, 0] == pytest.approx(91.3 / 3 / 7, rel=1e-12)


def test_sandwich_dof_when_one_segment_carries_the_parameter():
    # ‖A_s‖² = 100, 1, 1: ν = 102² / 10002 ≈ 1.04 -> dof clipped at 1 (the widest t, 12.71)
    jac = np.array([[[10.0, 0.0]], [[1.0, 0.0]], [[0.0, 1.0]]])
    cov = sandwich_covariance(jac, R, np.array([False, True, True]))
    assert cov.dof[0] == 1.0 and cov.t95[0] == pytest.approx(12.7062, abs=1e-4)
    # equal information in every segment: ν = G = 3 -> dof 2
    jac = np.array([[[1.0, 0.0]], [[0.0, 1.0]], [[1.0, 0.0]]])
    cov = sandwich_covariance(jac, R, np.array([False, True, True]))
    assert cov.dof[0] == pytest.approx(2.0) and cov.t95[0] == pytest.approx(_t975(2.0), rel=1e-9)


@pytest.fixture(scope="module")
def monte_carlo():
    """32 seeded 10-minute excitation runs (no wind, so the simulator's parameters are the truth)."""
    from fieldkit.io.writers.noise import add_odometry_noise
    from fieldkit.model.params import HYDRO_NAMES, VesselParams
    from fieldkit.sim.batch import simulate_excitation_batch
    from fieldkit.sim.scenarios import get_scenario
    from fieldkit.sysid import identify

    scenario = dataclasses.replace(get_scenario("excitation", 0.3), wind=None)
    seeds = list(range(100, 132))
    truth = VesselParams().to_vector()[:6]
    value, lo, hi, std = [], [], [], []
    for seed, rec in zip(seeds, simulate_excitation_batch(seeds, duration_s=600.0, scenario=scenario)):
        df = identify(add_odometry_noise(rec, seed=seed + 5000)).to_pandas().loc[list(HYDRO_NAMES)]
        value.append(df["value"].to_numpy())
        lo.append(df["ci95_lo"].to_numpy())
        hi.append(df["ci95_hi"].to_numpy())
        std.append(df["std"].to_numpy())
    return truth, np.array(value), np.array(lo), np.array(hi), np.array(std)


def test_intervals_cover_the_truth_90_to_98_percent(monte_carlo):
    truth, value, lo, hi, _ = monte_carlo
    inside = (lo <= truth) & (truth <= hi)
    coverage = 100.0 * inside.mean()
    print(f"pooled 95 % interval coverage over {inside.size} intervals: {coverage:.1f} %")
    assert 90.0 <= coverage <= 98.0
    assert inside.mean(axis=0).min() >= 0.75  # no parameter far off on its own


def test_standard_errors_match_the_spread_of_the_estimates(monte_carlo):
    truth, value, _, _, std = monte_carlo
    # z = (estimate − truth) / reported std has unit spread when the width is right: an interval twice too
    # wide gives RMS 0.5, one without its corrections well above 1
    z = (value - truth) / std
    rms = float(np.sqrt(np.mean(z**2)))
    print(f"RMS of (estimate - truth) / std: {rms:.3f}")
    assert 0.8 <= rms <= 1.25
    # and the reported std is close to the empirical spread parameter by parameter
    ratio = np.std(value, axis=0, ddof=1) / np.sqrt(np.mean(std**2, axis=0))
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio
