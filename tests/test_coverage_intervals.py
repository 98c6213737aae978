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
  estimates' spread around the truth matches the reported standard errors;
* the same on windy runs. The wind force depends on the boat's velocity
  through the air-relative velocity, so a boat moving in wind feels the air's
  linear damping on top of the water's (∂X/∂u, ∂Y/∂v of the wind model, about
  0.016 and 0.05 kg/s at the calm-day scale 0.3); a fit from motion alone
  measures the sum (no fit can tell two forces linear in ν apart), and that
  sum, computed here from the simulator's wind model along each run, is the
  truth the intervals must hold. Against the water damping alone d22 reads
  high by the air's part (about 0.8 σ), which the last test pins.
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


def _air_damping(wind, scale, rec, h=1e-5):
    """Mean air damping −∂X/∂u, −∂Y/∂v of the wind model along the run's states (central differences)."""
    from fieldkit.sim.disturbances import _ARRAY, wind_force

    st = rec.table("state")
    psi, u, v = (st[c].to_numpy() for c in ("psi", "u", "v"))
    dxdu = (wind_force(wind, psi, u + h, v, _ARRAY)[0] - wind_force(wind, psi, u - h, v, _ARRAY)[0]) / (2 * h)
    dydv = (wind_force(wind, psi, u, v + h, _ARRAY)[1] - wind_force(wind, psi, u, v - h, _ARRAY)[1]) / (2 * h)
    return -scale * float(dxdu.mean()), -scale * float(dydv.mean())


@pytest.fixture(scope="module")
def windy_monte_carlo():
    """32 seeded 10-minute excitation runs with the wind; the truth is the water's damping plus the air's."""
    from fieldkit.io.writers.noise import add_odometry_noise
    from fieldkit.model.params import HYDRO_NAMES, VesselParams
    from fieldkit.sim.batch import simulate_excitation_batch
    from fieldkit.sim.scenarios import get_scenario
    from fieldkit.sysid import identify

    scenario = get_scenario("excitation", 0.3)
    assert scenario.wind is not None and scenario.wind.speed > 2.0
    seeds = list(range(100, 132))
    water = VesselParams().to_vector()[:6]
    truth, value, lo, hi, std = [], [], [], [], []
    for seed, rec in zip(seeds, simulate_excitation_batch(seeds, duration_s=600.0, scenario=scenario)):
        air_d11, air_d22 = _air_damping(scenario.wind, scenario.scale, rec)
        truth.append(water + np.array([0.0, 0.0, 0.0, air_d11, air_d22, 0.0]))
        df = identify(add_odometry_noise(rec, seed=seed + 5000)).to_pandas().loc[list(HYDRO_NAMES)]
        value.append(df["value"].to_numpy())
        lo.append(df["ci95_lo"].to_numpy())
        hi.append(df["ci95_hi"].to_numpy())
        std.append(df["std"].to_numpy())
    return water, np.array(truth), np.array(value), np.array(lo), np.array(hi), np.array(std)


def test_windy_intervals_cover_the_water_plus_air_damping_90_to_98_percent(windy_monte_carlo):
    _, truth, value, lo, hi, std = windy_monte_carlo
    inside = (lo <= truth) & (truth <= hi)
    coverage = 100.0 * inside.mean()
    z = (value - truth) / std
    rms = float(np.sqrt(np.mean(z**2)))
    print(f"windy: pooled 95 % interval coverage over {inside.size} intervals: {coverage:.1f} %; "
          f"RMS of (estimate - truth) / std: {rms:.3f}")
    assert 90.0 <= coverage <= 98.0
    assert inside.mean(axis=0).min() >= 0.75
    assert 0.8 <= rms <= 1.35
    # no parameter is biased against this truth: the mean z over 32 runs has a standard error of ~0.2
    assert np.all(np.abs(z.mean(axis=0)) < 0.45), z.mean(axis=0)


def test_windy_sway_damping_is_high_by_the_air_damping_of_the_wind_model(windy_monte_carlo):
    water, truth, value, _, _, std = windy_monte_carlo
    air_d22 = truth[:, 4] - water[4]
    assert np.all((air_d22 > 0.03) & (air_d22 < 0.08))  # ρ A_L c_y V ~ 0.05 kg/s at scale 0.3
    offset = value[:, 4] - water[4]
    se = offset.std(ddof=1) / math.sqrt(len(offset))
    print(f"windy d22 - water d22: {offset.mean():+.4f} ± {se:.4f} kg/s; air damping {air_d22.mean():.4f} kg/s; "
          f"bias against the water alone {np.mean(offset / std[:, 4]):+.2f} σ, against water + air "
          f"{np.mean((value[:, 4] - truth[:, 4]) / std[:, 4]):+.2f} σ")
    assert abs(offset.mean() - air_d22.mean()) < 3 * se  # the offset is the air's damping
    assert offset.mean() > 2 * se                         # and it is there: the water-only truth is not the target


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


