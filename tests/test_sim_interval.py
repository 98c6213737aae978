"""The compiled control intervals (plants + disturbance process, or plants + disturbance tables, in C) against the
numpy reference.

Tolerance: states, disturbance and IMU tables agree to 1e-9 (absolute, SI units) with the numpy path; they
differ only in the last bits of cos/sin/atan2 (libm against numpy). A run alone and the same run in a batch
take the same C path and agree bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from fieldkit.control import BaselineController
from fieldkit.errors import ConfigError, SimulationError
from fieldkit.model.params import VesselParams
from fieldkit.sim import TableDisturbance, get_scenario
from fieldkit.sim.disturbances import CurrentSettings, DisturbanceProcess, WaveSettings, WindSettings
from fieldkit.sim.interval import CompiledInterval, NumpyInterval, make_interval
from fieldkit.sim.loop import GeneratedDisturbance, HeldThrust, Plant, run_closed_loop

TOL = 1e-9
SCALES = [0.0, 0.4, 1.0, 1.8, 2.5]
SEEDS = [21, 22, 23, 24, 25]
PLANTS = [Plant(VesselParams(m11=10.0 + j, d11=5.0 + 0.5 * j, m33=1.2 + 0.1 * j),
                (1.0, 0.9 + 0.05 * j, 1.0, 1.0)) for j in range(5)]


def _water(scales=SCALES, seeds=SEEDS, **kw):
    parts = dict(waves=WaveSettings(), wind=WindSettings(), current=CurrentSettings()) | kw
    return GeneratedDisturbance(DisturbanceProcess(parts["waves"], parts["wind"], parts["current"], scales, seeds))


def _held(n, runs=5, seed=1):
    return HeldThrust(np.random.default_rng(seed).uniform(-4.0, 6.0, (runs, n, 4)))


def _assert_close(a, b, tol=TOL):
    for ta, tb in zip(a, b):
        np.testing.assert_allclose(ta.states, tb.states, rtol=0, atol=tol)
        np.testing.assert_allclose(ta.disturbance, tb.disturbance, rtol=0, atol=tol)
        if ta.imu is not None:
            np.testing.assert_allclose(ta.imu, tb.imu, rtol=0, atol=tol)


def test_a_block_draw_is_the_sequence_of_draws():
    """What the compiled path relies on: numpy's Generator gives the same numbers drawn in blocks or one by one."""
    block = np.random.default_rng(7).standard_normal((250, 5))
    rng = np.random.default_rng(7)
    one_by_one = np.array([rng.standard_normal(5) for _ in range(250)])
    assert np.array_equal(block, one_by_one)
    # and the process hands out, in blocks that cross its 4096-row refill, the rows its step would draw
    a, b = get_scenario("paper", 1.0).disturbance([5, 6]), get_scenario("paper", 1.0).disturbance([5, 6])
    rows = np.stack([a._draw() for _ in range(4100)])  # (4100, 5, 2)
    taken = np.concatenate([b.take_noise(10) for _ in range(410)], axis=1)  # (2, 4100, 5)
    assert np.array_equal(taken, rows.transpose(2, 0, 1))


def test_compiled_interval_equals_the_numpy_reference_for_a_batch_of_scales_and_params():
    n = 400
    ref = run_closed_loop(PLANTS, _held(n), _water(), None, np.zeros(6), n, plant_code="numpy")
    fast = run_closed_loop(PLANTS, _held(n), _water(), None, np.zeros(6), n)
    _assert_close(ref, fast)
    assert np.all(fast[0].disturbance[:, :3] == 0.0)  # scale 0: no force; the runs really differ
    assert np.abs(fast[4].disturbance[:, 1]).max() > 1.0
    assert not np.allclose(fast[1].states, fast[2].states)


