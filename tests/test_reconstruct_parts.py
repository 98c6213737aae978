"""The odometry reconstruction τ̂ = M ν̇ + C(ν)ν + D ν − B f on tables whose answer is known by hand (fast).

The paper's boat (DESIGN §3) written out: m = (12, 24, 1.5), d = (6, 8, 1.35),
thrusters at a_d = 0.45 (f1, f2 surge pair) and b_d = 0.9 (f3, f4 sway pair):
B f = (f1 + f2, f3 + f4, a_d/2 (f1 − f2) + b_d/2 (f3 − f4)); C(ν)ν =
(−m22 v r, m11 u r, (m22 − m11) u v). Velocities constant or linear in time are
reproduced exactly by the Savitzky–Golay filter, so the expected τ̂ is exact.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from fieldkit.errors import RecordingError
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.replay import reconstruct as rc

M11, M22, M33, D11, D22, D33, A_D, B_D = 12.0, 24.0, 1.5, 6.0, 8.0, 1.35, 0.45, 0.90
DT = 0.1


def _table(n: int = 60, *, u: object = 0.0, v: object = 0.0, r: object = 0.0, psi: object = 0.0,
           f: tuple[object, object, object, object] = (0.0, 0.0, 0.0, 0.0)) -> pd.DataFrame:
    t = np.round(np.arange(n) * DT, 9)
    cols = {"x": t, "y": np.zeros(n), "psi": psi, "u": u, "v": v, "r": r,
            "f1": f[0], "f2": f[1], "f3": f[2], "f4": f[3]}
    return pd.DataFrame({k: np.broadcast_to(np.asarray(c, float), (n,)) for k, c in cols.items()},
                        index=pd.Index(t, name="t_s"))


def _tau(tab: pd.DataFrame, **kw: object) -> pd.DataFrame:
    kw.setdefault("window_s", 1.0)
    return rc.reconstruct_disturbance(Recording({}), VesselParams(), table=tab, use_imu=False, **kw)


def test_steady_motion_gives_damping_and_coriolis_minus_thrust():
    tau = _tau(_table(u=0.5, v=0.1, f=(2.0, 0.0, 1.0, 0.0)))
    # X: d11 u − (f1 + f2) = 3 − 2; Y: d22 v − (f3 + f4) = 0.8 − 1; N: (m22 − m11) u v − (a/2·2 + b/2·1) = 0.6 − 0.9
    expected = [D11 * 0.5 - 2.0, D22 * 0.1 - 1.0, (M22 - M11) * 0.5 * 0.1 - (A_D / 2 * 2.0 + B_D / 2 * 1.0)]
    assert tau[["X", "Y", "N"]].to_numpy() == pytest.approx(np.tile(expected, (60, 1)), abs=1e-9)
    assert list(tau.columns) == ["X", "Y", "N"] and tau.index.name == "t_s"
    assert tau.attrs == {"method": "odometry", "window_s": 1.0, "imu_note": "IMU not used"}


def test_a_turning_boat_feels_the_coriolis_terms():
    tau = _tau(_table(u=0.4, v=0.2, r=0.3))
    expected = [D11 * 0.4 - M22 * 0.2 * 0.3, D22 * 0.2 + M11 * 0.4 * 0.3, D33 * 0.3 + (M22 - M11) * 0.4 * 0.2]
    # heading 0 throughout (the table's psi): body and inertial frames coincide
    assert tau.iloc[30].to_numpy() == pytest.approx(expected, abs=1e-9)


def test_the_body_force_is_stored_in_the_inertial_frame_of_the_heading():
    body = np.array([D11 * 0.5 - 2.0, D22 * 0.1 - 1.0])  # (1, -0.2) N as above
    for psi in (math.pi / 2, -math.pi / 2 + 0.3, 3.0):
        tau = _tau(_table(u=0.5, v=0.1, psi=psi, f=(1.0, 1.0, 1.0, 0.0)))
        c, s = math.cos(psi), math.sin(psi)
        assert tau[["X", "Y"]].to_numpy()[20] == pytest.approx([c * body[0] - s * body[1], s * body[0] + c * body[1]])
        assert tau["N"].iloc[20] == pytest.approx((M22 - M11) * 0.05 - (A_D / 2 * (1.0 - 1.0) + B_D / 2 * (1.0 - 0.0)))


def test_an_acceleration_takes_the_mass():
    t = np.round(np.arange(60) * DT, 9)
    tau = _tau(_table(u=0.2 + 0.1 * t, v=-0.05 * t))
    # X: m11 u̇ + d11 u; Y: m22 v̇ + d22 v; N: (m22 − m11) u v
    assert tau["X"].to_numpy() == pytest.approx(M11 * 0.1 + D11 * (0.2 + 0.1 * t), abs=1e-9)
    assert tau["Y"].to_numpy() == pytest.approx(M22 * -0.05 + D22 * -0.05 * t, abs=1e-9)
    assert tau["N"].to_numpy() == pytest.approx((M22 - M11) * (0.2 + 0.1 * t) * (-0.05 * t), abs=1e-9)


def test_a_command_acts_over_the_period_after_it_so_the_sample_sees_the_mean_of_two():
    t = np.round(np.arange(60) * DT, 9)
    ramp = 1.0 * t  # N, a thrust ramp: f_k acts over [t_k, t_k + dt), its mean at t_k is f(t_k − dt/2)
    tau = _tau(_table(f=(ramp, ramp, 0.0, 0.0)))
    inner = slice(10, 50)  # away from the kink of the first row, which has no earlier command
    assert tau["X"].to_numpy()[inner] == pytest.approx(-2.0 * (t[inner] - DT / 2), abs=1e-9)


def test_thrust_gains_scale_the_commands():
    plain = _tau(_table(f=(2.0, 0.0, 1.0, 0.0)))
    gained = rc.reconstruct_disturbance(Recording({}), VesselParams(), (2.0, 1.0, 1.0, 1.0),
                                        table=_table(f=(1.0, 0.0, 1.0, 0.0)), use_imu=False, window_s=1.0)
    assert gained.to_numpy() == pytest.approx(plain.to_numpy())
    assert gained["X"].iloc[0] == pytest.approx(-2.0)


def test_other_parameters_change_the_answer():
    p = VesselParams(m11=20.0, d11=2.0, d22=4.0)
    t = np.round(np.arange(60) * DT, 9)
    tau = rc.reconstruct_disturbance(Recording({}), p, table=_table(u=0.1 * t, v=0.3), use_imu=False, window_s=1.0)
    assert tau["X"].to_numpy() == pytest.approx(20.0 * 0.1 + 2.0 * 0.1 * t, abs=1e-9)
    assert tau["Y"].to_numpy() == pytest.approx(np.full(60, 4.0 * 0.3), abs=1e-9)
    assert tau["N"].to_numpy() == pytest.approx((M22 - 20.0) * 0.1 * t * 0.3, abs=1e-9)


def test_window_and_order_are_checked():
    tab = _table()
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(RecordingError, match="smoothing window must be > 0 s and polyorder >= 1"):
            _tau(tab, window_s=bad)
    with pytest.raises(RecordingError, match="got 1.0, 0"):
        _tau(tab, polyorder=0)
    assert _tau(_table(u=0.5), polyorder=1)["X"].to_numpy() == pytest.approx(np.full(60, D11 * 0.5))  # a line fit
    assert _tau(tab, window_s=(0.7, 3.0)).attrs["window_s"] == 0.7  # without an IMU a pair's first entry
    with pytest.raises(RecordingError, match=r"too short \(60 samples\) for a 7.0 s smoothing window"):
        _tau(tab, window_s=7.0)


def test_the_window_is_odd_and_long_enough_for_its_polynomial():
    assert rc._window(100, 0.1, 1.0, 3) == 11      # 10 samples, made odd
    assert rc._window(100, 0.1, 1.2, 3) == 13
    assert rc._window(100, 0.1, 0.2, 3) == 5       # at least polyorder + 2, odd
    assert rc._window(100, 0.1, 0.2, 2) == 5       # polyorder + 2 = 4 is even: + 3
    assert rc._window(100, 0.1, 0.2, 4) == 7
    assert rc._window(100, 0.1, 0.1, 1) == 3
    assert rc._window(11, 0.1, 1.0, 3) == 11       # exactly the samples there are
    with pytest.raises(RecordingError, match=r"too short \(10 samples\) for a 1.0 s"):
        rc._window(10, 0.1, 1.0, 3)
    assert rc._window(10, 0.1, 1.0, 3, strict=False) == 9   # not strict: the longest odd window that fits
    assert rc._window(9, 0.1, 1.0, 3, strict=False) == 9


def test_the_noise_of_the_velocities_is_estimated_from_the_data():
    rng = np.random.default_rng(4)
    t = np.arange(3000) * DT
    tab = _table(3000, u=0.5 + 0.2 * np.sin(0.3 * t) + rng.normal(0, 0.01, 3000), v=rng.normal(0, 0.002, 3000),
                 r=0.1 * np.cos(0.2 * t))
    sigma = rc.velocity_noise(tab)
    assert sigma[0] == pytest.approx(0.01, rel=0.1)
    assert sigma[1] == pytest.approx(0.002, rel=0.1)
    assert sigma[2] < 1e-4


def test_the_window_is_the_shortest_whose_noise_stays_within_its_share():
    from scipy.signal import savgol_coeffs

    t = np.round(np.arange(600) * DT, 9)
    assert rc.choose_window(_table(600, u=0.5, f=(1.0, 1.0, 0.0, 0.0))) == rc.WINDOWS_S[0]  # clean: the shortest
    assert rc.choose_window(_table(600)) == rc.WINDOWS_S[0]  # no noise at all passes even with no force
    rng = np.random.default_rng(1)
    quiet = _table(600, u=rng.normal(0, 1e-4, 600), v=rng.normal(0, 1e-4, 600))
    assert rc.choose_window(quiet) == rc.WINDOWS_S[-1]  # noise and no force: nothing passes, the longest
    # 5 mm/s of noise on a 3 N force: the first window whose differentiator noise is ≤ 15 % of it
    noisy = _table(600, u=0.5 + rng.normal(0, 0.005, 600), v=rng.normal(0, 0.005, 600), f=(0.0, 0.0, 0.0, 0.0))
    sigma = rc.velocity_noise(noisy)
    force = D11 * 0.5

    def passes(window: float) -> bool:
        w = int(round(window / DT)) | 1
        c = float(np.linalg.norm(savgol_coeffs(w, 3, deriv=1, delta=DT)))
        return math.hypot(M11 * sigma[0] * c, M22 * sigma[1] * c) <= rc.NOISE_SHARE * force

    expected = next(w for w in rc.WINDOWS_S if passes(w))
    assert expected not in (rc.WINDOWS_S[0], rc.WINDOWS_S[-1])
    assert rc.choose_window(noisy) == expected
    assert _tau(noisy, window_s=None).attrs["window_s"] == expected
    assert t[-1] > 59


def test_a_short_noisy_run_gets_the_longest_window_it_holds_not_a_refusal():
    """25 samples (2.4 s) of noise and no force: nothing passes the noise test, and the longest window of
    :data:`WINDOWS_S` (4 s) does not fit: the choice is the longest that fits (2 s = 21 samples), not an error
    about a 3 s window the user never asked for; a run shorter than every window gets its own length."""
    rng = np.random.default_rng(2)
    short = _table(25, u=rng.normal(0, 1e-4, 25), v=rng.normal(0, 1e-4, 25))
    assert rc.choose_window(short) == 2.0
    assert _tau(short, window_s=None).attrs["window_s"] == 2.0
    tiny = _table(4, u=rng.normal(0, 1e-4, 4))  # 0.3 s: shorter than the 0.5 s window
    assert rc.choose_window(tiny) == pytest.approx(3 * DT)
    with pytest.raises(RecordingError, match="too short"):  # fewer samples than the polynomial needs
        _tau(tiny, window_s=None)


def test_the_logged_table_needs_thrust_and_ten_samples():
    t = np.round(np.arange(30) * DT, 9)
    st = pd.DataFrame({"x": t, "y": 0 * t, "psi": 0 * t, "u": 1 + 0 * t, "v": 0 * t, "r": 0 * t},
                      index=pd.Index(t, name="t_s"))
    with pytest.raises(RecordingError, match=r"^the recording has no thrust table: the replay needs the commanded "
                                             r"thrust \(map the thrust topic\)$"):
        rc.logged_table(Recording({"state": st}))
    with pytest.raises(RecordingError, match="no thrust table"):
        rc.reconstruct_disturbance(Recording({"state": st}))
    thrust = pd.DataFrame({c: np.ones(9) for c in ("f1", "f2", "f3", "f4")}, index=pd.Index(t[:9], name="t_s"))
    with pytest.raises(RecordingError, match="only 9 samples have both state and thrust; .* at least 10"):
        rc.logged_table(Recording({"state": st.iloc[:9], "thrust": thrust}))
    ten = pd.DataFrame({c: np.ones(10) for c in ("f1", "f2", "f3", "f4")}, index=pd.Index(t[5:15], name="t_s"))
    tab = rc.logged_table(Recording({"state": st, "thrust": ten}))
    assert tab.index[0] == pytest.approx(0.5) and len(tab) >= 10  # starts at the first sample with both
    exactly = rc.logged_table(Recording({"state": st.iloc[:10], "thrust": ten.set_axis(t[:10])}))
    assert len(exactly) == 10  # ten samples are enough
    # the state ends at 2.0 s, the thrust goes on: the table ends with the last sample that has both
    thrust = pd.DataFrame({c: np.ones(30) for c in ("f1", "f2", "f3", "f4")}, index=pd.Index(t, name="t_s"))
    ends = rc.logged_table(Recording({"state": st.iloc[:21], "thrust": thrust}))
    assert ends.index[-1] == pytest.approx(2.0) and not ends.isna().any().any()
    slow = rc.logged_table(Recording({"state": st, "thrust": thrust}), rate_hz=5.0)
    assert np.diff(slow.index.to_numpy()) == pytest.approx(np.full(len(slow) - 1, 0.2))


def test_a_hole_across_the_heading_wrap_is_bridged_on_the_circle():
    n = 60
    t = np.round(np.arange(n) * DT, 9)
    heading = 2.5 + 0.1 * np.arange(n)  # turns through ±π at t ≈ 0.64 s
    wrapped = (heading + math.pi) % (2 * math.pi) - math.pi
    st = pd.DataFrame({"x": t, "y": 0 * t, "psi": wrapped, "u": 1 + t, "v": 0 * t, "r": np.full(n, 1.0)},
                      index=pd.Index(t, name="t_s"))
    hole = (t > 0.45) & (t < 1.25)
    thrust = pd.DataFrame({c: np.ones(n) for c in ("f1", "f2", "f3", "f4")}, index=pd.Index(t, name="t_s"))
    tab = rc.logged_table(Recording({"state": st[~hole], "thrust": thrust}))
    assert len(tab) == n and not tab[["psi", "u"]].isna().any().any()
    assert np.cos(tab["psi"]).to_numpy() == pytest.approx(np.cos(heading), abs=1e-9)
    assert np.sin(tab["psi"]).to_numpy() == pytest.approx(np.sin(heading), abs=1e-9)
    assert (np.abs(tab["psi"]) <= math.pi).all()
    assert tab["u"].to_numpy() == pytest.approx(1 + t)


def _disturbed(tab: pd.DataFrame, X: float, Y: float, N: float, uc: float, vc: float) -> Recording:
    n = len(tab)
    dist = pd.DataFrame({"X": np.full(n, X), "Y": np.full(n, Y), "N": np.full(n, N), "uc": np.full(n, uc),
                         "vc": np.full(n, vc)}, index=tab.index)
    return Recording({"disturbance": dist})


def test_the_truth_of_still_water_is_the_body_force_turned_to_the_inertial_frame():
    tab = _table(u=0.3, psi=math.pi / 2)
    truth = rc.equivalent_truth(_disturbed(tab, 1.0, 0.5, 0.2, 0.0, 0.0), VesselParams(), tab)
    assert truth == pytest.approx(np.tile([-0.5, 1.0, 0.2], (60, 1)))


def test_the_truth_lumps_a_current_in_as_its_damping_and_coriolis_share():
    tab = _table(u=0.5)  # heading 0, no sway, no turn
    truth = rc.equivalent_truth(_disturbed(tab, 1.0, 0.0, 0.0, 0.1, -0.2), VesselParams(), tab)
    # ν_c = (0.1, −0.2, 0); τ_eq = τ + D ν_c + C(ν)ν − C(ν − ν_c)(ν − ν_c), C(ν)ν = (0, 0, (m22 − m11) u v)
    n_eq = (M22 - M11) * 0.5 * 0.0 - (M22 - M11) * (0.5 - 0.1) * (0.0 + 0.2)
    assert truth[10] == pytest.approx([1.0 + D11 * 0.1, D22 * -0.2, n_eq])
    turned = _table(u=0.5, psi=math.pi / 2)  # the current is inertial: heading east, north current is −sway
    truth = rc.equivalent_truth(_disturbed(turned, 0.0, 0.0, 0.0, 0.1, 0.0), VesselParams(), turned)
    body = np.array([0.0, D22 * -0.1])
    assert truth[10][:2] == pytest.approx([-body[1], body[0]])
    assert truth[10][2] == pytest.approx(-(M22 - M11) * 0.5 * 0.1)


def test_the_truth_is_the_mean_of_the_two_control_periods_around_a_sample():
    tab = _table(5)
    t = tab.index.to_numpy()
    dist = pd.DataFrame({"X": 10 * t, "Y": 0 * t, "N": 0 * t, "uc": 0 * t, "vc": 0 * t}, index=tab.index)
    truth = rc.equivalent_truth(Recording({"disturbance": dist}), VesselParams(), tab)
    assert truth[:, 0] == pytest.approx([0.0, 0.5, 1.5, 2.5, 3.5])


def test_no_truth_without_a_full_finite_disturbance_table():
    tab = _table(5)
    p = VesselParams()
    assert rc.equivalent_truth(Recording({}), p, tab) is None
    good = {"X": np.zeros(5), "Y": np.zeros(5), "N": np.zeros(5), "uc": np.zeros(5), "vc": np.zeros(5)}
    no_current = pd.DataFrame({k: v for k, v in good.items() if k != "vc"}, index=tab.index)
    assert rc.equivalent_truth(Recording({"disturbance": no_current}), p, tab) is None
    one = pd.DataFrame({k: v[:1] for k, v in good.items()}, index=tab.index[:1])
    assert rc.equivalent_truth(Recording({"disturbance": one}), p, tab) is None
    two = pd.DataFrame({k: v[:2] for k, v in good.items()}, index=tab.index[:2])
    assert rc.equivalent_truth(Recording({"disturbance": two}), p, tab) is not None
    nan = pd.DataFrame(dict(good, X=np.r_[0.0, np.nan, 0, 0, 0]), index=tab.index)
    assert rc.equivalent_truth(Recording({"disturbance": nan}), p, tab) is None
    tau = rc.reconstruct_disturbance(Recording({"disturbance": pd.DataFrame(good, index=tab.index)}), p,
                                     table=_table(), use_imu=False, window_s=1.0)
    assert list(tau.columns) == ["X", "Y", "N", "X_true", "Y_true", "N_true"]


def test_the_rms_error_against_the_truth_absolute_and_relative():
    truth = np.array([[3.0, 0.0, 1.0], [-3.0, 4.0, -1.0], [3.0, -4.0, 1.0], [-3.0, 0.0, -1.0]])
    err = np.array([[1.0, -2.0, 0.5]] * 4)
    tau = pd.DataFrame(np.hstack([truth + err, truth]), columns=["X", "Y", "N", "X_true", "Y_true", "N_true"])
    rms = rc.disturbance_rms_error(tau)
    true_xy = math.sqrt((9 + 25 + 25 + 9) / 4)
    assert rms == pytest.approx({"X_n": 1.0, "Y_n": 2.0, "N_nm": 0.5, "force_rel": math.sqrt(5) / true_xy,
                                 "X_rel": 1.0 / 3.0, "Y_rel": 2.0 / math.sqrt(8), "N_rel": 0.5})
    assert rc.disturbance_rms_error(tau[["X", "Y", "N"]]) is None
    zero = pd.DataFrame(np.hstack([err, 0 * truth]), columns=tau.columns)
    assert rc.disturbance_rms_error(zero)["N_rel"] == pytest.approx(0.5 / 1e-12)


def test_without_a_usable_imu_the_note_says_why():
    tab = _table(u=0.5)
    t = tab.index.to_numpy()
    assert rc.reconstruct_disturbance(Recording({}), table=tab, window_s=1.0).attrs["imu_note"] == \
        "no IMU in the recording"
    imu = pd.DataFrame({"wz": 0 * t, "ax": 0 * t}, index=tab.index)
    note = rc.reconstruct_disturbance(Recording({"imu": imu}), table=tab, window_s=1.0).attrs["imu_note"]
    assert note == "the IMU table lacks wz, ax or ay"


def _criterion_window(tab: pd.DataFrame, p: VesselParams) -> float:
    """The docstring's rule written out: the first window whose M σ ‖c‖ is within NOISE_SHARE of the RMS of (X, Y)."""
    from scipy.signal import savgol_coeffs

    sigma = rc.velocity_noise(tab)
    for window in rc.WINDOWS_S:
        w = min(int(round(window / DT)) | 1, len(tab) if len(tab) % 2 else len(tab) - 1)
        c = float(np.linalg.norm(savgol_coeffs(w, 3, deriv=1, delta=DT)))
        tau = rc.reconstruct_disturbance(Recording({}), p, table=tab, use_imu=False, window_s=window)
        force = math.sqrt(float(np.mean(tau["X"] ** 2 + tau["Y"] ** 2)))
        if math.hypot(p.m11 * sigma[0] * c, p.m22 * sigma[1] * c) <= rc.NOISE_SHARE * force:
            return window
    return rc.WINDOWS_S[-1]


