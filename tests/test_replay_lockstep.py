"""Several replays in one lockstep loop (the twin calibration's replays) give each replay's own result.

The logs are 6 s simulated runs of the PD baseline on the paper's path in
three seeds of water (one reference, one time axis), replayed with the
baseline (the closure run) and the MPC; the one-by-one replay is
:func:`replay_closed_loop`, the trusted answer.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fieldkit.control import make_controller
from fieldkit.recording.recording import Recording
from fieldkit.replay.counterfactual import replay_closed_loop
from fieldkit.replay.lockstep import replay_lockstep
from fieldkit.replay.twins import _groups
from fieldkit.sim import get_scenario, simulate

SCENARIO = replace(get_scenario("paper"), duration_s=6.0)
CONTROLLERS = ("baseline", "mpc")


@pytest.fixture(scope="module")
def logs() -> list[Recording]:
    return [simulate(make_controller("baseline"), SCENARIO, seed=seed) for seed in (1, 2, 3)]


def _same(a: object, b: object) -> None:
    """Two replay results agree in every number a twin calibration reads, and in every run's state table."""
    assert a.closure_error_m == pytest.approx(b.closure_error_m, rel=1e-12, abs=1e-15)
    assert set(a.differences) == set(b.differences) == {"mpc"}
    for key in ("mae_pct", "effort_pct", "mae_pct_vs_logged", "effort_pct_vs_logged"):
        assert a.differences["mpc"][key] == pytest.approx(b.differences["mpc"][key], rel=1e-12, abs=1e-12)
    for name in ("closure", "mpc"):
        np.testing.assert_allclose(a.runs[name].table("state").to_numpy(), b.runs[name].table("state").to_numpy(),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.runs[name].table("thrust").to_numpy(), b.runs[name].table("thrust").to_numpy(),
                                   rtol=0, atol=1e-9)


def test_replays_in_one_loop_equal_the_replays_one_by_one(logs):
    assert logs[0].table("reference").equals(logs[2].table("reference"))  # one path: one loop runs them all
    seen: list[float] = []
    together = replay_lockstep(logs, CONTROLLERS, logged_controller="baseline", t_start_s=1.0, progress=seen.append)
    # no silent stretch: each set-up, the loop's own steps and each result move the progress, up to 1
    assert seen[-1] == pytest.approx(1.0) and all(b >= a for a, b in zip(seen, seen[1:]))
    assert seen[:3] == pytest.approx([0.2 / 3, 0.4 / 3, 0.2]) and any(0.2 < f < 0.9 for f in seen)
    alone = [replay_closed_loop(rec, CONTROLLERS, logged_controller="baseline", t_start_s=1.0) for rec in logs]
    assert len(together) == 3
    for a, b in zip(together, alone):
        _same(a, b)
    # three different waters: three different closure runs (the results are not one result copied)
    assert len({r.closure_error_m for r in together}) == 3


def test_logs_that_cannot_share_a_loop_are_replayed_one_by_one_with_the_same_results(logs):
    shorter = logs[1].window(0.0, 4.0)  # another time axis
    together = replay_lockstep([logs[0], shorter], CONTROLLERS, logged_controller="baseline")
    alone = [replay_closed_loop(rec, CONTROLLERS, logged_controller="baseline") for rec in (logs[0], shorter)]
    for a, b in zip(together, alone):
        _same(a, b)
    assert together[1].runs["closure"].table("state").index[-1] == pytest.approx(4.0)  # its own 4 s
    assert replay_lockstep([], CONTROLLERS) == []


@pytest.mark.parametrize(("n", "workers", "sizes"), [(8, 1, [8]), (8, 2, [4, 4]), (3, 2, [2, 1]), (7, 3, [2, 3, 2]),
                                                    (2, 5, [1, 1]), (0, 2, [])])
def test_the_twin_logs_are_cut_into_one_contiguous_group_per_worker(n, workers, sizes):
    groups = _groups(n, workers)
    assert [len(g) for g in groups] == sizes
    assert [i for g in groups for i in g] == list(range(n))  # every log once, in order