def test_closed_loop_with_controllers_and_one_kind_of_water_missing():
    """Feedback (the state enters the controllers and the water) and settings without waves or current."""
    for kw in ({"waves": None}, {"current": None}, {"wind": None}):
        traces = [run_closed_loop(PLANTS, [BaselineController() for _ in PLANTS], _water(**kw),
                                  get_scenario("paper").reference, np.zeros(6), 150, plant_code=code)
                  for code in ("numpy", "auto")]
        _assert_close(*traces)
        assert [np.abs(t.thrusts).sum() > 0 for t in traces[1]] == [True] * 5


def test_a_single_run_equals_its_run_in_the_batch_bit_for_bit():
    n = 300
    batch = run_closed_loop(PLANTS, _held(n), _water(), None, np.zeros(6), n)
    held = _held(n).thrust
    for j in (1, 3):
        d = GeneratedDisturbance(DisturbanceProcess(WaveSettings(), WindSettings(), CurrentSettings(), SCALES[j],
                                                    SEEDS[j]))
        alone = run_closed_loop([PLANTS[j]], HeldThrust(held[j:j + 1]), d, None, np.zeros(6), n)[0]
        assert np.array_equal(alone.states, batch[j].states)
        assert np.array_equal(alone.disturbance, batch[j].disturbance)  # the seed's water is the same
        assert np.array_equal(alone.imu, batch[j].imu)


def test_the_process_state_is_handed_back():
    procs = [_water().process, _water().process]
    for proc, code in zip(procs, ("numpy", "auto")):
        run_closed_loop(PLANTS, _held(50), GeneratedDisturbance(proc), None, np.zeros(6), 50, plant_code=code)
    for name in ("_wf", "_wn", "_drift"):
        np.testing.assert_allclose(getattr(procs[0], name), getattr(procs[1], name), rtol=0, atol=TOL)
    np.testing.assert_allclose(procs[0]._vc, procs[1]._vc, rtol=0, atol=TOL)
    assert procs[0]._k == procs[1]._k == 500


def test_divergence_names_the_same_run_time_and_state_on_both_paths():
    plants = [Plant(VesselParams(f_max=1e6)), Plant(VesselParams(f_max=1e308)), Plant(VesselParams())]
    thrust = np.zeros((3, 20, 4))
    thrust[1, 5:] = 1e308
    errors = []
    for code in ("numpy", "auto"):
        with pytest.raises(SimulationError, match=r"diverged at t=0\.5\d s in run 1") as err:
            run_closed_loop(plants, HeldThrust(thrust), _water(SCALES[:3], SEEDS[:3]), None, np.zeros(6), 20,
                            plant_code=code)
        errors.append(str(err.value))
    assert errors[0] == errors[1]


def test_one_library_serves_every_batch_size(tmp_path, monkeypatch):
    monkeypatch.setenv("FIELDKIT_CACHE_DIR", str(tmp_path))
    for runs in (1, 3, 5):
        run_closed_loop(PLANTS[:runs], _held(5, runs), _water(SCALES[:runs], SEEDS[:runs]), None, np.zeros(6), 5)
    libraries = sorted(p.name.split("-")[0] for p in tmp_path.glob("*.so"))
    assert libraries == ["vessel_plant_step"]


def test_each_water_takes_its_path_and_an_unknown_plant_code_is_refused():
    """A table and a generated process run in C; any other source (a class of the user's) on the numpy path."""
    from fieldkit.sim.interval import TableInterval

    class Calm:
        def step(self, k, dt, psi, u, v):
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)

        def record(self, tau):
            return (*tau, 0.0, 0.0)

    x, rows = np.zeros((1, 6)), np.zeros((1, 4, 5))
    table = TableDisturbance(np.array([0.0, 1.0]), np.ones((2, 3)), 0.01, 40)
    vec = VesselParams().to_vector()[None]
    assert isinstance(make_interval(table, vec, 0.01, 10, x, rows, None, None), TableInterval)
    assert isinstance(make_interval(table, vec, 0.01, 10, x, rows, None, None, "numpy"), NumpyInterval)
    assert isinstance(make_interval(_water([1.0], [3]), vec, 0.01, 10, x, rows, None, None), CompiledInterval)
    assert isinstance(make_interval(Calm(), vec, 0.01, 10, x, rows, None, None), NumpyInterval)
    with pytest.raises(ConfigError, match="plant code must be 'auto' or 'numpy'"):
        make_interval(table, vec, 0.01, 10, x, rows, None, None, "fast")


