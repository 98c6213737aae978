"""Lockstep batches of controllers: the batched RTI and CBF filter give the tables of the runs alone.

Tolerance: a run of a batch evaluates the same generated C as the run alone
(the batch entry calls the one compiled QP function per run, with that run's
buffers) and takes the same active-set decisions element for element, so the
tables agree bit for bit on this machine. The tests allow 1e-9 m / 1e-9 N:
far below any figure fieldkit reports (MAE in mm, effort in 0.01 N), and room
for a compiler that contracts the batch loop's arithmetic differently.
"""

from __future__ import annotations

import numpy as np
import pytest

from fieldkit.control.batch import ControllerBatch
from fieldkit.control.nmpc_settings import NMPCSettings
from fieldkit.control.registry import batch_controllers, make_controller
from fieldkit.errors import ControllerError
from fieldkit.model.params import VesselParams
from fieldkit.sim import Plant, get_scenario, run_closed_loop, scenario_controller, simulate, simulate_many
from fieldkit.sim.disturbances import DisturbanceProcess
from fieldkit.sim.loop import GeneratedDisturbance
from fieldkit.sim.reference import SineReference

ATOL = 1e-9
_TIMES = ("solve_ms", "inner_ms", "qp_ms")
#: (controller, disturbance scale, parameters): different boats and waters; at scale 3.5 the tube is
#: infeasible for the robust margin and the CBF QP is relaxed.
RUNS = [("mpc", 0.5, VesselParams()), ("mpc-cbf", 0.5, VesselParams(m22=30.0)),
        ("mpc", 2.0, VesselParams(d11=6.0)), ("mpc-cbf", 2.0, VesselParams()),
        ("mpc-cbf", 3.5, VesselParams(m22=30.0)), ("mpc", 3.5, VesselParams(m11=20.0))]


def _controllers() -> list:
    return [scenario_controller(n, p, get_scenario("paper", s)) for n, s, p in RUNS]


def _rti_groups(batch: ControllerBatch) -> list:
    """The BatchedRTI of every group (the CBF groups' inner NMPC group)."""
    return [getattr(g, "inner", g).rti for _, g in batch._groups]


def _assert_same_recordings(batched: list, singles: list) -> None:
    for j, (b, s) in enumerate(zip(batched, singles)):
        np.testing.assert_allclose(b.states(), s.states(), atol=ATOL, rtol=0, err_msg=f"run {j} state")
        np.testing.assert_allclose(b.table("thrust").to_numpy(), s.table("thrust").to_numpy(), atol=ATOL, rtol=0,
                                   err_msg=f"run {j} thrust")
        assert list(b.table("controller")["status"]) == list(s.table("controller")["status"]), f"run {j}"


def test_batched_sweep_equals_the_runs_alone():
    """mpc and mpc-cbf, different boats and scales (one run relaxed): the batched tables are the single runs'."""
    scen = [get_scenario("paper", s) for _, s, _ in RUNS]
    params = [p for _, _, p in RUNS]
    ctrls = _controllers()
    batch = batch_controllers(ctrls)
    assert batch.batched_runs == len(RUNS)  # two groups (mpc, mpc-cbf), nothing steps alone
    alone = []  # evaluations by a run's own solver: the cold starts and the fallbacks, never a warm step
    for c in ctrls:
        solver = getattr(c, "inner", c)._solver
        solver._fn = (lambda fn: lambda: (alone.append(1), fn())[1])(solver._fn)
    plants = [Plant(p) for p in params]
    first = scen[0]
    process = DisturbanceProcess(first.waves, first.wind, first.current, [s for _, s, _ in RUNS], [7] * len(RUNS))
    traces = run_closed_loop(plants, batch, GeneratedDisturbance(process), first.reference, np.asarray(first.x0),
                             300, imu_rate_hz=None)
    singles = [simulate(c, sc, seed=7, params=p, duration_s=30.0, imu_rate_hz=None)
               for c, sc, p in zip(_controllers(), scen, params)]
    for j, (tr, s) in enumerate(zip(traces, singles)):
        np.testing.assert_allclose(tr.states, s.states(), atol=ATOL, rtol=0, err_msg=f"run {j}")
        np.testing.assert_allclose(tr.thrusts, s.table("thrust").to_numpy(), atol=ATOL, rtol=0, err_msg=f"run {j}")
        assert [i["status"] for i in tr.infos] == list(s.table("controller")["status"])
    assert len(alone) <= 5 * len(RUNS) + 10  # the warm-ups (5 iterations each) and a few fallbacks
    relaxed = [sum(i["status"] == "relaxed" for i in tr.infos) for tr in traces]
    assert relaxed[4] > 10 and relaxed[1] == relaxed[3] == 0  # the QP is relaxed at 3.5, not at 0.5 / 2.0
    # the runs really differ, and each run's own controller got the batch's counters back
    assert not np.allclose(traces[0].states, traces[2].states)
    assert ctrls[4].relaxed_steps == relaxed[4] and ctrls[0].steps == 300 and ctrls[0].plan[1] is not None