def test_the_window_follows_the_size_of_the_whole_horizontal_force_of_the_boat_given():
    rng = np.random.default_rng(11)
    # 1.8 cm/s of noise on a boat pushed 3 N in surge and 4 N in sway (|F| = 5 N)
    tab = _table(600, u=0.5 + rng.normal(0, 0.018, 600), v=0.5 + rng.normal(0, 0.018, 600))
    assert rc.choose_window(tab) == _criterion_window(tab, VesselParams()) == 1.5
    stiff = VesselParams(d11=24.0, d22=32.0)  # four times the damping: four times the force, a shorter window
    assert rc.choose_window(tab, stiff) == _criterion_window(tab, stiff) == 0.7
    # without a window the reconstruction chooses it for the boat it is given
    assert rc.reconstruct_disturbance(Recording({}), stiff, table=tab, use_imu=False).attrs["window_s"] == 0.7



def _imu_run(start: float = 0.0, stop: float = 6.0) -> Recording:
    """u = 0.2 + 0.1 t, v = 0.05 t, r = 0.02 (ψ = 0.02 t), f = (1, 1, 0, 0); the IMU exact at 50 Hz over [start, stop]."""
    t = np.round(np.arange(61) * DT, 9)
    ti = np.round(np.arange(301) * 0.02, 9)
    ti = ti[(ti >= start - 1e-9) & (ti <= stop + 1e-9)]
    tab = _table(61, u=0.2 + 0.1 * t, v=0.05 * t, r=0.02, psi=0.02 * t, f=(1.0, 1.0, 0.0, 0.0))
    state = tab[["x", "y", "psi", "u", "v", "r"]]
    thrust = tab[["f1", "f2", "f3", "f4"]]
    imu = pd.DataFrame({"wz": np.full(ti.size, 0.02), "ax": 0.1 - 0.02 * 0.05 * ti, "ay": 0.05 + 0.02 * (0.2 + 0.1 * ti)},
                       index=pd.Index(ti, name="t_s"))
    return Recording({"state": state, "thrust": thrust, "imu": imu})


