"""The IMU fusion's edges (``replay.inertial``): the cases the survivors of its mutation run called for.

Each answer is computed here from the definition (a least-squares quadratic for the noise, the Butterworth
magnitude for the low-pass, the random walk's gains written out for the differentiator's noise), not by the
code under test. The boat: m = (12, 24, 1.5), d = (6, 8, 1.35), a_d = 0.45, b_d = 0.9 (DESIGN §3).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.replay import inertial as ins

M = np.array([12.0, 24.0, 1.5])
D = np.array([6.0, 8.0, 1.35])
A_D, B_D = 0.45, 0.90
P = VesselParams()


def _mad_noise(x: np.ndarray) -> np.ndarray:
    """The estimator written out: residual of a least-squares quadratic over 5 samples, MAD, fit share 17/35."""
    t = np.arange(5.0)
    e = np.column_stack([x[:, j] - np.polyval(np.polyfit(t, x[:, j], 2), t) for j in range(x.shape[1])])
    return np.median(np.abs(e - np.median(e, axis=0)), axis=0) / 0.6745 / math.sqrt(1.0 - 17.0 / 35.0)


def test_five_samples_are_enough_for_a_noise_estimate_and_each_column_has_its_own():
    x = np.array([[0.0, 1.0], [0.0, 0.0], [1.0, 0.0], [0.0, 3.0], [0.0, 0.0]])
    expected = _mad_noise(x)
    assert expected[0] != pytest.approx(expected[1]) and min(expected) > 0.05
    assert ins.noise_std(x) == pytest.approx(expected, rel=1e-9)


def _imu(t: np.ndarray) -> Recording:
    ones = np.ones(t.size)
    return Recording({"imu": pd.DataFrame({"wz": ones, "ax": ones, "ay": ones}, index=pd.Index(t, name="t_s"))})


def test_ten_imu_samples_suffice_and_equal_stamps_count_once():
    ten = np.round(np.arange(10) * 0.1, 9)
    imu, note = ins.imu_samples(_imu(ten), 0.0, 0.9)
    assert note == "" and len(imu) == 10
    assert ins.imu_samples(_imu(np.array([0.3, 0.3])), 0.0, 0.6) == (None, "only 1 finite IMU samples during the run")


def _amplitude(y: np.ndarray, t: np.ndarray, f: float) -> float:
    A = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])
    c = np.linalg.lstsq(A, y, rcond=None)[0]
    return float(np.hypot(*c))


def test_the_low_pass_halves_a_sine_at_its_cutoff_and_falls_off_as_a_second_order_filter():
    dt, fc = 0.1, 0.1
    t = np.arange(0, 1200, dt)
    mid = slice(2000, -2000)  # far from the ends

    def gain(f: float) -> float:  # zero-phase (forward and back): |H|² of the prewarped 2nd-order Butterworth
        return 1.0 / (1.0 + (math.tan(math.pi * f * dt) / math.tan(math.pi * fc * dt)) ** 4)

    for f in (fc, 2 * fc):
        x = np.sin(2 * np.pi * f * t)[:, None]
        out = ins._lowpass(x, t, fc)[mid, 0]
        assert _amplitude(out, t[mid], f) == pytest.approx(gain(f), rel=0.01)
    assert gain(fc) == pytest.approx(0.5) and gain(2 * fc) < 0.06


def test_the_integral_starts_at_the_first_grid_time_and_uses_every_imu_sample_between():
    t = np.array([0.0, 1.0, 2.0])
    ti = np.round(np.arange(-0.5, 2.5001, 0.01), 9)  # the IMU covers half a second either side
    G = ins._integral(ti, np.column_stack([np.ones(ti.size), ti**2]), t)
    assert G[:, 0] == pytest.approx([0.0, 1.0, 2.0], abs=1e-9)
    assert G[:, 1] == pytest.approx(t**3 / 3, abs=1e-4)  # trapezoid of t² on 0.01 s steps: error 1.7e-5 per s


def _walk_gain(w: int, dt: float) -> float:
    """Noise gain of the derivative estimate on a random walk: step m enters the samples at and after it."""
    from scipy.signal import savgol_coeffs

    c = savgol_coeffs(w, 2, deriv=1, delta=dt, use="dot")  # weight of sample j of the window
    return math.sqrt(sum(sum(c[m:]) ** 2 for m in range(1, w)))


def test_the_window_for_a_random_walk_counts_each_step_in_every_later_sample():
    rng = np.random.default_rng(11)
    dt = 0.1
    h = np.cumsum(rng.normal(0, 0.003, (600, 2)), axis=0)
    scale = M[:2]
    sigma = float(np.linalg.norm(ins.noise_std(np.diff(h, axis=0)) * scale))
    noise = [sigma * _walk_gain(ins._samples(w, dt, len(h)), dt) for w in ins.WINDOWS_S]
    assert noise == sorted(noise, reverse=True)  # longer windows let less through
    samples = [ins._samples(w, dt, len(h)) for w in ins.WINDOWS_S]  # 0.2 s and 0.3 s are both 3 samples
    for k, window in enumerate(ins.WINDOWS_S):
        if k and samples[k] == samples[k - 1]:
            continue
        force = noise[k] / ins.NOISE_SHARE * 1.001  # just enough for this window, not for the one before
        assert ins._choose(h, dt, scale, force, walk=True) == window
    # the same h read as white noise (a measured rate) needs another window: the walk's gains matter
    assert ins._choose(h, dt, scale, noise[2] / ins.NOISE_SHARE * 1.001, walk=False) != ins.WINDOWS_S[2]


def test_a_run_of_eight_samples_takes_the_longest_window_that_leaves_two_out():
    rng = np.random.default_rng(4)
    h = rng.normal(0, 1.0, (8, 1))
    assert ins._choose(h, 0.1, np.array([1.0]), 0.0, walk=False) == 0.7  # 7 samples of 8 (5 of 8 leaves three)


def test_the_disagreement_names_the_axis_furthest_beyond_its_allowance():
    nu = np.zeros((10, 3))
    # surge: 0.03 of an allowed 3·0.01 + 0.005 = 0.035 (within); sway 0.01 of 0.005 (twice its allowance)
    why = ins._disagreement(nu, nu + [0.03, 0.01, 0.0], np.array([0.01, 0.0, 0.0]))
    assert why.startswith("the IMU disagrees with the odometry in sway (RMS difference 0.03 against a noise of 0.01)")


def test_the_fusion_windows_follow_the_size_of_the_force_per_axis():
    rng = np.random.default_rng(8)
    dt = 0.1
    t = np.round(np.arange(600) * dt, 9)
    h = np.column_stack([0.02 * t[:, None] + np.cumsum(rng.normal(0, 0.001, (600, 2)), axis=0),
                         0.01 * t + rng.normal(0, 0.005, 600)])
    rest = np.column_stack([np.full(600, 0.5), np.full(600, 0.5), np.full(600, 0.05)])
    rough = M * np.gradient(h, t, axis=0) + rest  # the force the noise is compared with, written out
    force_xy = float(np.sqrt(np.mean(rough[:, 0] ** 2 + rough[:, 1] ** 2)))
    force_n = float(np.sqrt(np.mean(rough[:, 2] ** 2)))
    expected = (ins._choose(h[:, :2], dt, M[:2], force_xy, walk=True),
                ins._choose(h[:, 2:], dt, M[2:], force_n, walk=False))
    assert ins._fusion_windows(h, t, dt, M, rest) == expected
    # the choice is sensitive here: half or twice either force, or the other noise model, picks another window
    assert ins._choose(h[:, :2], dt, M[:2], force_xy / 2, walk=True) != expected[0]
    assert ins._choose(h[:, :2], dt, M[:2], force_xy * 2, walk=True) != expected[0]
    assert ins._choose(h[:, :2], dt, M[:2], force_xy, walk=False) != expected[0]
    assert ins._choose(h[:, 2:], dt, M[2:], force_n / 2, walk=False) != expected[1]
    assert ins._choose(h[:, 2:], dt, M[2:], force_n * 2, walk=False) != expected[1]
    assert ins._choose(h[:, 2:], dt, M[2:], force_n, walk=True) != expected[1]


def _turning(n: int = 61, rate: int = 5, t0: float = 0.0, f1: np.ndarray | None = None,
             lever: tuple[float, float] = (0.0, 0.0)) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A 10 Hz table (u = 0.2 + 0.1 t, v = 0.05 t, r = 0.02 + 0.01 t) and its exact IMU at ``rate`` × 10 Hz,
    read at ``lever`` (forward, starboard) from the origin: a + ṙ × l + r × (r × l)."""
    t = np.round(t0 + np.arange(n) * 0.1, 9)
    ti = np.round(t0 + np.arange((n - 1) * rate + 1) * 0.1 / rate, 9)
    u, v, r = (lambda s: 0.2 + 0.1 * (s - t0)), (lambda s: 0.05 * (s - t0)), (lambda s: 0.02 + 0.01 * (s - t0))
    rdot, (lx, ly) = 0.01, lever
    f = np.ones(n) if f1 is None else f1
    table = pd.DataFrame({"x": t, "y": 0 * t, "psi": 0 * t, "u": u(t), "v": v(t), "r": r(t), "f1": f, "f2": f,
                          "f3": 0 * t, "f4": 0 * t}, index=t)
    ax = 0.1 - r(ti) * v(ti) - rdot * ly - r(ti) ** 2 * lx
    ay = 0.05 + r(ti) * u(ti) + rdot * lx - r(ti) ** 2 * ly
    return table, pd.DataFrame({"wz": r(ti), "ax": ax, "ay": ay}, index=ti)