def test_sweep_rows_and_tables_equal_the_numpy_reference():
    """A small paper sweep's groups (batched mpc and mpc-cbf, four scales): the rows and tables to 1e-9."""
    from fieldkit.study.sweep import SweepSpec, _row, _simulate_tasks

    tasks = SweepSpec(scales="0.7,1.3,1.9,2.5", seeds=1, controllers="mpc,mpc-cbf", duration_s=12.0).tasks()
    ref, fast = (_simulate_tasks(tasks, plant_code=code) for code in ("numpy", "auto"))
    for task, a, b in zip(tasks, ref, fast):
        for role in ("state", "thrust", "disturbance"):
            np.testing.assert_allclose(a.table(role).to_numpy(), b.table(role).to_numpy(), rtol=0, atol=TOL)
        assert list(a.table("controller")["status"]) == list(b.table("controller")["status"])
        ra, rb = _row(task, a), _row(task, b)
        assert ra.keys() == rb.keys() and ra["relaxed_steps"] == rb["relaxed_steps"]
        assert ra["mae_m"] == pytest.approx(rb["mae_m"], rel=1e-9)
        assert ra["effort_n"] == pytest.approx(rb["effort_n"], rel=1e-9)


def _table_water(runs=5, n=400, currents=True, seed=3):
    rng = np.random.default_rng(seed)
    t_s = np.arange(0.0, n * 0.1 + 1.0, 0.05)
    forces = rng.normal(size=(runs, t_s.size, 3)).cumsum(axis=1) * 0.05
    cur = rng.normal(size=(runs, t_s.size, 2)).cumsum(axis=1) * 0.01 if currents else None
    if runs == 1:
        return lambda: TableDisturbance(t_s, forces[0], 0.01, n * 10, None if cur is None else cur[0])
    return lambda: TableDisturbance(t_s, forces, 0.01, n * 10, cur)


@pytest.mark.parametrize("currents", [True, False])
def test_the_table_interval_equals_the_numpy_reference(currents):
    """A replay's water (a reconstructed force table and current, rotated into the simulated heading) in C:
    states, disturbance table and IMU equal the numpy path's (libm's cos/sin are numpy's here: bit for bit)."""
    n, water = 400, _table_water(currents=currents)
    for imu in (None, 50.0):
        ref = run_closed_loop(PLANTS, _held(n), water(), None, np.zeros(6), n, plant_code="numpy", imu_rate_hz=imu)
        fast = run_closed_loop(PLANTS, _held(n), water(), None, np.zeros(6), n, imu_rate_hz=imu)
        _assert_close(ref, fast)
        assert np.abs(fast[2].disturbance[:, 3:]).max() > 0 if currents else np.all(fast[2].disturbance[:, 3:] == 0)
    one = _table_water(runs=1, currents=currents)
    _assert_close(run_closed_loop(PLANTS[:1], _held(n, runs=1), one(), None, np.zeros(6), n, plant_code="numpy"),
                  run_closed_loop(PLANTS[:1], _held(n, runs=1), one(), None, np.zeros(6), n))


def test_a_table_shorter_than_the_run_is_an_error_not_a_read_past_its_end():
    water = TableDisturbance(np.arange(0.0, 5.0, 0.1), np.zeros((50, 3)), 0.01, 100)  # 1 s of plant steps
    with pytest.raises(SimulationError, match="covers 100 plant steps"):
        run_closed_loop(PLANTS[:1], _held(50, runs=1), water, None, np.zeros(6), 50)