def test_with_an_imu_the_fused_force_is_the_motions_turned_to_the_inertial_frame():
    rec = _imu_run()
    tau = rc.reconstruct_disturbance(rec, window_s=(0.2, 0.4))
    t = tau.index.to_numpy()
    u, v, r = 0.2 + 0.1 * t, 0.05 * t, 0.02
    body = np.column_stack([M11 * 0.1 - M22 * v * r + D11 * u - 2.0, M22 * 0.05 + M11 * u * r + D22 * v,
                            (M22 - M11) * u * v + D33 * r])
    c, s = np.cos(0.02 * t), np.sin(0.02 * t)
    inertial = np.column_stack([c * body[:, 0] - s * body[:, 1], s * body[:, 0] + c * body[:, 1], body[:, 2]])
    assert tau[["X", "Y", "N"]].to_numpy()[2:-2] == pytest.approx(inertial[2:-2], abs=5e-3)
    assert tau.attrs["method"] == "imu+odometry" and tau.attrs["window_s"] == (0.2, 0.4)
    assert tau.attrs["imu_rate_hz"] == pytest.approx(50.0) and tau.attrs["imu_note"] == ""
    assert set(tau.attrs) == {"method", "window_s", "crossover_hz", "imu_rate_hz", "imu_bias", "imu_note"}
    assert rc.reconstruct_disturbance(rec, window_s=0.4).attrs["window_s"] == (0.4, 0.4)  # one window for both
    assert rc.reconstruct_disturbance(rec, use_imu=False, window_s=1.0).attrs["method"] == "odometry"
    gained = rc.reconstruct_disturbance(rec, thrust_gains=(2.0, 2.0, 1.0, 1.0), window_s=(0.2, 0.4))
    assert (gained["X"] - tau["X"]).to_numpy()[2:-2] == pytest.approx(-2.0 * np.cos(0.02 * t[2:-2]), abs=5e-3)
    arm = rc.reconstruct_disturbance(rec, window_s=(0.2, 0.4), lever_arm_m=(1.0, 0.0))
    # told the IMU sits 1 m forward, the fusion adds r² · 1 m to its reading: the odometry then sees that as an offset
    assert arm.attrs["imu_bias"]["ax"] - tau.attrs["imu_bias"]["ax"] == pytest.approx(0.02**2, abs=1e-6)


