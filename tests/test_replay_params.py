"""The parameter file carries the thrust gains and the full covariance an ensemble replay draws from."""

import math
import tomllib

import numpy as np
import pytest

from fieldkit.errors import ConfigError
from fieldkit.model.paramfile import ParameterFile, load_parameter_file
from fieldkit.model.params import VesselParams
from fieldkit.replay.ensemble import band, draw_parameter_sets
from fieldkit.sysid.result import FitResult, ParamEstimate

NAMES = ("m11", "d11", "g2")


def _fit() -> FitResult:
    cov = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.002], [0.0, 0.002, 0.0004]])
    values = (12.5, 6.2, 1.1)
    est = [ParamEstimate(n, v, math.sqrt(cov[i, i]), (v - 0.1, v + 0.1), v, 0.5 * math.sqrt(cov[i, i]))
           for i, (n, v) in enumerate(zip(NAMES, values))]
    return FitResult(params=VesselParams(m11=12.5, d11=6.2), estimates=est, cov=cov, corr=np.eye(3),
                     thrust_gains=(1.0, 1.1, 0.9, 1.0), warnings=('a "quoted"\nwarning',), info={"segments": 7})


def test_identified_file_round_trips_gains_and_covariance(tmp_path):
    fit = _fit()
    path = fit.save(tmp_path / "params.toml", source="unit test")
    text = path.read_text()
    assert text.startswith("# parameter file written by fieldkit\n# identified by fieldkit sysid from unit test\n")
    data = tomllib.loads(text)
    assert data["sysid"]["covariance"]["names"] == list(NAMES)
    assert data["sysid"]["warnings"] == ['a "quoted" warning'] and data["sysid"]["segments"] == 7
    loaded = load_parameter_file(path)
    assert loaded.params == fit.params == VesselParams.load(path)
    assert loaded.thrust_gains == (1.0, 1.1, 0.9, 1.0)
    assert loaded.cov_names == NAMES
    np.testing.assert_array_equal(loaded.cov, fit.cov)
    with pytest.raises(ValueError):
        loaded.cov[0, 0] = 1.0


def test_hand_written_file_has_unit_gains_and_no_covariance(tmp_path):
    path = tmp_path / "boat.toml"
    path.write_text("[vessel]\nm11 = 13.0\n")
    loaded = load_parameter_file(path)
    assert loaded.params.m11 == 13.0 and loaded.thrust_gains == (1.0,) * 4 and loaded.cov is None
    with pytest.raises(ConfigError, match="no covariance"):
        draw_parameter_sets(loaded, 3)


@pytest.mark.parametrize("sysid,message", [
    ("thrust_gains = [1.0, -1.0, 1.0, 1.0]", "thrust_gains must be four positive numbers"),
    ("[sysid.covariance]\nnames = ['m11', 'd11']\nmatrix = [[1.0, 0.5], [0.4, 1.0]]", "not symmetric"),
    ("[sysid.covariance]\nnames = ['m11', 'd11']\nmatrix = [[1.0, 2.0], [2.0, 1.0]]", "positive semi-definite"),
    ("[sysid.covariance]\nnames = ['m11', 'zz']\nmatrix = [[1.0, 0.0], [0.0, 1.0]]", "unknown parameter(s) zz"),
    ("[sysid.covariance]\nnames = ['m11']\nmatrix = [[1.0, 0.0]]", "1 x 1"),
])
def test_bad_sysid_tables(tmp_path, sysid, message):
    path = tmp_path / "bad.toml"
    body = sysid if sysid.startswith("[") else f"[sysid]\n{sysid}"
    path.write_text(f"[vessel]\nm11 = 12.0\n{body}\n")
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_parameter_file(path)


