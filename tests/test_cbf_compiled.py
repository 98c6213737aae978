"""The compiled tube filter (barrier + exact QPs in C) against OSQP, the reference, on recorded states.

States are recorded from closed-loop runs of the paper scenario with the
filter in the loop — at scale 1 (the barrier mostly inactive), 2.5 (often
active, thrust at its bound) and with a tube too narrow for the disturbance
bound (the hard QP infeasible: every step relaxed) — plus the cross-track
barrier on a waypoint path. For every state both solvers filter the same
inner thrust; they must agree to 1e-6 N, in status and in slack.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from fieldkit.control.cbf import CBFFilter, CBFSettings
from fieldkit.control.cbf_qp import TubeQP
from fieldkit.control.registry import make_controller
from fieldkit.model.params import VesselParams
from fieldkit.sim import get_scenario, simulate
from fieldkit.sim.bounds import disturbance_bound
from fieldkit.sim.reference import WaypointReference


class _Tap:
    """Records (t, x, f_in) of every step of the wrapped inner controller."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.name, self.params, self.seen = inner, inner.name, inner.params, []

    def reset(self) -> None:
        self.inner.reset()

    def step(self, t: float, x: np.ndarray, ref: Any) -> tuple[np.ndarray, dict[str, Any]]:
        f, info = self.inner.step(t, x, ref)
        self.seen.append((t, x.copy(), np.array(f, float)))
        return f, info


def _record(scale: float, settings: CBFSettings, duration: float, reference: Any = None, seed: int = 0):
    scenario = get_scenario("paper", scale)
    tap = _Tap(make_controller("mpc"))
    filt = CBFFilter(tap, settings=settings)
    simulate(filt, scenario, duration_s=duration, seed=seed, reference=reference)
    return filt._ref, tap.seen


@pytest.fixture(scope="module")
def recorded():
    paper = disturbance_bound(get_scenario("paper"))
    narrow = CBFSettings(c=0.02, w_bar=0.5)  # margin > k1 k2 c: the hard QP infeasible at (nearly) every state
    runs = [("scale 1", CBFSettings(w_bar=paper.w_bar), _record(1.0, CBFSettings(w_bar=paper.w_bar), 40.0)),
            ("scale 2.5", CBFSettings(w_bar=2.5 * paper.w_bar),
             _record(2.5, CBFSettings(w_bar=2.5 * paper.w_bar), 40.0, seed=1)),
            ("infeasible", narrow, _record(2.0, narrow, 20.0, seed=2))]
    wp = WaypointReference([(0.0, 0.0), (8.0, 0.0), (8.0, 8.0)], speed=0.5)
    cross = CBFSettings(barrier="cross-track", w_bar=paper.w_bar)
    runs.append(("cross-track", cross, _record(1.0, cross, 20.0, reference=wp)))
    return runs


def _filters(settings: CBFSettings, ref: Any) -> tuple[TubeQP, TubeQP]:
    from dataclasses import replace

    from fieldkit.control.barriers import barrier_for

    barrier = barrier_for(ref, settings.barrier)
    compiled = TubeQP(barrier, VesselParams(), replace(settings, qp="compiled"))
    reference = TubeQP(barrier, VesselParams(), replace(settings, qp="osqp"))
    assert compiled.compiled_qp and not reference.compiled_qp
    return compiled, reference


def test_compiled_filter_matches_osqp_on_recorded_states(recorded):
    total, active, relaxed, osqp_steps = 0, 0, 0, 0
    for label, settings, (ref, seen) in recorded:
        compiled, reference = _filters(settings, ref)
        worst = 0.0
        for t, x, f_in in seen:
            f_c, info_c = compiled.filter(t, x, ref, f_in)
            f_r, info_r = reference.filter(t, x, ref, f_in)
            worst = max(worst, float(np.abs(f_c - f_r).max()))
            assert info_c["qp_status"] == info_r["qp_status"], (label, t)
            assert info_c["relaxed"] == info_r["relaxed"], (label, t)
            assert info_c["slack"] == pytest.approx(info_r["slack"], abs=1e-6), (label, t)
            assert info_c["barrier"] == pytest.approx(info_r["barrier"], abs=1e-12)
            assert info_c["correction"] == pytest.approx(info_r["correction"], abs=1e-6)
            total += 1
            active += info_r["correction"] > 1e-3
            relaxed += info_r["qp_status"] == "relaxed"
            osqp_steps += compiled.osqp_steps
            compiled.osqp_steps = 0
        print(f"{label}: {len(seen)} states, worst |f_compiled - f_osqp| = {worst:.2e} N")
        assert worst <= 1e-6, label
    print(f"{total} states, {active} with an active barrier, {relaxed} relaxed, {osqp_steps} left to OSQP")
    assert total >= 1000 and active >= 100 and relaxed >= 100
    assert osqp_steps == 0  # every recorded state solved by the compiled filter itself


def test_fallback_to_osqp_is_the_reference(recorded):
    """A step the compiled filter gives up on (forced here) is OSQP's answer, not an approximation."""
    _, settings, (ref, seen) = recorded[2]
    compiled, reference = _filters(settings, ref)
    t, x, f_in = seen[5]
    compiled._qp_const[4] = np.nan  # f_max NaN: no candidate passes a bound test
    f_c, info_c = compiled.filter(t, x, ref, f_in)
    assert compiled.osqp_steps == 1
    f_r, info_r = reference.filter(t, x, ref, f_in)
    np.testing.assert_array_equal(f_c, f_r)
    assert info_c == info_r


def test_non_finite_inner_thrust_is_zeroed_like_the_reference(recorded):
    _, settings, (ref, seen) = recorded[0]
    compiled, reference = _filters(settings, ref)
    t, x, _ = seen[3]
    for bad in (np.array([np.nan, 0.0, 1.0, 0.0]), np.array([np.inf, 0.0, 0.0, 0.0])):
        np.testing.assert_allclose(compiled.filter(t, x, ref, bad)[0], reference.filter(t, x, ref, bad)[0],
                                   atol=1e-6)


def test_closed_loop_tables_unchanged_by_the_compiled_filter():
    scenario = get_scenario("paper", 2.5)
    bound = disturbance_bound(scenario)
    recs = {}
    for qp in ("compiled", "osqp"):
        ctrl = make_controller("mpc-cbf", disturbance_bound=bound, cbf_settings=CBFSettings(qp=qp))
        recs[qp] = simulate(ctrl, scenario, duration_s=20.0, seed=0)
    a, b = recs["compiled"].table("state"), recs["osqp"].table("state")
    np.testing.assert_allclose(a[["x", "y", "psi"]].to_numpy(), b[["x", "y", "psi"]].to_numpy(), atol=1e-5)