def test_an_imu_that_starts_or_stops_more_than_half_a_second_off_the_run_is_not_used():
    late = rc.reconstruct_disturbance(_imu_run(start=0.56), window_s=1.0)
    assert late.attrs["method"] == "odometry"
    assert late.attrs["imu_note"] == "the IMU has a hole of 0.56 s (the fusion bridges at most 0.5 s)"
    early = rc.reconstruct_disturbance(_imu_run(stop=5.44), window_s=1.0)
    assert early.attrs["imu_note"] == "the IMU has a hole of 0.56 s (the fusion bridges at most 0.5 s)"
    assert rc.reconstruct_disturbance(_imu_run(start=0.48, stop=5.52), window_s=1.0).attrs["method"] == "imu+odometry"


def test_the_truth_columns_hold_the_equivalent_truth():
    tab = _table(u=0.3, psi=0.4)
    rec = _disturbed(tab, 1.0, -0.5, 0.2, 0.05, 0.1)
    tau = rc.reconstruct_disturbance(rec, table=tab, use_imu=False, window_s=1.0)
    assert tau[["X_true", "Y_true", "N_true"]].to_numpy() == pytest.approx(rc.equivalent_truth(rec, VesselParams(), tab))


def test_with_an_imu_the_truth_and_a_disagreement_are_reported():
    rec = _imu_run()
    tab = rc.logged_table(rec)
    n = len(tab)
    dist = pd.DataFrame({"X": np.full(n, 1.0), "Y": np.zeros(n), "N": np.zeros(n), "uc": np.full(n, 0.1),
                         "vc": np.zeros(n)}, index=tab.index)
    with_truth = Recording({**rec.tables, "disturbance": dist})
    p = VesselParams(d11=7.0)
    tau = rc.reconstruct_disturbance(with_truth, p, window_s=(0.2, 0.4))
    assert tau.attrs["method"] == "imu+odometry"
    assert tau[["X_true", "Y_true", "N_true"]].to_numpy() == pytest.approx(rc.equivalent_truth(with_truth, p, tab))
    imu = rec.table("imu")
    shaken = imu.assign(ay=imu["ay"] + 0.5 * np.sin(2 * np.pi * 2.0 * imu.index.to_numpy()))
    rng = np.random.default_rng(8)
    st = rec.table("state")
    noisy = st.assign(u=st["u"] + rng.normal(0, 0.002, len(st)), v=st["v"] + rng.normal(0, 0.002, len(st)))
    refused = rc.reconstruct_disturbance(Recording({**rec.tables, "state": noisy, "imu": shaken}), window_s=1.0)
    assert refused.attrs["method"] == "odometry"
    assert refused.attrs["imu_note"].startswith("the IMU disagrees with the odometry in sway")


