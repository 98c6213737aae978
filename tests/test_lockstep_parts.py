"""The lockstep replay's own parts on PD-baseline logs (fast: no NMPC solve, about 0.1 s a replay).

`tests/test_replay_lockstep.py` replays with the MPC too; here the logs are 4 s simulated runs of the PD
baseline replayed by the baseline alone (the closure run), so a per-mutant run stays short. The trusted answer
is :func:`replay_closed_loop` of each log alone; what only the lockstep decides — which logs share one loop,
in which order the results come, how the progress moves — is checked against values written out here.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from fieldkit.control import make_controller
from fieldkit.model.paramfile import ParameterFile
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.replay import lockstep as ls
from fieldkit.replay.counterfactual import TrueWater, replay_closed_loop
from fieldkit.replay.deployed import deployed_controllers
from fieldkit.sim import get_scenario, simulate

SCENARIO = replace(get_scenario("paper"), duration_s=4.0)
KW = {"logged_controller": "baseline", "t_start_s": 1.0}
#: The progress of two logs replayed in one loop: two set-ups, the loop at 0 and at its end, two results.
SHARED = [0.1, 0.2, 0.2, 0.9, 0.95, 1.0]


def _moved(rec: Recording, dy: float) -> Recording:
    """The log with every logged position ``dy`` further east: another start, the same clock and reference."""
    state = rec.table("state").copy()
    state["y"] = state["y"] + dy
    return Recording({**rec.tables, "state": state}, rec.meta)


@pytest.fixture(scope="module")
def logs() -> list[Recording]:
    runs = [simulate(make_controller("baseline"), SCENARIO, seed=seed) for seed in (1, 2, 3)]
    return [runs[0], _moved(runs[1], 0.3), _moved(runs[2], -0.2)]


def _same(a: object, b: object) -> None:
    """Two replay results agree in their closure error, metrics, every run's states and thrusts, and info."""
    assert a.closure_error_m == pytest.approx(b.closure_error_m, rel=1e-12, abs=1e-15)
    assert a.runs["closure"].meta == b.runs["closure"].meta
    for name in ("closure", "logged"):
        assert sorted(a.runs[name].tables) == sorted(b.runs[name].tables), name  # no IMU simulated for a replay
        np.testing.assert_allclose(a.runs[name].table("state").to_numpy(), b.runs[name].table("state").to_numpy(),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.runs[name].table("thrust").to_numpy(), b.runs[name].table("thrust").to_numpy(),
                                   rtol=0, atol=1e-9)
        np.testing.assert_array_equal(a.runs[name].table("state").index, b.runs[name].table("state").index)
    assert a.metrics["closure"]["mae_m"] == pytest.approx(b.metrics["closure"]["mae_m"], rel=1e-12)
    assert (a.info["disturbance"], a.info["current"], a.info["window_s"]) == \
        (b.info["disturbance"], b.info["current"], b.info["window_s"])
    for key in ("w_bar", "observed_w_bar", "duration_s", "closure_error_vs_log_m"):
        assert a.info[key] == pytest.approx(b.info[key], rel=1e-12), key


def test_logs_sharing_a_loop_start_each_from_its_own_state_and_equal_their_replays_alone(logs):
    seen: list[float] = []
    together = ls.replay_lockstep(logs, ("baseline",), progress=seen.append, **KW)
    alone = [replay_closed_loop(rec, ("baseline",), **KW) for rec in logs]
    assert len(together) == 3
    for a, b in zip(together, alone):
        _same(a, b)
    first = [r.runs["closure"].table("state")["y"].iloc[0] for r in together]
    assert first == pytest.approx([rec.table("state")["y"].iloc[0] for rec in logs])
    assert (first[1] - first[0], first[2] - first[0]) == pytest.approx((0.3, -0.2))
    # the set-ups are the first fifth, the loop's own steps the next 70 % (41 steps: its start and its end), each
    # result the last tenth
    assert seen == pytest.approx([0.2 / 3, 0.4 / 3, 0.2, 0.2, 0.9, 0.9 + 0.1 / 3, 0.9 + 0.2 / 3, 1.0])
    assert [r.t_start_s for r in together] == [1.0, 1.0, 1.0] and together[0].source == alone[0].source