def test_draws_follow_the_covariance_and_stay_physical():
    fit = _fit()
    pfile = ParameterFile(fit.params, fit.thrust_gains, NAMES, fit.cov)
    members = draw_parameter_sets(pfile, 4000, seed=2)
    drawn = np.array([[m.drawn[n] for n in NAMES] for m in members])
    np.testing.assert_allclose(drawn.mean(axis=0), [12.5, 6.2, 1.1], atol=0.02)
    np.testing.assert_allclose(np.cov(drawn.T), fit.cov, atol=0.006)
    assert all(m.params.m11 == m.drawn["m11"] and m.thrust_gains[1] == m.drawn["g2"] for m in members[:5])
    assert all(m.thrust_gains[2] == 0.9 for m in members[:5])  # g3 not drawn: the file's value
    same = draw_parameter_sets(pfile, 3, seed=2)
    assert [m.drawn for m in same] == [m.drawn for m in members[:3]]
    zero = draw_parameter_sets(ParameterFile(fit.params, cov_names=NAMES, cov=np.zeros((3, 3))), 3)
    assert all(m.params == fit.params for m in zero)
    with pytest.raises(ConfigError, match="at least 1"):
        draw_parameter_sets(pfile, 0)


def test_band_is_the_median_and_the_central_95_percent():
    b = band(np.arange(1001.0))  # 0..1000: percentiles are exact
    assert b["median"] == 500.0 and b["band95"] == [25.0, 975.0]


def test_a_single_draw_the_default_seed_and_the_file_gains_of_f1():
    fit = _fit()
    pfile = ParameterFile(fit.params, (1.3, 1.1, 0.9, 1.0), NAMES, fit.cov)
    one = draw_parameter_sets(pfile, 1)
    assert len(one) == 1 and one[0].drawn == draw_parameter_sets(pfile, 2, seed=0)[0].drawn  # seed 0 by default
    assert one[0].thrust_gains[0] == 1.3 and one[0].thrust_gains[3] == 1.0  # f1 and f4 are never drawn


def test_every_member_is_physical_even_when_many_draws_are_not():
    # m11 = 0.5 ± 0.5: about one draw in six is not a mass and is drawn again, never kept or ending the loop
    pfile = ParameterFile(VesselParams(m11=0.5), cov_names=("m11",), cov=np.array([[0.25]]))
    members = draw_parameter_sets(pfile, 200, seed=3)
    assert len(members) == 200 and all(m.params.m11 > 0 for m in members)
    assert min(m.params.m11 for m in members) < 0.1  # the lower tail is there, cut at zero


def test_a_singular_covariance_draws_along_its_one_direction():
    # m11 and d11 perfectly correlated: eigenvalues 0.5 and 0 (numerically a little below zero)
    cov = np.array([[0.25, 0.25], [0.25, 0.25]]) * (1 + 1e-16)
    members = draw_parameter_sets(ParameterFile(VesselParams(m11=12.0, d11=6.0), cov_names=("m11", "d11"), cov=cov),
                                  50, seed=1)
    d = np.array([[m.drawn["m11"] - 12.0, m.drawn["d11"] - 6.0] for m in members])
    assert np.all(np.isfinite(d)) and np.allclose(d[:, 0], d[:, 1], atol=1e-7)


@pytest.mark.parametrize(("cov_names", "cov", "path", "message"), [
    ((), None, None, "the parameter file has no covariance ([sysid.covariance]); write one with fieldkit identify "
                     "(or replay without an ensemble)"),
    (("m11",), None, "boat.toml", "the parameter file boat.toml has no covariance"),
    ((), np.eye(1), "boat.toml", "the parameter file boat.toml has no covariance"),
])
def test_an_ensemble_without_a_covariance_says_which_file(cov_names, cov, path, message):
    with pytest.raises(ConfigError) as err:
        draw_parameter_sets(ParameterFile(VesselParams(), cov_names=cov_names, cov=cov, path=path), 3)
    assert message in str(err.value)


def test_the_band_of_nothing_finite_is_nan():
    for values in ([], [math.nan, math.inf]):
        b = band(values)
        assert set(b) == {"median", "band95"} and math.isnan(b["median"]) and all(math.isnan(x) for x in b["band95"])
    assert band([3.0, math.nan, 1.0, 2.0])["median"] == 2.0
