"""Counterfactual replay: closure, still-water equality, reconstruction vs truth, ensemble bands, bad input."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fieldkit.cli import main
from fieldkit.control.registry import make_controller
from fieldkit.errors import ConfigError, RecordingError
from fieldkit.io import open_recording
from fieldkit.model.paramfile import ParameterFile
from fieldkit.model.params import HYDRO_NAMES, VesselParams
from fieldkit.recording.store import load_recording
from fieldkit.replay import reconstruct_disturbance, replay, replay_closed_loop, replay_open_loop
from fieldkit.replay.reconstruct import disturbance_rms_error
from fieldkit.results.files import read_result
from fieldkit.sim import TableReference, get_scenario, simulate

REPO = Path(__file__).resolve().parents[1]
PAPER_RUN = REPO / "recordings" / "paper_run"


@pytest.fixture(scope="module")
def mpc_run():
    """30 s of the paper scenario under the NMPC, as the simulator made it (truth in the disturbance table)."""
    return simulate(make_controller("mpc"), get_scenario("paper"), duration_s=30.0, seed=5)


@pytest.fixture(scope="module")
def short_run(mpc_run):
    return mpc_run.window(0.0, 12.0)


@pytest.fixture(scope="module")
def sample_replay():
    return replay(PAPER_RUN, ["mpc", "mpc-cbf"])


def test_replaying_the_sample_mpc_run_with_mpc_closes_within_two_cm(sample_replay):
    res = sample_replay
    assert res.logged_controller == "mpc"  # named by /controller/info
    assert res.closure_error_m < 0.02
    np.testing.assert_array_equal(res.runs["closure"].states(), res.runs["mpc"].states())
    logged, closure = res.metrics["logged"], res.metrics["closure"]
    assert closure["mae_m"] == pytest.approx(logged["mae_m"], abs=0.01)
    assert closure["effort_n"] == pytest.approx(logged["effort_n"], rel=0.02)
    assert set(res.differences) == {"mpc-cbf"}
    d = res.differences["mpc-cbf"]
    cbf = res.metrics["mpc-cbf"]
    assert d["mae_pct"] == pytest.approx(100 * (cbf["mae_m"] - closure["mae_m"]) / closure["mae_m"])
    assert cbf["relaxed_steps"] == 0 and d["band95"] is None


def test_replay_folder_follows_the_result_contract(sample_replay, tmp_path):
    out = sample_replay.save(tmp_path / "replay")
    data = read_result(out)
    assert data["kind"] == "replay" and data["mode"] == "closed-loop" and data["ensemble"] is None
    assert set(data["runs"]) == {"logged", "closure", "mpc", "mpc-cbf"}
    assert {"closure_error_m", "disturbance_rms_error", "differences", "source", "logged_controller",
            "controllers", "params", "t_start_s"} <= set(data)
    dist = pd.read_parquet(out / "disturbance.parquet")
    assert dist.index.name == "t_s" and {"X", "Y", "N", "X_true", "Y_true", "N_true"} <= set(dist.columns)
    run = load_recording(out / "runs" / "mpc-cbf")
    np.testing.assert_array_equal(run.states(), sample_replay.runs["mpc-cbf"].states())
    assert {"state", "thrust", "reference", "controller", "disturbance"} <= set(run.tables)
    bag = open_recording(out / "bags" / "mpc-cbf")
    np.testing.assert_allclose(bag.states()[:, :2], run.states()[:, :2], atol=1e-9)


def test_still_water_replay_equals_a_plain_simulation_exactly():
    logged = simulate(make_controller("mpc"), get_scenario("calm"), duration_s=15.0)
    res = replay_closed_loop(logged, ["mpc"], disturbance="zero")
    ref = logged.table("reference")
    plain = simulate(make_controller("mpc"), get_scenario("calm"), duration_s=15.0,
                     reference=TableReference.from_arrays(ref.index, ref.to_numpy(), end="continue"))
    np.testing.assert_array_equal(res.runs["closure"].states(), plain.states())
    np.testing.assert_array_equal(res.runs["closure"].thrust.to_numpy(), plain.thrust.to_numpy())
    # against the log (which followed the exact sine): equal until the NMPC's 4 s horizon reaches past the
    # logged reference's last sample, and close after it, where the replay continues the path at its last
    # velocity (a straight line for the NMPC; along the fitted sine for a CBF) instead of stopping it
    early = res.runs["closure"].state.index < 15.0 - 4.0
    np.testing.assert_allclose(res.runs["closure"].states()[early], logged.states()[early], atol=1e-9)
    np.testing.assert_allclose(res.runs["closure"].states(), logged.states(), atol=1e-3)
    assert 0.0 < res.closure_error_m < 0.02


def test_reconstructed_disturbance_matches_the_truth_within_ten_percent(mpc_run):
    tau = reconstruct_disturbance(mpc_run)
    err = disturbance_rms_error(tau)
    assert err["force_rel"] < 0.10
    assert err["Y_rel"] < 0.10
    # beam-on water: the force pushes towards +y (east) on average, current included
    assert tau["Y"].mean() > 0.5 and abs(tau["X"].mean()) < 0.3


def test_reconstruction_recovers_a_known_constant_force():
    """A boat in still water pushed by a known thrust: τ̂ is zero; a wrong model (d11 doubled) shows up as
    exactly the missing damping force d11·u."""
    thrust = np.tile([1.5, 1.5, 0.0, 0.0], (300, 1))
    from fieldkit.control.base import HeldController

    rec = simulate(HeldController(np.arange(300) * 0.1, thrust), get_scenario("calm"), duration_s=30.0)
    tau = reconstruct_disturbance(rec)
    assert np.abs(tau[["X", "Y", "N"]].to_numpy()[20:]).max() < 1e-3
    wrong = reconstruct_disturbance(rec, VesselParams(d11=12.0))
    u_end = rec.state["u"].iloc[-1]
    assert wrong["X"].iloc[-1] == pytest.approx(6.0 * u_end, rel=1e-3)


def test_open_loop_replay_of_the_logged_controller_reproduces_its_commands(mpc_run):
    """Same states, same reference, same warm starts: the same commands, up to where the horizon (4 s)
    reaches past the end of the logged reference (held there)."""
    res = replay_open_loop(mpc_run, ["mpc", "baseline"], t_start_s=0.0)
    early = mpc_run.thrust.index < 30.0 - 4.0
    np.testing.assert_allclose(res.runs["mpc"].thrust.to_numpy()[early], mpc_run.thrust.to_numpy()[early],
                               atol=1e-9)
    assert 0.0 < max(res.metrics["mpc"]["rms_diff_n"]) < 1.0
    assert max(res.metrics["baseline"]["rms_diff_n"]) > 0.05
    np.testing.assert_allclose(res.runs["baseline"].states(), mpc_run.states(), atol=1e-12)


def _pfile(rel_std: float) -> ParameterFile:
    p = VesselParams()
    sd = rel_std * np.array([getattr(p, n) for n in HYDRO_NAMES])
    return ParameterFile(p, cov_names=HYDRO_NAMES, cov=np.diag(sd**2))


def test_ensemble_band_widens_with_the_covariance_and_collapses_at_zero(short_run):
    widths = []
    for rel in (0.0, 0.03, 0.15):
        res = replay_closed_loop(short_run, ["mpc", "mpc-cbf"], parameters=_pfile(rel), ensemble=4, seed=1)
        lo, hi = res.differences["mpc-cbf"]["band95"]["mae_pct"]
        widths.append(hi - lo)
        mlo, mhi = res.metrics["mpc-cbf"]["band95"]["mae_m"]
        if rel == 0.0:
            point = res.differences["mpc-cbf"]["mae_pct"]
            assert lo == pytest.approx(point, abs=1e-9) and hi == pytest.approx(point, abs=1e-9)
            assert mlo == pytest.approx(res.metrics["mpc-cbf"]["mae_m"], abs=1e-12)
            assert mhi == pytest.approx(mlo, abs=1e-12)
        assert len(res.ensemble) == 4 * 2 and set(res.ensemble["controller"]) == {"mpc", "mpc-cbf"}
    assert widths[0] < 1e-9 < widths[1] < widths[2]


def test_ensemble_draws_are_seeded(short_run):
    a = replay_closed_loop(short_run, ["mpc"], parameters=_pfile(0.05), ensemble=2, seed=3, logged_controller="mpc")
    b = replay_closed_loop(short_run, ["mpc"], parameters=_pfile(0.05), ensemble=2, seed=3, logged_controller="mpc")
    pd.testing.assert_frame_equal(a.ensemble, b.ensemble)


def test_bad_replay_input(mpc_run):
    no_thrust = mpc_run.with_tables(thrust=mpc_run.thrust.iloc[0:0])
    with pytest.raises(RecordingError, match="no thrust"):
        replay_closed_loop(no_thrust, ["mpc"])
    no_ref = mpc_run.with_tables(reference=mpc_run.reference.iloc[0:0])
    with pytest.raises(RecordingError, match="no reference"):
        replay_closed_loop(no_ref, ["mpc"])
    with pytest.raises(ConfigError, match="unknown controller 'pid'"):
        replay_closed_loop(mpc_run, ["mpc", "pid"])
    with pytest.raises(ConfigError, match="no covariance"):
        replay_closed_loop(mpc_run, ["mpc"], ensemble=3)
    with pytest.raises(ConfigError, match="at least 1"):
        replay(mpc_run, ["mpc"], ensemble=0, params=None)
    unnamed = mpc_run.with_meta(controller=None)
    with pytest.raises(RecordingError, match="which controller ran"):
        replay_closed_loop(unnamed, ["mpc"])
    with pytest.raises(ConfigError, match="'onboard-pid' is not one fieldkit can replay"):
        replay_closed_loop(mpc_run.with_meta(controller="onboard-pid"), ["mpc"])


def _cli(capsys, *args):
    code = main(["replay", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_bad_input_is_one_line(capsys, tmp_path, mpc_run):
    from fieldkit.io.writers import write_recording

    bag = write_recording(mpc_run.with_tables(thrust=mpc_run.thrust.iloc[0:0]), tmp_path / "nothrust",
                          odom_noise=False)
    cases = [((bag, "--out", tmp_path / "a"), "no thrust"),
             ((PAPER_RUN, "--controllers", "mpc,pid", "--out", tmp_path / "b"), "unknown controller 'pid'"),
             ((PAPER_RUN, "--ensemble", "3", "--out", tmp_path / "c"), "no covariance"),
             ((PAPER_RUN, "--ensemble", "0", "--out", tmp_path / "d"), "--ensemble must be in [1, 10000]"),
             ((PAPER_RUN, "--mode", "sideways", "--out", tmp_path / "e"), "unknown replay mode")]
    for args, message in cases:
        code, _, err = _cli(capsys, *args)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and message in lines[0], (args, err)
        assert "Traceback" not in err


def test_cli_json(capsys, tmp_path):
    code, out, err = _cli(capsys, PAPER_RUN, "--controllers", "mpc", "--mode", "open-loop", "--out",
                          tmp_path / "ol", "--json", "--no-bags")
    assert code == 0, err
    data = json.loads(out)
    assert data["mode"] == "open-loop" and data["closure_error_m"] is None
    assert len(data["runs"]["mpc"]["rms_diff_n"]) == 4
    assert read_result(tmp_path / "ol")["runs"] == data["runs"]
    assert not (tmp_path / "ol" / "bags").exists() and (tmp_path / "ol" / "runs" / "mpc").is_dir()
