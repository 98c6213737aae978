"""The IMU fusion's parts (``replay.inertial``) against hand-computed answers, on tables written here (fast).

The paper's boat written out (DESIGN §3): m = (12, 24, 1.5), d = (6, 8, 1.35), a_d = 0.45, b_d = 0.9.
Motions linear in time are followed exactly by every filter of the fusion (the low-pass keeps a line, the
quadratic differentiator a parabola), so the fused τ̂ of a consistent IMU is known in closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.replay import inertial as ins

M11, M22, M33, D11, D22, D33, A_D, B_D = 12.0, 24.0, 1.5, 6.0, 8.0, 1.35, 0.45, 0.90
P = VesselParams()


def test_coriolis_and_thrust_forces_of_the_model():
    nu = np.array([[0.5, 0.2, 0.1], [1.0, -0.5, 0.0]])
    assert ins.coriolis_force(nu, P) == pytest.approx(np.array([
        [-M22 * 0.2 * 0.1, M11 * 0.5 * 0.1, (M22 - M11) * 0.5 * 0.2],
        [0.0, 0.0, (M22 - M11) * 1.0 * -0.5]]))
    f = np.array([[1.0, 2.0, 3.0, 5.0]])
    assert ins.thrust_force(f, P)[0] == pytest.approx([3.0, 8.0, A_D / 2 * (1 - 2) + B_D / 2 * (3 - 5)])


def test_the_noise_std_of_white_noise_on_a_smooth_signal():
    rng = np.random.default_rng(7)
    t = np.arange(4000) * 0.1
    x = np.column_stack([np.sin(0.2 * t) + rng.normal(0, 0.03, t.size), 0.01 * t + rng.normal(0, 0.001, t.size)])
    assert ins.noise_std(x) == pytest.approx([0.03, 0.001], rel=0.08)
    assert list(ins.noise_std(x[:4])) == [0.0, 0.0]  # fewer than five samples: no estimate
    assert ins.noise_std(np.column_stack([t, t**2 / 100])) == pytest.approx([0.0, 0.0], abs=1e-12)


def _imu_rec(t: np.ndarray, **cols: np.ndarray) -> Recording:
    return Recording({"imu": pd.DataFrame(cols, index=pd.Index(t, name="t_s"))})


def test_the_imu_rows_that_cover_the_run_or_why_not():
    t = np.round(np.arange(0, 10.01, 0.1), 9)
    ones = np.ones(t.size)
    assert ins.imu_samples(Recording({}), 0.0, 10.0) == (None, "no IMU in the recording")
    assert ins.imu_samples(_imu_rec(t, wz=ones, ax=ones), 0.0, 10.0) == (None, "the IMU table lacks wz, ax or ay")
    imu, note = ins.imu_samples(_imu_rec(t, wz=ones, ax=2 * ones, ay=3 * ones, extra=ones), 2.0, 8.0)
    assert note == "" and list(imu.columns) == ["wz", "ax", "ay"]
    assert imu.index[0] == pytest.approx(1.5) and imu.index[-1] == pytest.approx(8.5)  # 0.5 s either side
    nan = ones.copy()
    nan[50] = np.nan
    imu, note = ins.imu_samples(_imu_rec(t, wz=ones, ax=nan, ay=ones), 0.0, 10.0)
    assert note == "" and 5.0 not in np.round(imu.index, 9) and len(imu) == t.size - 1
    few = np.round(np.arange(9) * 0.1, 9)
    assert ins.imu_samples(_imu_rec(few, wz=ones[:9], ax=ones[:9], ay=ones[:9]), 0.0, 0.8) == \
        (None, "only 9 finite IMU samples during the run")
    gap = (t < 3.0) | (t > 3.6)
    assert ins.imu_samples(_imu_rec(t[gap], wz=ones[gap], ax=ones[gap], ay=ones[gap]), 0.0, 10.0) == \
        (None, "the IMU has a hole of 0.80 s (the fusion bridges at most 0.5 s)")
    short = t <= 9.4  # the run goes on 0.6 s past the IMU's last sample
    assert ins.imu_samples(_imu_rec(t[short], wz=ones[short], ax=ones[short], ay=ones[short]), 0.0, 10.0)[1] == \
        "the IMU has a hole of 0.60 s (the fusion bridges at most 0.5 s)"
    edge = t <= 9.5  # exactly the bridged 0.5 s
    assert ins.imu_samples(_imu_rec(t[edge], wz=ones[edge], ax=ones[edge], ay=ones[edge]), 0.0, 10.0)[1] == ""
    dup_t = np.r_[t[:20], t[19], t[20:]]
    dup = np.r_[ones[:20], 5.0, ones[20:]]
    imu, _ = ins.imu_samples(_imu_rec(dup_t, wz=dup, ax=np.ones(dup.size), ay=np.ones(dup.size)), 0.0, 10.0)
    assert len(imu) == t.size and imu["wz"].iloc[19] == 5.0  # of two equal stamps the last is kept


def test_the_low_pass_keeps_a_line_and_removes_what_is_faster_than_its_cutoff():
    t = np.arange(0, 60, 0.1)
    line = np.column_stack([0.3 + 0.02 * t, -0.1 * t])
    assert ins._lowpass(line, t, 0.05) == pytest.approx(line)
    fast = line + np.column_stack([0.5 * np.sin(2 * np.pi * 2.0 * t), np.zeros(t.size)])
    out = ins._lowpass(fast, t, 0.05)
    assert np.abs(out - line)[50:-50].max() < 5e-3  # of an amplitude of 0.5
    slow = line + np.column_stack([0.5 * np.sin(2 * np.pi * 0.005 * t), np.zeros(t.size)])
    assert np.abs(ins._lowpass(slow, t, 0.5) - slow)[50:-50].max() < 5e-3  # far below the cutoff: kept
    assert np.array_equal(ins._lowpass(fast, t, 4.95), fast)  # at the Nyquist frequency: passed unchanged


def test_the_crossover_is_the_ratio_of_the_noise_densities_within_its_range():
    # n_v = 0.01 √(2/10), n_a = 0.1 √(2/50): f_c = n_a / n_v / 2π
    expected = (0.1 * math.sqrt(2 / 50)) / (0.01 * math.sqrt(2 / 10)) / (2 * math.pi)
    assert ins._crossover(0.01, 10.0, 0.1, 50.0) == pytest.approx(expected)
    assert ins._crossover(1.0, 10.0, 1e-6, 50.0) == ins.CROSSOVER_HZ[0]
    assert ins._crossover(0.0, 10.0, 0.1, 50.0) == pytest.approx(0.1 * math.sqrt(2 / 50) / 1e-12 / (2 * math.pi))


def test_the_integral_runs_over_the_imu_samples_between_the_grid_points():
    t = np.arange(0, 2.01, 0.5)
    ti = np.arange(0, 2.001, 0.01)
    g = np.column_stack([np.ones(ti.size), ti])
    G = ins._integral(ti, g, t)
    assert G[:, 0] == pytest.approx(t)
    assert G[:, 1] == pytest.approx(t**2 / 2, abs=1e-9)  # trapezoid of a line: exact
    step = np.column_stack([(ti >= 1.0).astype(float)])
    assert ins._integral(ti, step, t)[:, 0] == pytest.approx([0.0, 0.0, 0.005, 0.505, 1.005], abs=1e-9)


def test_the_differentiator_window_and_its_derivative():
    assert ins._samples(0.2, 0.1, 100) == 3
    assert ins._samples(0.05, 0.1, 100) == 3      # at least three samples
    assert ins._samples(1.0, 0.1, 100) == 11
    assert ins._samples(1.0, 0.1, 8) == 7         # at most the samples there are, odd
    assert ins._samples(1.0, 0.1, 9) == 9
    t = np.arange(0, 3, 0.1)
    h = np.column_stack([t**2, 3 * t])
    assert ins._derivative(h, 0.1, 0.2) == pytest.approx(np.column_stack([2 * t, np.full(t.size, 3.0)]), abs=1e-9)
    assert ins._derivative(h, 0.1, 1.0) == pytest.approx(np.column_stack([2 * t, np.full(t.size, 3.0)]), abs=1e-9)


def test_the_period_mean_weights_a_sample_and_its_neighbours():
    x = np.array([[0.0], [4.0], [0.0], [8.0]])
    assert ins._period_mean(x)[:, 0] == pytest.approx([0.0, 2.0, 3.0, 8.0])
    assert np.array_equal(x, np.array([[0.0], [4.0], [0.0], [8.0]]))  # the input is not changed


def test_the_window_is_the_shortest_whose_noise_stays_within_its_share():
    from scipy.signal import savgol_coeffs

    t = np.arange(0, 60, 0.1)
    clean = np.column_stack([0.01 * t, -0.02 * t])
    assert ins._choose(clean, 0.1, np.array([M11, M22]), 5.0, walk=True) == ins.WINDOWS_S[0]
    rng = np.random.default_rng(3)
    noisy = clean + rng.normal(0, 0.004, clean.shape)
    scale = np.array([M11, M22])
    sigma = float(np.linalg.norm(ins.noise_std(noisy) * scale))

    def white(window: float) -> float:
        w = ins._samples(window, 0.1, len(t))
        return sigma * float(np.linalg.norm(savgol_coeffs(w, 2, deriv=1, delta=0.1)))

    force = 5.0
    expected = next(w for w in ins.WINDOWS_S if white(w) <= ins.NOISE_SHARE * force)
    assert expected != ins.WINDOWS_S[0]
    assert ins._choose(noisy, 0.1, scale, force, walk=False) == expected
    assert ins._choose(noisy, 0.1, scale, 0.0, walk=False) == ins.WINDOWS_S[-1]  # no force: the longest
    assert ins._choose(noisy[:9], 0.1, scale, 0.0, walk=False) == ins.WINDOWS_S[3]  # 7 of 9 samples: the run is full


def _run(n: int = 61, rate: int = 5, **kw: object) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A 10 Hz table (u = 0.2 + 0.1 t, v = 0.05 t, r = 0.02, constant thrust) and its exact IMU at ``rate`` × 10 Hz."""
    t = np.round(np.arange(n) * 0.1, 9)
    ti = np.round(np.arange((n - 1) * rate + 1) * 0.1 / rate, 9)
    u, v, r = (lambda s: 0.2 + 0.1 * s), (lambda s: 0.05 * s), 0.02
    f = kw.get("f", (1.0, 1.0, 0.0, 0.0))
    table = pd.DataFrame({"x": t, "y": 0 * t, "psi": r * t, "u": u(t), "v": v(t), "r": np.full(n, r),
                          **{c: np.full(n, float(x)) for c, x in zip(("f1", "f2", "f3", "f4"), f)}}, index=t)
    imu = pd.DataFrame({"wz": np.full(ti.size, r), "ax": 0.1 - r * v(ti), "ay": 0.05 + r * u(ti)}, index=ti)
    return table, imu


