"""Disturbance reconstruction with the IMU: accuracy against the simulator's truth, fallback, biased and bad IMUs."""

import numpy as np
import pytest

from fieldkit.control.registry import make_controller
from fieldkit.io.writers.noise import OdomNoise, add_odometry_noise
from fieldkit.recording.recording import Recording
from fieldkit.replay import reconstruct_disturbance, replay_closed_loop
from fieldkit.replay.inertial import BIAS_FLAG_MPS2, imu_samples
from fieldkit.replay.reconstruct import disturbance_rms_error
from fieldkit.sim import get_scenario, simulate

# the sample recordings' odometry (scripts/make_recordings.py): 1 cm/s velocity noise, 0.005 rad/s yaw rate
RTK = OdomNoise(position_std_m=0.01, position_walk_m=0.001, heading_std_rad=0.005, heading_walk_rad=0.001)


@pytest.fixture(scope="module")
def noisy_run():
    """40 s of the paper scenario under the NMPC, a 10 Hz IMU as in the sample bags, odometry with their noise."""
    clean = simulate(make_controller("mpc"), get_scenario("paper"), duration_s=40.0, seed=11, imu_rate_hz=10.0)
    return add_odometry_noise(clean, seed=11, noise=RTK)


def _without(rec: Recording, role: str) -> Recording:
    return Recording({r: df for r, df in rec.tables.items() if r != role}, rec.meta)


def _with_imu(rec: Recording, **change) -> Recording:
    imu = rec.table("imu").copy()
    for col, fn in change.items():
        imu[col] = fn(imu[col].to_numpy())
    return rec.with_tables(imu=imu)


def test_fused_reconstruction_is_within_ten_percent_and_beats_the_derivative(noisy_run):
    fused = reconstruct_disturbance(noisy_run)
    plain = reconstruct_disturbance(noisy_run, use_imu=False)
    assert fused.attrs["method"] == "imu+odometry" and plain.attrs["method"] == "odometry"
    e_fused, e_plain = disturbance_rms_error(fused), disturbance_rms_error(plain)
    assert e_fused["force_rel"] < 0.10
    assert e_fused["force_rel"] < 0.5 * e_plain["force_rel"]
    assert e_fused["N_nm"] < e_plain["N_nm"]
    # the truth is independent of the method: the same simulator columns on the same rows
    np.testing.assert_array_equal(fused["Y_true"].to_numpy(), plain["Y_true"].to_numpy())


def test_without_an_imu_the_reconstruction_is_the_odometry_one(noisy_run):
    rec = _without(noisy_run, "imu")
    tau = reconstruct_disturbance(rec)
    assert tau.attrs["method"] == "odometry" and "no IMU" in tau.attrs["imu_note"]
    plain = reconstruct_disturbance(noisy_run, use_imu=False)
    np.testing.assert_array_equal(tau[["X", "Y", "N"]].to_numpy(), plain[["X", "Y", "N"]].to_numpy())


def test_an_imu_with_a_hole_is_not_bridged(noisy_run):
    imu = noisy_run.table("imu")
    holed = noisy_run.with_tables(imu=imu[(imu.index < 15.0) | (imu.index > 17.0)])
    tau = reconstruct_disturbance(holed)
    assert tau.attrs["method"] == "odometry" and "hole of 2.20 s" in tau.attrs["imu_note"]
    assert imu_samples(noisy_run, 0.0, 39.9)[0] is not None


def test_a_constant_imu_bias_is_estimated_removed_and_flagged(noisy_run):
    bx, by, bg = 0.12, -0.08, 0.01  # m/s², m/s², rad/s: a 0.7° tilt in roll and pitch and a gyro offset
    biased = _with_imu(noisy_run, ax=lambda a: a + bx, ay=lambda a: a + by, wz=lambda w: w + bg)
    tau = reconstruct_disturbance(biased)
    clean = reconstruct_disturbance(noisy_run)
    assert tau.attrs["method"] == "imu+odometry"
    bias = tau.attrs["imu_bias"]
    assert bias["ax"] == pytest.approx(bx, abs=0.01) and bias["ay"] == pytest.approx(by, abs=0.01)
    assert bias["wz"] == pytest.approx(bg, abs=0.002)
    assert "offset" in tau.attrs["imu_note"] and max(abs(bx), abs(by)) > BIAS_FLAG_MPS2
    assert "offset" not in clean.attrs["imu_note"]
    # removed: uncorrected, the offsets would put m11·bx = 1.4 N into X and m22·by = 1.9 N into Y; a
    # constant is a line, which the complementary filter keeps from the odometry exactly
    assert disturbance_rms_error(tau)["force_rel"] < 0.10
    np.testing.assert_allclose(tau[["X", "Y", "N"]].to_numpy(), clean[["X", "Y", "N"]].to_numpy(), atol=1e-3)


def test_an_imu_that_disagrees_with_the_odometry_is_rejected(noisy_run):
    flipped = _with_imu(noisy_run, ay=lambda a: -a)  # FLU sway sign not converted
    tau = reconstruct_disturbance(flipped)
    assert tau.attrs["method"] == "odometry"
    assert "disagrees with the odometry in sway" in tau.attrs["imu_note"]


def test_a_known_lever_arm_is_taken_out(noisy_run):
    """An IMU 0.3 m forward and 0.1 m to port reads extra ṙ × l + r × (r × l); given the arm, τ̂ is unchanged."""
    lx, ly = 0.3, -0.1
    st = noisy_run.table("imu")
    t = st.index.to_numpy()
    r = st["wz"].to_numpy()
    rdot = np.gradient(r, t)
    moved = _with_imu(noisy_run, ax=lambda a: a - rdot * ly - r**2 * lx, ay=lambda a: a + rdot * lx - r**2 * ly)
    base = reconstruct_disturbance(noisy_run)
    fixed = reconstruct_disturbance(moved, lever_arm_m=(lx, ly))
    ignored = reconstruct_disturbance(moved)
    err_fixed = np.sqrt(np.mean((fixed["Y"] - base["Y"]) ** 2))
    err_ignored = np.sqrt(np.mean((ignored["Y"] - base["Y"]) ** 2))
    assert err_fixed < 0.3 * err_ignored


def test_the_replay_says_how_it_reconstructed(noisy_run):
    short = noisy_run.window(0.0, 15.0)
    res = replay_closed_loop(short, ["mpc"])
    how = res.to_dict()["reconstruction"]
    assert how["method"] == "imu+odometry" and len(how["window_s"]) == 2
    assert "disturbance reconstructed from the odometry fused with the IMU" in res.summary_lines()
    plain = replay_closed_loop(_without(short, "imu"), ["mpc"])
    assert any(line.endswith("odometry alone: no IMU in the recording") for line in plain.summary_lines())
