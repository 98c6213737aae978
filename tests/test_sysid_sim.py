"""The segment simulator of the identification, the batched Monte Carlo simulator and the odometry noise."""

import numpy as np
import pytest

from fieldkit.control.excitation import ExcitationController
from fieldkit.io.writers.noise import OdomNoise, add_odometry_noise
from fieldkit.model.dynamics import VesselModel
from fieldkit.model.params import VesselParams
from fieldkit.sim import get_scenario, simulate
from fieldkit.sim.batch import simulate_excitation_batch
from fieldkit.sysid.segment_sim import FULL_NAMES, N_NUISANCE, SegmentBatch, SegmentSimulator

P_FULL = np.array([12.0, 24.0, 1.5, 6.0, 8.0, 1.35, 0.45, 0.9, 1.0, 1.0, 1.0, 1.0])


def _inputs(nseg=11, L=60, seed=0):
    rng = np.random.default_rng(seed)
    F = rng.uniform(-4, 4, (nseg, L, 4))
    H = np.full((nseg, L), 0.1)
    H[min(2, nseg - 1), L * 2 // 3:] = 0.0  # a shorter segment, padded
    H[nseg // 2 + 1] = rng.uniform(0.05, 0.15, L)  # irregular timebase
    z0 = np.column_stack([rng.uniform(-3, 3, nseg), rng.normal(0, 0.3, (nseg, 3))])
    env = np.column_stack([rng.normal(0, 0.2, (nseg, 3)), rng.normal(0, 0.05, (nseg, 2))])
    return z0, env, F, H


def test_velocity_simulation_equals_the_vessel_model_without_current():
    z0, env, F, H = _inputs()
    env[:, 3:] = 0.0
    Z = SegmentSimulator((), sensitivities=False).run(z0, env, SegmentBatch(F, H), P_FULL)
    model = VesselModel(VesselParams())
    x = np.zeros((len(z0), 6))
    x[:, 2:] = z0
    for k in range(H.shape[1]):
        x = model.step_batch(x, F[:, k], H[:, k], tau_env=env[:, :3])
        np.testing.assert_allclose(Z[:, k + 1], x[:, 2:], rtol=0, atol=1e-12)
    # a zero-length (padding) step holds the state
    np.testing.assert_array_equal(Z[2, 41:], np.repeat(Z[2, 40:41], Z.shape[1] - 41, axis=0))
    assert not np.allclose(Z[2, 40], Z[2, 30])


def test_pose_mode_matches_the_vessel_model():
    z0, env, F, H = _inputs(nseg=3, L=30)
    x0 = np.column_stack([np.zeros((3, 2)), z0])
    X = SegmentSimulator((), pose=True).run(x0, np.zeros((3, 5)), SegmentBatch(F, H), P_FULL)
    model = VesselModel(VesselParams())
    x = x0.copy()
    for k in range(H.shape[1]):
        x = model.step_batch(x, F[:, k], H[:, k])
    np.testing.assert_allclose(X[:, -1], x, atol=1e-12)


def test_current_enters_as_the_plant_does():
    # a constant inertial current, compared with the 100 Hz plant holding nu_c per plant step
    z0, env, F, H = _inputs(nseg=4, L=50, seed=3)
    H[:] = 0.1
    Z = SegmentSimulator((), sensitivities=False).run(z0, env, SegmentBatch(F, H), P_FULL)
    model = VesselModel(VesselParams())
    x = np.zeros((4, 6))
    x[:, 2:] = z0
    for k in range(H.shape[1]):
        for _ in range(10):
            psi = x[:, 2]
            nu_c = np.column_stack([env[:, 3] * np.cos(psi) + env[:, 4] * np.sin(psi),
                                    -env[:, 3] * np.sin(psi) + env[:, 4] * np.cos(psi), np.zeros(4)])
            x = model.step_batch(x, F[:, k], 0.01, nu_c=nu_c, tau_env=env[:, :3])
    np.testing.assert_allclose(Z[:, -1, 1:], x[:, 3:], atol=2e-4)


def test_sensitivities_match_finite_differences():
    z0, env, F, H = _inputs(nseg=5, L=40, seed=1)
    free = (0, 1, 2, 3, 4, 5, 6, 7, 9, 10, 11)
    sim = SegmentSimulator(free)
    batch = SegmentBatch(F, H)
    Z, S = sim.run(z0, env, batch, P_FULL)
    assert S.shape == (5, 41, N_NUISANCE + len(free), 4)
    eps = 1e-6
    for col in range(S.shape[2]):
        z2, e2, p2 = z0.copy(), env.copy(), P_FULL.copy()
        if col < 3:
            z2[:, 1 + col] += eps
        elif col < N_NUISANCE:
            e2[:, col - 3] += eps
        else:
            p2[free[col - N_NUISANCE]] += eps
        fd = (sim.run(z2, e2, batch, p2)[0] - Z) / eps
        scale = max(1.0, np.abs(S[:, :, col]).max())
        assert np.abs(fd - S[:, :, col]).max() < 1e-4 * scale, FULL_NAMES[free[col - N_NUISANCE]] if col >= 8 else col


def test_batched_excitation_runs_equal_the_scalar_simulator():
    recs = simulate_excitation_batch([4, 9], scale=0.5, duration_s=20.0)
    for seed, batched in zip([4, 9], recs):
        scalar = simulate(ExcitationController(20.0, seed=seed), get_scenario("excitation", 0.5), duration_s=20.0,
                          seed=seed)
        for role in ("state", "thrust", "disturbance"):
            np.testing.assert_allclose(batched.table(role).to_numpy(), scalar.table(role).to_numpy(), atol=1e-9)
        assert batched.meta["seed"] == seed


def test_batched_runs_take_one_truth_per_run():
    heavy = VesselParams(m11=18.0, d11=9.0)
    a, b = simulate_excitation_batch([3, 3], scale=0.0, duration_s=10.0, params=[VesselParams(), heavy])
    np.testing.assert_array_equal(a.table("thrust").to_numpy(), b.table("thrust").to_numpy())
    assert not np.allclose(a.table("state")["u"], b.table("state")["u"])
    with pytest.raises(Exception, match="parameter sets"):
        simulate_excitation_batch([1, 2], duration_s=1.0, params=[heavy])


def test_odometry_noise_is_seeded_and_has_the_stated_spread():
    rec = simulate(ExcitationController(120.0, seed=2), get_scenario("calm"), duration_s=120.0, seed=2)
    noise = OdomNoise()
    a, b, c = add_odometry_noise(rec, 5), add_odometry_noise(rec, 5), add_odometry_noise(rec, 6)
    np.testing.assert_array_equal(a.table("state").to_numpy(), b.table("state").to_numpy())
    assert not np.allclose(a.table("state")["u"], c.table("state")["u"])
    d = a.table("state") - rec.table("state")
    assert abs(d["u"].std() / noise.velocity_std_mps - 1) < 0.1
    assert abs(d["r"].std() / noise.yaw_rate_std_rads - 1) < 0.1
    assert np.all(np.abs(a.table("state")["psi"]) <= np.pi)
    # position: white + random walk, so the error grows but stays at the cm level over two minutes
    assert 0.01 < np.abs(d["x"]).mean() < 0.2
    assert a.meta["odom_noise"]["seed"] == 5
    np.testing.assert_array_equal(a.table("thrust").to_numpy(), rec.table("thrust").to_numpy())