def test_an_imu_off_the_origin_of_a_boat_whose_turn_rate_changes_is_brought_back_by_its_lever_arm():
    table, imu = _turning()
    plain = ins.fuse_imu(table, imu, P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    for arm in ((0.5, 0.0), (0.0, -0.4), (0.5, -0.4)):  # either offset alone is an offset (ṙ l and r² l)
        off = _turning(lever=arm)[1]
        fused = ins.fuse_imu(table, off, P, windows_s=(0.2, 0.2), crossover_hz=0.1, lever_arm_m=arm)
        assert fused.tau_body == pytest.approx(plain.tau_body, abs=1e-6), arm
        assert [fused.bias[k] for k in ("ax", "ay")] == pytest.approx([plain.bias[k] for k in ("ax", "ay")], abs=1e-9)
        assert ins.fuse_imu(table, off, P, windows_s=(0.2, 0.2), crossover_hz=0.1).tau_body[1:-1] != \
            pytest.approx(plain.tau_body[1:-1], abs=1e-3), arm


def _force(t: np.ndarray, f1: np.ndarray) -> np.ndarray:
    """τ at each sample of the turning boat: M ν̇ + C(ν)ν + D ν − B f (f1 = f2, f3 = f4 = 0)."""
    u, v, r = 0.2 + 0.1 * (t - t[0]), 0.05 * (t - t[0]), 0.02 + 0.01 * (t - t[0])
    return np.column_stack([M[0] * 0.1 - M[1] * v * r + D[0] * u - 2 * f1, M[1] * 0.05 + M[0] * u * r + D[1] * v,
                            M[2] * 0.01 + (M[1] - M[0]) * u * v + D[2] * r])


def test_a_thrust_step_enters_the_force_at_its_command_instant():
    n = 61
    f1 = np.where(np.arange(n) >= 30, 3.0, 1.0)
    f1[0] = 2.0  # the first command differs as well
    table, imu = _turning(f1=f1)
    fused = ins.fuse_imu(table, imu, P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    t = table.index.to_numpy()
    held = _force(t, np.r_[f1[0], 0.5 * (f1[:-1] + f1[1:])[:-1], f1[-1]])  # τ̂_k: the mean over t_{k-1}..t_{k+1}
    # the trapezoid over the IMU samples meets each step within one IMU period: a few hundredths of a newton
    # of the 4 N step, spread by the low-pass; the samples next to the step hold the step's own spread
    away = np.r_[3:28, 32:n - 1]
    assert fused.tau_body[away] == pytest.approx(held[away], abs=0.025)
    assert fused.tau_body[away, 1:] == pytest.approx(held[away, 1:], abs=5e-3)
    assert np.abs(fused.tau_body[32:, 0] - _force(t, np.full(n, 1.0))[32:, 0]).min() > 3.9  # the step is there
    # the IMU sample at a command instant feels the new command, so the trapezoid over the period before it takes
    # half the step in M⁻¹B f: ∫ is off by ½ Δa dt_imu from that instant on (+½·(2/12)·0.02 at t = 0.1 s,
    # −½·(4/12)·0.02 at t = 3 s). The odometry's slope of that error is what the fusion reads as an offset.
    e = 0.5 * (2 / 12) * 0.02 * (t >= 0.1 - 1e-9) - 0.5 * (4 / 12) * 0.02 * (t >= 3.0 - 1e-9)
    slope = np.linalg.lstsq(np.column_stack([np.ones(n), t]), e, rcond=None)[0][1]
    assert fused.bias["ax"] == pytest.approx(slope, abs=1e-9)
    assert np.abs(fused.nu[:, 0] - table["u"].to_numpy()).max() < 3e-3


def test_the_windows_are_kept_per_axis_and_the_note_gives_the_runs_length():
    rng = np.random.default_rng(6)
    table, imu = _turning(n=67, t0=10.0)
    noisy = table.assign(u=table["u"] + rng.normal(0, 0.002, len(table)), r=table["r"] + rng.normal(0, 0.002, 67))
    tilted = imu.assign(ax=imu["ax"] + 0.2, wz=imu["wz"] + rng.normal(0, 0.002, len(imu)))
    a = ins.fuse_imu(noisy, tilted, P, windows_s=(0.2, 1.0), crossover_hz=0.1)
    b = ins.fuse_imu(noisy, tilted, P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    assert a.windows_s == (0.2, 1.0)
    assert np.array_equal(a.tau_body[:, :2], b.tau_body[:, :2])  # the yaw window leaves surge and sway alone
    assert np.abs(a.tau_body[:, 2] - b.tau_body[:, 2]).max() > 1e-3
    assert a.notes == ("the accelerometer reads an offset of (0.200, 0.000) m/s² over 7 s (a tilted mount?); it was "
                       "estimated from the odometry and removed",)  # 6.6 s from t = 10 s
    table0, imu0 = _turning(n=67)
    at0 = ins.fuse_imu(table0, imu0.assign(ax=imu0["ax"] + 0.2), P, windows_s=(0.2, 0.2), crossover_hz=0.1)
    assert "m/s² over 7 s (a tilted mount?)" in at0.notes[0]  # 6.6 s from t = 0, not 6.5 s from the second sample


def test_the_chosen_crossover_is_the_ratio_of_the_measured_noise_densities():
    rng = np.random.default_rng(9)
    n, rate = 301, 5
    t = np.round(np.arange(n) * 0.1, 9)
    ti = np.round(np.arange((n - 1) * rate + 1) * 0.1 / rate, 9)
    zero = np.zeros(n)
    table = pd.DataFrame({"u": 0.2 + 0.1 * t + rng.normal(0, 0.01, n), "v": 0.05 * t + rng.normal(0, 0.02, n),
                          "r": zero, "f1": zero + 1.0, "f2": zero + 1.0, "f3": zero, "f4": zero}, index=t)
    imu = pd.DataFrame({"wz": np.zeros(ti.size), "ax": 0.1 + rng.normal(0, 0.05, ti.size),
                        "ay": 0.05 + rng.normal(0, 0.05, ti.size)}, index=ti)
    fused = ins.fuse_imu(table, imu, P, windows_s=(0.5, 0.5))
    # no turn: g = a − M⁻¹B f is the accelerometer less a constant, whose noise is the accelerometer's
    sigma_v = ins.noise_std(table[["u", "v"]].to_numpy())
    sigma_a = ins.noise_std(imu[["ax", "ay"]].to_numpy())
    fc = [sa * math.sqrt(2 / (rate * 10)) / (sv * math.sqrt(2 / 10)) / (2 * math.pi) for sv, sa in zip(sigma_v, sigma_a)]
    assert fused.crossover_hz == pytest.approx(max(max(fc), ins.CROSSOVER_HZ[0]), rel=1e-6)
    assert max(fc) > ins.CROSSOVER_HZ[0]


def test_the_surge_sway_window_is_decided_by_the_surge_sway_force_alone():
    """The force is set just above one window's need and just below the shorter one's: a force a few per cent
    larger or smaller (the yaw moment counted in, another power, another sign) picks another window."""
    rng = np.random.default_rng(12)
    dt = 0.1
    t = np.round(np.arange(600) * dt, 9)
    h = np.column_stack([np.cumsum(rng.normal(0, 0.001, (600, 2)), axis=0), rng.normal(0, 0.004, 600)])
    g = M * np.gradient(h, t, axis=0)
    sigma = float(np.linalg.norm(ins.noise_std(np.diff(h[:, :2], axis=0)) * M[:2]))
    need = [sigma * _walk_gain(ins._samples(w, dt, 600), dt) / ins.NOISE_SHARE for w in ins.WINDOWS_S]
    k = 4  # 1.0 s
    for target in (1.02 * need[k], 0.98 * need[k - 1]):
        m, s2 = float(np.mean(g[:, 0])), float(np.mean(g[:, 0] ** 2) + np.mean(g[:, 1] ** 2))
        rest_x = -m + math.sqrt(m * m - s2 + target**2)  # mean((g_x + rest_x)² + g_y²) = target²
        rest = np.column_stack([np.full(600, rest_x), np.zeros(600), np.full(600, 0.6)])
        assert math.sqrt(np.mean((g[:, 0] + rest_x) ** 2 + g[:, 1] ** 2)) == pytest.approx(target)
        force_n = float(np.sqrt(np.mean((g[:, 2] + 0.6) ** 2)))
        assert ins._fusion_windows(h, t, dt, M, rest) == (ins.WINDOWS_S[k],
                                                          ins._choose(h[:, 2:], dt, M[2:], force_n, walk=False))