def test_logs_that_cannot_share_a_loop_are_replayed_one_by_one_saying_so_in_their_progress(logs):
    other_ref = logs[0].table("reference").copy()
    other_ref["y"] = other_ref["y"] + 0.5  # another path on the same clock
    cases = {"another clock": [logs[0], logs[1].window(0.0, 3.0)],
             "a later clock": [logs[0], Recording({k: v.set_axis(v.index + 100.0) for k, v in logs[1].tables.items()},
                                                  logs[1].meta)],
             "another path": [logs[0], Recording({**logs[1].tables, "reference": other_ref}, logs[1].meta)]}
    for case, recs in cases.items():
        seen: list[float] = []
        together = ls.replay_lockstep(recs, ("baseline",), progress=seen.append, **KW)
        # set-ups, then each replay's result in turn: no loop progress in between
        assert seen == pytest.approx([0.1, 0.2, 0.6, 1.0]), case
        for a, rec in zip(together, recs):
            _same(a, replay_closed_loop(rec, ("baseline",), **KW))
    assert ls.replay_lockstep([], ("baseline",)) == []


def test_the_lockstep_takes_the_replays_defaults_and_its_parameter_file(logs):
    (plain,) = ls.replay_lockstep(logs[:1], ("baseline",))  # no progress callback, the logged controller named
    assert plain.t_start_s == 0.0 and plain.logged_controller == "baseline"
    _same(plain, replay_closed_loop(logs[0], ("baseline",)))
    renamed = Recording(logs[0].tables, {**logs[0].meta, "controller": "excitation"})  # a log naming another one
    (named,) = ls.replay_lockstep([renamed], ("baseline",), logged_controller="baseline")
    assert named.logged_controller == "baseline" and named.runs["closure"].meta["controller"] == "baseline"
    weak = ParameterFile(VesselParams(), thrust_gains=(0.5, 0.5, 1.0, 1.0))
    together = ls.replay_lockstep(logs[:2], ("baseline",), parameters=weak, **KW)
    for a, rec in zip(together, logs):
        assert a.runs["closure"].meta["thrust_gains"] == [0.5, 0.5, 1.0, 1.0]
        _same(a, replay_closed_loop(rec, ("baseline",), parameters=weak, **KW))

    slow = {"dt_plant": 0.02, "dt_control": 0.2}  # the periods reach the loop: 20 control periods of 10 steps
    for a, rec in zip(ls.replay_lockstep(logs[:2], ("baseline",), **slow, **KW), logs):
        _same(a, replay_closed_loop(rec, ("baseline",), **slow, **KW))
        assert len(a.runs["closure"].table("state")) == 20 and a.runs["closure"].meta["dt_plant"] == 0.02


def test_true_water_is_never_shared_and_a_single_log_is_its_own_loop(logs):
    water = TrueWater(SCENARIO, 1)
    seen: list[float] = []
    together = ls.replay_lockstep(logs[:2], ("baseline",), disturbance=water, progress=seen.append, **KW)
    assert seen == pytest.approx([0.1, 0.2, 0.6, 1.0])
    for a, rec in zip(together, logs):
        _same(a, replay_closed_loop(rec, ("baseline",), disturbance=water, **KW))
    assert together[0].info["closure_error_vs_log_m"] < 1e-4  # the very water of the first log closes on it
    one: list[float] = []
    (single,) = ls.replay_lockstep(logs[:1], ("baseline",), progress=one.append, **KW)
    _same(single, replay_closed_loop(logs[0], ("baseline",), **KW))
    assert one == pytest.approx([0.2, 0.2, 0.9, 1.0])


