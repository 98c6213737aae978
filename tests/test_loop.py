"""The closed-loop core: lockstep runs equal single runs, thrust gains and the table disturbance obey the physics."""

import math

import numpy as np
import pytest

from fieldkit.control import BaselineController
from fieldkit.control.base import HeldController
from fieldkit.control.registry import make_controller
from fieldkit.errors import ConfigError, SimulationError
from fieldkit.model.params import VesselParams
from fieldkit.sim import Plant, TableDisturbance, get_scenario, run_closed_loop, simulate, simulate_many
from fieldkit.sim.reference import SineReference


def test_simulate_many_equals_simulate_run_for_run():
    sc = get_scenario("paper", 1.5)
    seeds = [3, 11, 12]
    heavy = VesselParams(m22=30.0)
    params = [VesselParams(), heavy, VesselParams()]
    ctrls = [BaselineController(), BaselineController(), make_controller("mpc")]
    many = simulate_many(ctrls, sc, seeds, params=params, duration_s=15.0)
    singles = [simulate(BaselineController(), sc, seed=3, duration_s=15.0),
               simulate(BaselineController(), sc, seed=11, params=heavy, duration_s=15.0),
               simulate(make_controller("mpc"), sc, seed=12, duration_s=15.0)]
    for batched, single in zip(many, singles):
        for role in ("state", "thrust", "reference", "disturbance", "imu"):
            np.testing.assert_allclose(batched.table(role).to_numpy(), single.table(role).to_numpy(), atol=1e-9,
                                       err_msg=role)
        assert batched.meta["seed"] == single.meta["seed"]
        assert list(batched.table("controller")["status"]) == list(single.table("controller")["status"])
    assert not np.allclose(many[0].states(), many[1].states())  # seeds and parameters really differ per run


def test_simulate_many_runs_a_sweep_of_scales_in_lockstep():
    scales = [0.0, 0.7, 2.5]
    scenarios = [get_scenario("paper", s) for s in scales]
    many = simulate_many([BaselineController() for _ in scales], scenarios, [4, 4, 4], duration_s=8.0)
    for sc, rec in zip(scenarios, many):
        single = simulate(BaselineController(), sc, seed=4, duration_s=8.0)
        np.testing.assert_allclose(rec.states(), single.states(), atol=1e-9)
        np.testing.assert_allclose(rec.table("disturbance").to_numpy(), single.table("disturbance").to_numpy(),
                                   atol=1e-12)
        assert rec.meta["scale"] == sc.scale
    assert np.all(many[0].table("disturbance")[["X", "Y", "N", "uc", "vc"]].to_numpy() == 0.0)
    with pytest.raises(SimulationError, match="only in the disturbance scale"):
        simulate_many([BaselineController(), BaselineController()], [get_scenario("paper"), get_scenario("calm")],
                      [0, 1], duration_s=1.0)


def test_simulate_many_rejects_shared_controllers():
    c = BaselineController()
    with pytest.raises(SimulationError, match="one controller object per run"):
        simulate_many([c, c], get_scenario("calm"), [0, 1], duration_s=1.0)


@pytest.mark.parametrize("gain", [1.0, 1.5])
def test_thrust_gain_sets_the_steady_surge_speed(gain):
    """Steady surge under f1 = f2 = F: d11 u = g (f1 + f2) (no sway, no yaw moment)."""
    p = VesselParams()
    thrust = np.tile([2.0, 2.0, 0.0, 0.0], (400, 1))
    held = HeldController(np.arange(400) * 0.1, thrust)
    rec = simulate(held, get_scenario("calm"), duration_s=40.0, params=p, thrust_gains=(gain, gain, 1.0, 1.0))
    u = rec.state["u"].to_numpy()
    assert u[-1] == pytest.approx(gain * 4.0 / p.d11, rel=1e-6)
    assert np.abs(rec.state["psi"]).max() < 1e-12 and np.abs(rec.state["v"]).max() < 1e-12
    # the commanded thrust is what is stored
    np.testing.assert_array_equal(rec.thrust.to_numpy(), thrust)


def test_thrust_is_saturated_before_the_gain():
    """A command of 9 N saturates to f_max = 6 N; the thruster then delivers g x 6 N."""
    p = VesselParams()
    held = HeldController([0.0], [[9.0, 9.0, 0.0, 0.0]])
    rec = simulate(held, get_scenario("calm"), duration_s=40.0, params=p, thrust_gains=(0.5, 0.5, 1.0, 1.0))
    assert rec.state["u"].iloc[-1] == pytest.approx(0.5 * 12.0 / p.d11, rel=1e-6)
    assert rec.thrust["f1"].max() == 6.0