def test_batched_steps_equal_single_steps_with_the_barrier_active():
    """Step for step on the same states: thrust and every info entry (barrier, slack, correction, QP iterations)."""
    ref = get_scenario("paper", 2.5).reference
    rec = simulate(make_controller("mpc"), get_scenario("paper", 2.5), seed=3, duration_s=25.0, imu_rate_hz=None)
    states = rec.states()
    offsets = np.array([[0.0] * 6, [0.15, -0.1, 0.05, 0.0, 0.0, 0.0], [-0.3, 0.2, 0.0, 0.1, 0.0, 0.0]])
    bounds = [0.2, 0.4, 0.8]
    params = [VesselParams(), VesselParams(m22=30.0), VesselParams(d33=3.0)]

    def build() -> list:
        return [make_controller("mpc-cbf", p, disturbance_bound=_Bound(w)) for p, w in zip(params, bounds)]

    batch, singles = ControllerBatch(build()), build()
    assert batch.batched_runs == 3
    batch.reset()
    active = relaxed = 0
    for k in range(0, len(states), 2):
        X = states[k] + offsets
        F, infos = batch.step_batch(0.1 * k, X, ref)
        for j, c in enumerate(singles):
            f, info = c.step(0.1 * k, X[j], ref)
            np.testing.assert_allclose(F[j], f, atol=ATOL, rtol=0, err_msg=f"step {k} run {j}")
            assert {a: v for a, v in infos[j].items() if a not in _TIMES} == pytest.approx(
                {a: v for a, v in info.items() if a not in _TIMES}, abs=ATOL), f"step {k} run {j}"
            active += info["correction"] > 1e-3
            relaxed += info["relaxed"]
    assert active > 20 and relaxed > 0  # the barrier corrects the NMPC, and some steps are relaxed


class _Bound:
    def __init__(self, w: float) -> None:
        self.w_bar, self.w_bar_yaw = w, 0.5 * w


def _poison_batch(batch: ControllerBatch, run_in_group: int) -> None:
    """Fault injection: the batched QP of one run returns NaN (a NaN model parameter in the batch's row only)."""
    for rti in _rti_groups(batch):
        rti._const[run_in_group, 0] = np.nan


def test_a_run_whose_batched_solve_fails_is_solved_alone_and_matches():
    sc = get_scenario("paper", 1.5)
    params = [VesselParams(), VesselParams(m22=30.0), VesselParams()]
    seeds = [2, 5, 9]
    alone = simulate_many([make_controller("mpc", p) for p in params], sc, seeds, params=params, duration_s=20.0,
                          imu_rate_hz=None)
    ctrls = [make_controller("mpc", p) for p in params]
    batch = batch_controllers(ctrls)
    _poison_batch(batch, 1)
    calls = []
    solver = ctrls[1]._solver
    fn = solver._fn
    solver._fn = lambda: (calls.append(1), fn())[1]
    process = DisturbanceProcess(sc.waves, sc.wind, sc.current, sc.scale, seeds)
    traces = run_closed_loop([Plant(p) for p in params], batch, GeneratedDisturbance(process), sc.reference,
                             np.asarray(sc.x0), 200, imu_rate_hz=None)
    assert len(calls) >= 200  # run 1 was solved by its own solver at every step (the others in the batch)
    for j, (tr, rec) in enumerate(zip(traces, alone)):
        np.testing.assert_allclose(tr.states, rec.states(), atol=ATOL, rtol=0, err_msg=f"run {j}")
        assert [i["status"] for i in tr.infos] == list(rec.table("controller")["status"]) == ["ok"] * 200