def test_a_given_force_table_and_the_lumped_current_share_one_loop(logs):
    t = logs[0].table("state").index
    table = pd.DataFrame({"X": np.full(len(t), 2.0), "Y": np.zeros(len(t)), "N": np.zeros(len(t))}, index=t)
    for kw in ({"disturbance": table}, {"current": "lumped"}, {"disturbance": "zero"}):
        seen: list[float] = []
        together = ls.replay_lockstep(logs[:2], ("baseline",), progress=seen.append, **kw, **KW)
        assert seen == pytest.approx(SHARED)  # one loop
        for a, rec in zip(together, logs):
            _same(a, replay_closed_loop(rec, ("baseline",), **kw, **KW))


def test_setups_share_a_loop_only_with_the_same_barrier_kinds(logs):
    kw = dict(parameters=None, logged_controller="baseline", ensemble=None, seed=0, disturbance="reconstructed",
              window_s=None, solver=None, config=None, dt_plant=0.01, dt_control=0.1, w_bar="deployed", x0=None,
              current="estimated")
    a, b = (ls.prepare(rec, ("baseline",), **kw) for rec in logs[:2])
    assert ls._shareable([a, b]) and ls._shareable([a])
    with_cbf = deployed_controllers(("baseline", "mpc-cbf"), logs[1], None, None, "deployed", b.bound)
    assert not ls._shareable([a, replace(b, deployed=with_cbf)])
    assert not ls._shareable([replace(a, deployed=with_cbf), b])
    assert ls._shareable([replace(a, deployed=with_cbf), replace(b, deployed=with_cbf)])
    assert not ls._shareable([a, replace(b, currents=None)])
    assert not ls._shareable([a, replace(b, n=b.n - 1)])
    assert not ls._shareable([a, replace(b, forces=None)])
    # a setup's water: the given tables on the log's clock from 0, over n periods of `substeps` plant steps
    assert a.substeps == 10 and a.n == 40  # 0 … 3.9 s at 0.1 s
    source = a.water()
    assert source.step(120, 0.01, 0.0, 0.0, 0.0) == ls._table_source(a.tab, a.forces, a.currents, 0.01,
                                                                     400).step(120, 0.01, 0.0, 0.0, 0.0)
    generated = ls.prepare(logs[0], ("baseline",), **{**kw, "disturbance": TrueWater(SCENARIO, 1)})
    assert generated.forces is None and generated.water() is generated.generated


def test_one_reference_is_fitted_once_and_each_replay_gets_the_same_sine():
    """reference_for with a memo of fits: equal samples give the same sine (on each recording's own table),
    other samples their own fit; without the memo, the same results."""
    from fieldkit.replay.logged import reference_for
    from fieldkit.sim.reference import SinePathTable, TableReference

    t = np.arange(0.0, 20.0, 0.1)
    states = np.c_[0.5 * t, np.sin(0.5 * t + 0.3), np.zeros((t.size, 4))]
    ref_a, ref_b = TableReference.from_arrays(t, states), TableReference.from_arrays(t, states.copy())
    other = TableReference.from_arrays(t, np.c_[0.5 * t, 2.0 * np.sin(0.5 * t), np.zeros((t.size, 4))])
    deployed = deployed_controllers(("mpc-cbf",), Recording({}, {}), None, None, "deployed", None).values()
    fits: dict = {}
    a, b, c = (reference_for(r, deployed, fits) for r in (ref_a, ref_b, other))
    assert len(fits) == 2 and all(isinstance(x, SinePathTable) for x in (a, b, c))
    assert a.table is ref_a and b.table is ref_b  # each replay keeps its own table
    assert (a.amplitude, a.wavenumber, a.phase) == (b.amplitude, b.wavenumber, b.phase)
    assert a.amplitude == pytest.approx(1.0, abs=1e-6) and c.amplitude == pytest.approx(2.0, abs=1e-6)
    alone = reference_for(ref_b, deployed)
    assert (alone.amplitude, alone.wavenumber, alone.phase, alone.offset) == (b.amplitude, b.wavenumber, b.phase,
                                                                              b.offset)