def test_bad_thrust_gains():
    with pytest.raises(ConfigError, match="thrust gains"):
        Plant(VesselParams(), (1.0, 0.0, 1.0, 1.0))
    with pytest.raises(ConfigError, match="thrust gains"):
        Plant(VesselParams(), (1.0, 1.0, 1.0))


def test_table_disturbance_acts_in_the_body_frame_of_the_simulated_heading():
    """A constant inertial force towards +y (east) on a boat heading east is pure surge: u -> Y / d11."""
    p = VesselParams()
    n = 400
    t = np.arange(n) * 0.1
    forces = np.tile([0.0, 1.5, 0.0], (n, 1))
    x0 = np.array([0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0])
    dist = TableDisturbance(t, forces, 0.01, n * 10)
    held = HeldController([0.0], [[0.0, 0.0, 0.0, 0.0]])
    trace = run_closed_loop([Plant(p)], [held], dist, SineReference(), x0, n, imu_rate_hz=None)[0]
    u, v, psi = trace.states[-1, 3], trace.states[-1, 4], trace.states[-1, 2]
    assert u == pytest.approx(1.5 / p.d11, rel=1e-6)
    assert abs(v) < 1e-9 and psi == pytest.approx(math.pi / 2, abs=1e-9)
    assert trace.states[-1, 1] > 5.0 and abs(trace.states[-1, 0]) < 1e-6  # it moved east, not north
    # the recorded disturbance row is the applied body-frame force
    np.testing.assert_allclose(trace.disturbance[-1, :3], [1.5, 0.0, 0.0], atol=1e-9)


def test_table_disturbance_is_interpolated_between_samples():
    t = np.array([0.0, 1.0])
    forces = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, -1.0]])
    dist = TableDisturbance(t, forces, 0.01, 200)
    _, tau = dist.step(50, 0.01, 0.0, 0.0, 0.0)  # t = 0.5 s, heading north: body = inertial
    assert tau[0] == pytest.approx(1.0) and tau[2] == pytest.approx(-0.5)
    _, tau = dist.step(150, 0.01, 0.0, 0.0, 0.0)  # held past the end
    assert tau[0] == pytest.approx(2.0)
    with pytest.raises(SimulationError, match="shape"):
        TableDisturbance(t, np.zeros((3, 3)), 0.01, 10)


def _by_hand(params: VesselParams, x0: np.ndarray, thrust: np.ndarray, forces: np.ndarray, substeps: int,
             dt: float) -> np.ndarray:
    """The same run stepped with the scalar model (VesselModel.step), the body-frame force turned by hand."""
    from fieldkit.model.dynamics import VesselModel

    model, x, out = VesselModel(params), x0.copy(), []
    for f in thrust:
        out.append(x.copy())
        for _ in range(substeps):
            c, s = math.cos(x[2]), math.sin(x[2])
            X, Y, N = forces
            x = model.step(x, f, dt, tau_env=(c * X + s * Y, -s * X + c * Y, N))
        x[2] = (x[2] + np.pi) % (2 * np.pi) - np.pi
    return np.array(out)


@pytest.mark.parametrize("compiled", [True, False])
def test_one_run_is_a_batch_of_one_equal_to_the_scalar_model(compiled, monkeypatch):
    """One plant core: a single run goes through the lockstep loop (compiled C, or the numpy translation
    without a compiler) and equals the scalar translation of the same model stepped by hand."""
    if not compiled:
        import fieldkit.compile.codecache as codecache
        from fieldkit.errors import CompileError

        def refuse(*args, **kwargs):
            raise CompileError("no compiler in this test")

        monkeypatch.setattr(codecache, "compile_function", refuse)
    rng = np.random.default_rng(4)
    thrust = rng.uniform(-3, 3, (40, 4))
    forces = np.array([0.4, -0.2, 0.05])
    x0 = np.array([1.0, -2.0, 0.3, 0.2, 0.0, 0.05])
    dist = TableDisturbance(np.array([0.0, 10.0]), np.tile(forces, (2, 1)), 0.01, 40 * 10)
    from fieldkit.sim.loop import HeldThrust

    trace = run_closed_loop([Plant()], HeldThrust(thrust[None]), dist, None, x0, 40, imu_rate_hz=None)[0]
    np.testing.assert_allclose(trace.states, _by_hand(VesselParams(), x0, thrust, forces, 10, 0.01),
                               rtol=0, atol=1e-11)
    assert not np.allclose(trace.states[-1], x0, atol=0.1)  # the boat moved: the comparison is not trivial
