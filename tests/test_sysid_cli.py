"""``fieldkit identify`` end to end on an aligned table, and the parameters it writes feeding ``simulate``."""

import json
import subprocess
import sys

import pytest

from fieldkit.control.excitation import ExcitationController
from fieldkit.model.params import HYDRO_NAMES, VesselParams
from fieldkit.sim import get_scenario, simulate


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fieldkit", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def aligned(tmp_path_factory):
    truth = VesselParams(m11=14.0, d22=7.0)
    rec = simulate(ExcitationController(240.0, seed=8, params=truth), get_scenario("calm"), duration_s=240.0,
                   seed=8, params=truth)
    path = tmp_path_factory.mktemp("import") / "aligned.parquet"
    rec.to_pandas()[["x", "y", "psi", "u", "v", "r", "f1", "f2", "f3", "f4"]].to_parquet(path)
    return path, truth


def test_identify_json_and_params_file_feed_simulate(aligned, tmp_path):
    path, truth = aligned
    out = tmp_path / "params.toml"
    res = run_cli("identify", str(path.parent), "--out", str(out), "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert set(data) >= {"params", "validation", "warnings"}
    for name in HYDRO_NAMES:
        entry = data["params"][name]
        # the interval is value ± t·std with a two-sided 95 % Student-t quantile: t ≥ 1.96 (ν → ∞), ≤ 12.71 (ν = 1)
        lo, hi = entry["ci95"]
        assert hi - entry["value"] == pytest.approx(entry["value"] - lo, rel=1e-9, abs=1e-15)
        assert 1.9599 * entry["std"] <= (hi - lo) / 2 <= 12.7062 * entry["std"] + 1e-15
        assert entry["value"] == pytest.approx(getattr(truth, name), rel=1e-3)
    assert set(data["validation"]["nrmse"]) == {"u", "v", "r"}
    assert data["validation"]["sim_mae_m"] < data["validation"]["baseline_sim_mae_m"]
    assert VesselParams.load(out).m11 == pytest.approx(14.0, rel=1e-3)
    sim = run_cli("simulate", "--scenario", "calm", "--duration", "3", "--params", str(out), "--json")
    assert sim.returncode == 0, sim.stderr


def test_identify_text_output(aligned, tmp_path):
    path, _ = aligned
    res = run_cli("identify", str(path), "--out", str(tmp_path / "p.toml"), "--segment-s", "15")
    assert res.returncode == 0, res.stderr
    assert "95 % CI" in res.stdout and "validation" in res.stdout and "wrote" in res.stdout


def test_identify_bad_input_is_one_line(tmp_path):
    res = run_cli("identify", str(tmp_path / "missing.bag"), "--out", str(tmp_path / "p.toml"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [f"fieldkit: error: recording not found: {tmp_path / 'missing.bag'}"]
    res = run_cli("identify", str(tmp_path / "x.bag"), "--out", str(tmp_path / "nodir" / "p.toml"))
    assert res.returncode == 2 and "does not exist" in res.stderr



def test_identify_reads_a_bag_with_role_flags(tmp_path):
    """`identify` reads a bag with the thrust role given by `--thrust`; a topic the bag lacks is one line."""
    from fieldkit.io import write_recording
    from fieldkit.io.layout import THRUST_TOPIC

    truth = VesselParams(m22=20.0)
    rec = simulate(ExcitationController(240.0, seed=3, params=truth), get_scenario("calm"), duration_s=240.0,
                   seed=3, params=truth)
    bag = write_recording(rec, tmp_path / "run", format="mcap", odom_noise=False)
    out = tmp_path / "params.toml"
    res = run_cli("identify", str(bag), "--out", str(out), "--thrust", THRUST_TOPIC, "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["params"]["m22"]["value"] == pytest.approx(20.0, rel=2e-3)
    res = run_cli("identify", str(bag), "--out", str(out), "--thrust", "/motors/cmd")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "mapped topic(s) /motors/cmd not in the recording" in lines[0]