def test_a_failed_solve_in_a_batch_reports_and_falls_back_like_the_run_alone():
    """The QP fails while the boat is in a window of x: the same 'fallback' status and shifted-plan thrust."""
    ref = SineReference()
    x = np.zeros((3, 6))
    x[:, 3] = [0.2, 0.25, 0.3]

    def broken_in_window(ctrl):
        solver = ctrl._solver
        fn = solver._fn

        def call():
            out = fn()
            if 0.5 < solver._x0[0] < 1.2:
                solver._U[:] = np.nan
            return out
        solver._fn = call

    def build():
        ctrls = [make_controller("mpc") for _ in range(3)]
        broken_in_window(ctrls[1])
        return ctrls

    batch, singles = batch_controllers(build()), build()
    _poison_batch(batch, 1)  # run 1 always leaves the batch for its own (broken) solver
    batch.reset()
    for c in singles:
        c.reset()
    statuses = []
    Xb, Xs = x.copy(), x.copy()
    for k in range(60):
        F, infos = batch.step_batch(0.1 * k, Xb, ref)
        for j, c in enumerate(singles):
            f, info = c.step(0.1 * k, Xs[j], ref)
            np.testing.assert_allclose(F[j], f, atol=ATOL, rtol=0)
            assert infos[j]["status"] == info["status"] and infos[j]["failures"] == info["failures"]
        statuses.append(infos[1]["status"])
        # a crude plant: each boat moves by its surge speed along x (the same for both)
        Xb[:, 0] += 0.1 * Xb[:, 3]
        Xs[:, 0] += 0.1 * Xs[:, 3]
    assert statuses.count("fallback: QP returned non-finite values") > 10 and statuses[-1] == "ok"
    batch.finish()
    assert batch[1].failures == singles[1].failures > 10


def test_batch_of_mixed_controllers_and_bad_states():
    """Controllers that cannot be batched step alone; a NaN state is the error of the run alone."""
    ctrls = [make_controller("baseline"), make_controller("mpc"), make_controller("mpc"),
             make_controller("mpc", nmpc_settings=NMPCSettings(horizon=20))]
    batch = ControllerBatch(ctrls)
    assert batch.batched_runs == 2 and batch._alone == [0, 3]
    batch.reset()
    X = np.zeros((4, 6))
    X[2, 1] = np.nan
    with pytest.raises(ControllerError, match="NaN"):
        batch.step_batch(0.0, X, SineReference())


@pytest.mark.parametrize("iterations", [1, 3])
def test_active_thrust_bounds_and_the_osqp_fallback_step_for_step(iterations):
    """Far from the reference the bounds are active and the active set moves: the batch takes the same
    iterations, and a run whose active set does not settle (at once, with one iteration) goes to OSQP as
    it does alone."""
    ref = SineReference(heading="tangent")
    settings = NMPCSettings(active_set_iter=iterations)
    params = [VesselParams(), VesselParams(m22=30.0), VesselParams(d11=6.0)]

    def build() -> list:
        return [make_controller("mpc", p, nmpc_settings=settings) for p in params]

    batch, singles = batch_controllers(build()), build()
    assert batch.batched_runs == 3
    batch.reset()
    X = np.array([[3.0, -2.0, 1.0, 0.0, 0.0, 0.0], [-2.0, 2.5, -1.0, 0.2, 0.0, 0.0], [0.5, 3.0, 2.5, 0.0, 0.1, 0.0]])
    qps, moved = [], 0
    for k in range(80):
        F, infos = batch.step_batch(0.1 * k, X, ref)
        for j, c in enumerate(singles):
            f, info = c.step(0.1 * k, X[j], ref)
            np.testing.assert_allclose(F[j], f, atol=ATOL, rtol=0, err_msg=f"step {k} run {j}")
            assert {a: v for a, v in infos[j].items() if a not in _TIMES} == {
                a: v for a, v in info.items() if a not in _TIMES}, f"step {k} run {j}"
            if k:  # warm steps (the first is the cold start's warm-up, solved alone)
                qps.append(info["qp"])
                moved += info["qp_iter"] > 1
            X[j] = c.plan[0][1]  # the boat goes where the plan says (the same state for both)
    assert qps.count("riccati") > 100
    assert qps.count("osqp") > 3 if iterations == 1 else moved > 5