def _expected(t: np.ndarray, f: tuple[float, float, float, float] = (1.0, 1.0, 0.0, 0.0)) -> np.ndarray:
    u, v, r = 0.2 + 0.1 * t, 0.05 * t, 0.02
    b = [f[0] + f[1], f[2] + f[3], A_D / 2 * (f[0] - f[1]) + B_D / 2 * (f[2] - f[3])]
    return np.column_stack([M11 * 0.1 - M22 * v * r + D11 * u - b[0], M22 * 0.05 + M11 * u * r + D22 * v - b[1],
                            (M22 - M11) * u * v + D33 * r - b[2]])


def test_a_consistent_imu_gives_the_exact_force_of_the_motion():
    table, imu = _run()
    fused = ins.fuse_imu(table, imu, P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    t = table.index.to_numpy()
    inner = slice(1, -1)  # the period means of the two ends have one neighbour only
    assert fused.tau_body[inner] == pytest.approx(_expected(t)[inner], abs=2e-3)
    assert fused.nu == pytest.approx(table[["u", "v", "r"]].to_numpy(), abs=1e-4)
    assert (fused.crossover_hz, fused.windows_s, fused.notes) == (0.1, (0.2, 0.2), ())
    assert fused.imu_rate_hz == pytest.approx(50.0)
    assert fused.bias["ax"] == pytest.approx(0.0, abs=1e-3) and fused.bias["wz"] == pytest.approx(0.0, abs=1e-9)
    other = ins.fuse_imu(*_run(f=(2.0, 0.0, 0.5, 1.5)), P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    assert other.tau_body[inner] == pytest.approx(_expected(t, (2.0, 0.0, 0.5, 1.5))[inner], abs=2e-3)
    gains = ins.fuse_imu(*_run(f=(1.0, 0.0, 0.5, 1.5)), P, (2.0, 1.0, 1.0, 1.0), windows_s=(0.2, 0.2),
                         crossover_hz=0.1)
    assert gains.tau_body[inner] == pytest.approx(other.tau_body[inner], abs=1e-9)


def test_a_constant_accelerometer_offset_is_estimated_removed_and_noted():
    table, imu = _run()
    tilted = imu.assign(ax=imu["ax"] + 0.2, ay=imu["ay"] - 0.01)
    fused = ins.fuse_imu(table, tilted, P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    assert fused.bias["ax"] == pytest.approx(0.2, abs=2e-3) and fused.bias["ay"] == pytest.approx(-0.01, abs=2e-3)
    assert fused.tau_body[1:-1] == pytest.approx(_expected(table.index.to_numpy())[1:-1], abs=5e-3)
    assert fused.notes == ("the accelerometer reads an offset of (0.200, -0.010) m/s² over 6 s (a tilted mount?); "
                           "it was estimated from the odometry and removed",)
    small = ins.fuse_imu(table, imu.assign(ay=imu["ay"] + 0.04), P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    assert small.notes == () and small.bias["ay"] == pytest.approx(0.04, abs=2e-3)
    gyro = ins.fuse_imu(table, imu.assign(wz=imu["wz"] + 0.003), P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    assert gyro.bias["wz"] == pytest.approx(0.003, abs=1e-4)
    assert gyro.nu[:, 2] == pytest.approx(np.full(len(table), 0.02), abs=1e-4)


def test_an_imu_off_the_origin_is_brought_back_by_its_lever_arm():
    table, imu = _run()
    lx, ly = 0.5, -0.2  # r is constant (ṙ = 0): the centripetal r² l is all the arm adds
    off = imu.assign(ax=imu["ax"] - 0.02**2 * lx, ay=imu["ay"] - 0.02**2 * ly)
    plain = ins.fuse_imu(table, imu, P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    fused = ins.fuse_imu(table, off, P, windows_s=(0.2, 0.2), crossover_hz=0.1, lever_arm_m=(lx, ly))
    assert fused.bias["ax"] == pytest.approx(plain.bias["ax"], abs=1e-6)
    assert fused.bias["ay"] == pytest.approx(plain.bias["ay"], abs=1e-6)
    unarmed = ins.fuse_imu(table, off, P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    assert unarmed.bias["ax"] == pytest.approx(plain.bias["ax"] - 0.02**2 * lx, abs=1e-6)  # read as an offset


def test_an_imu_that_disagrees_with_the_odometry_is_refused_with_the_axis():
    table, imu = _run()
    shaken = imu.assign(ay=imu["ay"] + 0.5 * np.sin(2 * np.pi * 2.0 * imu.index.to_numpy()))  # odometry never saw it
    why = ins.fuse_imu(table, shaken, P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    assert isinstance(why, str) and why.startswith("the IMU disagrees with the odometry in sway (RMS difference ")
    assert why.endswith("check its frame, signs, units and clock, or its bias wanders faster than the fusion "
                        "follows")
    nu = np.zeros((10, 3))
    assert ins._disagreement(nu, nu + [0.0, 0.0, 0.004], np.zeros(3)) is None        # within 5 mm/s
    assert "in yaw" in ins._disagreement(nu, nu + [0.0, 0.0, 0.006], np.zeros(3))
    assert ins._disagreement(nu, nu + [0.02, 0.0, 0.0], np.array([0.005, 0.0, 0.0])) is None  # 3 σ + 5 mm/s = 2 cm
    assert "in surge (RMS difference 0.021 against a noise of 0.005)" in ins._disagreement(
        nu, nu + [0.021, 0.0, 0.0], np.array([0.005, 0.0, 0.0]))


def test_the_fused_yaw_rate_weights_gyro_and_odometry_by_their_noise():
    rng = np.random.default_rng(5)
    t = np.round(np.arange(0, 60, 0.1), 9)
    ti = t.copy()
    r = 0.1 * np.sin(0.2 * t)
    nu = np.column_stack([np.zeros(t.size), np.zeros(t.size), r + rng.normal(0, 0.01, t.size)])
    wz = r + 0.004 + rng.normal(0, 0.001, t.size)  # a quiet gyro with an offset
    r_hat, r_gyro, wz_t, sigma_r = ins._fused_yaw_rate(t, ti, wz, nu)
    assert sigma_r == pytest.approx(0.01, rel=0.15)
    assert np.mean(r_gyro - wz_t) == pytest.approx(-0.004, abs=5e-4)
    assert np.sqrt(np.mean((r_hat - r) ** 2)) < 0.003   # nearly the gyro's noise, not the odometry's 0.01
    weight = sigma_r**2 / (sigma_r**2 + float(ins.noise_std(wz[:, None])[0]) ** 2)
    assert r_hat == pytest.approx(weight * r_gyro + (1 - weight) * nu[:, 2])


def test_without_given_windows_and_crossover_the_fusion_chooses_them():
    table, imu = _run(n=301)
    rng = np.random.default_rng(2)
    noisy = table.assign(u=table["u"] + rng.normal(0, 0.01, len(table)), v=table["v"] + rng.normal(0, 0.01, len(table)))
    imu = imu.assign(ax=imu["ax"] + rng.normal(0, 0.02, len(imu)), ay=imu["ay"] + rng.normal(0, 0.02, len(imu)))
    fused = ins.fuse_imu(noisy, imu, P)
    sigma_v = ins.noise_std(noisy[["u", "v"]].to_numpy())
    assert ins.CROSSOVER_HZ[0] <= fused.crossover_hz < 5.0
    assert fused.windows_s[0] in ins.WINDOWS_S and fused.windows_s[1] in ins.WINDOWS_S
    assert fused.nu[:, :2] == pytest.approx(table[["u", "v"]].to_numpy(), abs=3 * float(sigma_v.max()))
    inner = slice(10, -10)
    err = fused.tau_body[inner, :2] - _expected(table.index.to_numpy())[inner, :2]
    assert np.sqrt(np.mean(err**2)) < 0.3  # N, against a force of ~5 N from 1 cm/s odometry noise