def test_the_truth_of_a_turning_boat_in_a_current_written_out():
    u, v, r, psi, uc, vc = 0.5, 0.1, 0.05, 0.4, 0.1, 0.2
    tab = _table(u=u, v=v, r=r, psi=psi)
    truth = rc.equivalent_truth(_disturbed(tab, 1.0, -0.5, 0.2, uc, vc), VesselParams(), tab)

    def c_nu(a: float, b: float, w: float) -> np.ndarray:  # C(ν)ν of DESIGN §3
        return np.array([-M22 * b * w, M11 * a * w, (M22 - M11) * a * b])

    c, s = math.cos(psi), math.sin(psi)
    ucb, vcb = c * uc + s * vc, -s * uc + c * vc  # the inertial current in the body frame
    body = np.array([1.0, -0.5, 0.2]) + np.array([D11 * ucb, D22 * vcb, 0.0]) + c_nu(u, v, r) - c_nu(u - ucb, v - vcb, r)
    assert truth[10] == pytest.approx([c * body[0] - s * body[1], s * body[0] + c * body[1], body[2]])


def test_the_relative_rms_error_of_a_small_truth():
    truth = np.array([[0.3, 0.0, 0.1], [-0.3, 0.4, -0.1]])
    tau = pd.DataFrame(np.hstack([truth + 0.1, truth]), columns=["X", "Y", "N", "X_true", "Y_true", "N_true"])
    rms = rc.disturbance_rms_error(tau)
    assert rms["force_rel"] == pytest.approx(math.sqrt(0.02) / math.sqrt((0.09 + 0.25) / 2))
    assert rms["N_rel"] == pytest.approx(1.0)