def _naive_sandwich(jac, res, follows, weights, lags):
    """The documented estimator written out directly with M x M matrices (scipy's matrix square root)."""
    from scipy.linalg import sqrtm

    G, p, M = jac.shape
    A = jac * np.sqrt(weights)[:, None, :]
    r = res * np.sqrt(weights)
    H = sum(A[s] @ A[s].T for s in range(G))
    Hinv = np.linalg.inv(H)
    g = np.array([A[s] @ np.real(np.linalg.inv(sqrtm(np.eye(M) - A[s].T @ Hinv @ A[s]))) @ r[s] for s in range(G)])
    omega = sum(np.outer(g[s], g[s]) for s in range(G))
    for lag in range(1, lags + 1):
        for s in range(lag, G):
            if all(follows[s - lag + 1:s + 1]):
                omega += (1 - lag / (lags + 1)) * (np.outer(g[s], g[s - lag]) + np.outer(g[s - lag], g[s]))
    w = np.array([[(Hinv @ A[s] @ A[s].T @ Hinv)[j, j] for j in range(p)] for s in range(G)])
    nu = w.sum(axis=0) ** 2 / (w**2).sum(axis=0)
    return Hinv @ omega @ Hinv, H, np.clip(nu - 1, 1, G - 1)


@pytest.mark.parametrize("lags", [0, 1, 2])
def test_sandwich_matches_the_formula_written_out_on_a_three_parameter_problem(lags):
    rng = np.random.default_rng(lags)
    G, p, M = 6, 3, 5
    jac = rng.normal(size=(G, p, M)) * np.array([1.0, 3.0, 0.3])[None, :, None]
    res = rng.normal(size=(G, M))
    weights = rng.uniform(0.2, 1.0, (G, M))
    follows = np.array([0, 1, 1, 0, 1, 1])  # two runs of three segments (0/1 from a table, not bool)
    cov = sandwich_covariance(jac, res, follows, weights=weights, lags=lags, n_nuisance=4, n_obs=29)
    want_cov, want_h, want_dof = _naive_sandwich(jac, res, follows.astype(bool), weights, lags)
    np.testing.assert_allclose(cov.hessian, want_h, rtol=1e-12)
    np.testing.assert_allclose(cov.cov, want_cov, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(cov.dof, want_dof, rtol=1e-12)
    np.testing.assert_allclose(cov.t95, [_t975(d) for d in want_dof], rtol=1e-9)
    r = res * np.sqrt(weights)
    np.testing.assert_allclose(cov.cov_iid, np.sum(r**2) / (29 - 3 - 4) * np.linalg.inv(want_h), rtol=1e-9)
    np.testing.assert_allclose(cov.std, np.sqrt(np.diag(want_cov)), rtol=1e-9)
    np.testing.assert_allclose(cov.corr, want_cov / np.outer(cov.std, cov.std), rtol=1e-9)


def test_sandwich_defaults_are_least_squares_lag_one_no_nuisance():
    g = _scores()
    cov = sandwich_covariance(A, R, np.array([False, True, True]))
    assert cov.cov[0, 0] == pytest.approx((np.sum(g**2) + g[0] * g[1] + g[1] * g[2]) / 49.0, rel=1e-12)
    assert cov.cov_iid[0, 0] == pytest.approx(91.3 / 5 / 7, rel=1e-12)
    # with N − K = 1 the textbook variance divides by exactly 1 (not clipped higher)
    assert sandwich_covariance(A, R, np.array([False, True, True]), n_obs=2).cov_iid[0, 0] == pytest.approx(
        91.3 / 1 / 7, rel=1e-12)


def test_identifiability_warnings_by_hand():
    from fieldkit.sysid.covariance import Covariance, identifiability_warnings

    names = ("m11", "d11", "m33")
    values = np.array([12.0, 6.0, 1.5])

    def cov_of(std, hessian, corr=None):
        c = np.diag(np.square(std)) if corr is None else corr * np.outer(std, std)
        return Covariance(cov=c, cov_iid=c, hessian=hessian, dof=np.full(3, 10.0), t95=np.full(3, 2.228))

    good = cov_of(np.array([0.12, 0.06, 0.015]), np.diag([1.0, 2.0, 3.0]))  # 1 % relative errors
    assert identifiability_warnings(names, values, good) == ([], set())
    # m33 known to ±20 % (limit 10 %): exactly one warning naming it with its percentage
    poor = cov_of(np.array([0.12, 0.06, 0.3]), np.diag([1.0, 2.0, 3.0]))
    warnings, weak = identifiability_warnings(names, values, poor)
    assert weak == {"m33"} and len(warnings) == 1
    assert warnings[0].startswith("poorly identifiable from this run: m33 (±20 %); excite")
    # a limit of 25 % accepts it
    assert identifiability_warnings(names, values, poor, rel_std_limit=0.25) == ([], set())
    # an ill-conditioned Gauss-Newton matrix: m11 and d11 move together (eigenvalue 1e-10 of the scaled matrix)
    H = np.array([[1.0, 1.0 - 1e-10, 0.0], [1.0 - 1e-10, 1.0, 0.0], [0.0, 0.0, 1.0]])
    warnings, weak = identifiability_warnings(names, values, cov_of(np.array([0.12, 0.06, 0.015]), H))
    assert weak == {"m11", "d11"}
    assert warnings[0].startswith("ill-conditioned problem (condition number 2e+10): the run does not excite "
                                  "d11, m11 independently")
    # strongly correlated pair (+0.995 > 0.99): a warning naming both with the signed correlation
    corr = np.array([[1.0, 0.995, 0.0], [0.995, 1.0, 0.0], [0.0, 0.0, 1.0]])
    warnings, weak = identifiability_warnings(names, values, cov_of(np.array([0.12, 0.06, 0.015]),
                                                                    np.diag([1.0, 2.0, 3.0]), corr))
    assert weak == set() and warnings == ["m11 and d11 are strongly correlated (+0.995): the data determine a "
                                          "combination of them better than each one"]
    assert identifiability_warnings(names, values, cov_of(np.array([0.12, 0.06, 0.015]), np.diag([1.0, 2.0, 3.0]),
                                                          corr), corr_limit=0.999) == ([], set())
    # the matrix is scaled to a unit diagonal first (units do not matter): a diagonal H is never ill-conditioned
    H_units = np.diag([1e6, 1.0, 1e-10])
    assert identifiability_warnings(names, values, cov_of(np.array([0.12, 0.06, 0.015]), H_units)) == ([], set())
    # eigenvalues 1.9999, 1, 1e-4 -> condition number 2e4: fine under the limit 1e8, flagged under 1e3
    H2 = np.array([[1.0, 0.9999, 0.0], [0.9999, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert identifiability_warnings(names, values, cov_of(np.array([0.12, 0.06, 0.015]), H2)) == ([], set())
    assert identifiability_warnings(names, values, cov_of(np.array([0.12, 0.06, 0.015]), H2),
                                    cond_limit=1e3)[1] == {"m11", "d11"}


def test_identifiability_warning_text_for_small_values_and_several_parameters():
    from fieldkit.sysid.covariance import Covariance, identifiability_warnings

    names, values = ("m11", "d33", "b_d"), np.array([12.0, 0.5, 0.9])
    std = np.array([0.12, 0.1, 0.81])  # 1 %, 20 % (of a value below 1) and 90 %
    cov = Covariance(cov=np.diag(std**2), cov_iid=np.diag(std**2), hessian=np.eye(3), dof=np.full(3, 10.0),
                     t95=np.full(3, 2.228))
    warnings, weak = identifiability_warnings(names, values, cov)
    assert weak == {"d33", "b_d"}
    assert warnings == ["poorly identifiable from this run: d33 (±20 %), b_d (±90 %); excite the corresponding "
                        "motion more (longer holds, stronger thrust in that axis) before trusting these values"]


def test_identifiability_several_weak_directions_are_all_named():
    from fieldkit.sysid.covariance import Covariance, identifiability_warnings

    # four parameters that the data only know as their sum: H = (1 − a) I + a·J with a = 1 − 1e-9 has the
    # eigenvalue 1 + 3a ≈ 4 once and 1 − a = 1e-9 three times: three weak directions, every parameter in one
    names, values = ("m11", "m22", "d11", "d22"), np.array([12.0, 24.0, 6.0, 8.0])
    a = 1.0 - 1e-9
    H = (1 - a) * np.eye(4) + a * np.ones((4, 4))
    std = 0.01 * values
    cov = Covariance(cov=np.diag(std**2), cov_iid=np.diag(std**2), hessian=H, dof=np.full(4, 10.0),
                     t95=np.full(4, 2.228))
    warnings, weak = identifiability_warnings(names, values, cov)
    assert weak == set(names)
    assert warnings == ["ill-conditioned problem (condition number 4e+09): the run does not excite d11, d22, m11, "
                        "m22 independently; they are not identifiable from this recording"]
