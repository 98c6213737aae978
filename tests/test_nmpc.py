"""NMPC: tracking, RTI against the converged solver, the compiled-code cache, failures and bad input.

The compiled RTI library is built once per test session into a temporary
cache directory (FIELDKIT_CACHE_DIR), shared with tests/test_cbf.py.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from fieldkit.control.nmpc import NMPCController
from fieldkit.control.nmpc_settings import NMPCSettings, nmpc_preset
from fieldkit.control.registry import make_controller
from fieldkit.errors import CompileError, ConfigError, ControllerError
from fieldkit.metrics import tracking_metrics
from fieldkit.sim import get_scenario, simulate
from fieldkit.sim.reference import SineReference, TableReference, WaypointReference


class Recorder:
    """Passes a controller through and keeps what it returned (raw thrust and info)."""

    def __init__(self, inner):
        self.inner, self.name = inner, inner.name
        self.thrust, self.infos = [], []

    def reset(self):
        self.inner.reset()
        self.thrust, self.infos = [], []

    def step(self, t, x, ref):
        f, info = self.inner.step(t, x, ref)
        self.thrust.append(np.array(f, float))
        self.infos.append(info)
        return f, info


def test_calm_tracking_below_2cm_and_thrust_within_bounds():
    tangent = SineReference(heading="tangent")
    calm = get_scenario("calm")
    ctrl = Recorder(NMPCController(settings=NMPCSettings(feedforward=True)))
    rec = simulate(ctrl, calm, duration_s=40.0, reference=tangent)
    assert tracking_metrics(rec, t_start_s=10.0).mae_m < 0.02
    raw = np.array(ctrl.thrust)
    assert np.all(np.isfinite(raw)) and np.abs(raw).max() <= 6.0 + 1e-9
    assert all(i["status"] == "ok" for i in ctrl.infos)
    # the stiff preset tracks the consistent reference within 2 cm without feed-forward
    stiff = simulate(NMPCController(settings=nmpc_preset("mpc-stiff")), calm, duration_s=40.0, reference=tangent)
    assert tracking_metrics(stiff, t_start_s=10.0).mae_m < 0.02
    # the paper's reference (psi_r = u_r = v_r = r_r = 0) with the paper's weights makes the boat lag:
    # Wq's 10s on u and psi pull towards standing still, pointing north (measured ~10 cm)
    paper = simulate(NMPCController(), calm, duration_s=40.0)
    lag = tracking_metrics(paper, t_start_s=10.0).mae_m
    assert 0.05 < lag < 0.15


def test_rti_agrees_with_converged_solver_on_paper_scenario():
    scenario = get_scenario("paper")
    runs = {}
    for solver in ("rti", "converged"):
        ctrl = NMPCController(settings=NMPCSettings(solver=solver))
        runs[solver] = simulate(ctrl, scenario, duration_s=30.0, seed=4)
    d = np.abs(runs["rti"].table("thrust").to_numpy() - runs["converged"].table("thrust").to_numpy()).max(axis=1)
    assert d[30:].max() < 0.05  # N, after the first 3 s
    assert np.median(d[30:]) < 0.005
    mae = {k: tracking_metrics(v).mae_m for k, v in runs.items()}
    assert abs(mae["rti"] - mae["converged"]) / mae["converged"] < 0.02
    for rec in runs.values():
        assert set(rec.table("controller")["status"]) == {"ok"}


def test_rti_active_bounds_match_converged_and_osqp_fallback():
    """Far from the reference the thrust bounds are active: the active-set loop and OSQP agree with IPOPT."""
    ref = SineReference(heading="tangent")
    x0 = np.array([3.0, -2.0, 1.0, 0.0, 0.0, 0.0])
    plans = {}
    for name, settings in (("rti", NMPCSettings(warmup_iter=30)),
                           ("osqp", NMPCSettings(warmup_iter=30, active_set_iter=1)),
                           ("ipopt", NMPCSettings(solver="converged"))):
        ctrl = NMPCController(settings=settings)
        f, info = ctrl.step(0.0, x0, ref)
        assert info["status"] == "ok"
        if name == "osqp":
            assert info["qp"] == "osqp"
        plans[name] = ctrl.plan[1]
    assert (np.abs(plans["ipopt"]) > 6.0 - 1e-6).sum() >= 8  # bounds really active
    for name in ("rti", "osqp"):
        assert np.abs(plans[name] - plans["ipopt"]).max() < 1e-3


def test_heading_near_pi_is_tracked_without_spinning():
    west = WaypointReference(waypoints=((0.0, 0.0), (-8.0, 0.0)), speed=0.2)
    x0 = (0.0, 0.0, -np.pi + 0.05, 0.0, 0.0, 0.0)  # wrapped just past -pi, the reference heading is +pi
    rec = simulate(NMPCController(), get_scenario("calm"), duration_s=30.0, reference=west, x0=x0)
    state = rec.table("state")
    assert np.abs(state["r"]).max() < 0.2  # no full turn to reach the other branch
    assert np.abs(np.cos(state["psi"]) + 1).max() < 0.01  # heading stays west
    assert tracking_metrics(rec, t_start_s=10.0).mae_m < 0.1


def test_compiled_cache_second_construction_is_fast(code_cache):
    first = NMPCController()  # compiles, or loads what an earlier test compiled
    assert first.compiled
    libraries = list(code_cache.glob("fk_rti_qp_n40-*.so"))
    assert len(libraries) == 1
    stamp = [(p.stat().st_ino, p.stat().st_mtime_ns) for p in libraries]
    second = NMPCController()
    assert second.compiled
    # same key, nothing rebuilt: the very library file (not a rebuilt one renamed over it), and no other
    assert list(code_cache.glob("fk_rti_qp_n40-*.so")) == libraries
    assert [(p.stat().st_ino, p.stat().st_mtime_ns) for p in libraries] == stamp
    # the VM path (no compiler) gives the same numbers
    vm = NMPCController(settings=NMPCSettings(compile="never"))
    assert not vm.compiled
    ref, x = SineReference(), np.array([0.1, -0.1, 0.05, 0.1, 0.0, 0.0])
    f_c, _ = second.step(0.0, x, ref)
    f_v, _ = vm.step(0.0, x, ref)
    np.testing.assert_allclose(f_c, f_v, atol=1e-9)


def test_without_compiler_auto_falls_back_to_vm_and_always_fails(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.warns(RuntimeWarning, match="virtual machine"):
        ctrl = NMPCController(cache_dir=tmp_path / "empty")
    assert not ctrl.compiled
    with pytest.raises(CompileError, match="no C compiler found"):
        NMPCController(settings=NMPCSettings(compile="always"), cache_dir=tmp_path / "empty")


def test_failed_solve_falls_back_to_shifted_plan():
    ctrl = NMPCController()
    ref = SineReference()
    x = np.zeros(6)
    ctrl.step(0.0, x, ref)
    _, plan = ctrl.plan
    solver = ctrl._solver

    def broken():  # fault injection: the compiled QP returns NaN
        solver._U[:] = np.nan
        return 0

    solver._fn = broken
    f1, info1 = ctrl.step(0.1, x, ref)
    f2, info2 = ctrl.step(0.2, x, ref)
    assert info1["status"].startswith("fallback") and info2["failures"] == 2
    np.testing.assert_allclose(f1, plan[1])
    np.testing.assert_allclose(f2, plan[2])
    assert np.all(np.isfinite(f1)) and np.all(np.isfinite(f2))


def test_bad_state_and_short_reference_are_clear_errors_in_a_loop():
    ctrl = NMPCController()
    ref = SineReference()
    for k in range(3):  # the controller stays usable after each error
        with pytest.raises(ControllerError, match="NaN"):
            ctrl.step(0.1 * k, [0.0, np.nan, 0.0, 0.0, 0.0, 0.0], ref)
    f, info = ctrl.step(0.0, np.zeros(6), ref)
    assert info["status"] == "ok" and np.all(np.isfinite(f))
    t = np.linspace(0.0, 2.0, 21)
    short = TableReference.from_arrays(t, np.column_stack([0.2 * t, np.zeros((21, 5))]))
    for _ in range(2):
        with pytest.raises(ControllerError, match="covers 2.00 s but the NMPC horizon needs 4.00 s"):
            ctrl.step(0.0, np.zeros(6), short)
    with pytest.raises(ControllerError, match="6 entries"):
        ctrl.step(0.0, np.zeros(5), ref)


@pytest.mark.parametrize("body, message", [
    ("q = [1, 2, 3, 4, 5]", "q must be a list of 6"),
    ("r = [1, 1, 0, 1]", "r must be positive"),
    ("u_ref = [0, 0, 0, 7]\nf_max = 6.0", "outside the thrust bound"),
    ("horizon = 0", r"horizon must be an integer in \[1, 1000\]"),
    ("horizon = 1001", r"horizon must be an integer in \[1, 1000\]"),
    ("warmup_iter = 1000000000", r"warmup_iter must be an integer in \[1, 10000\], got 1000000000"),
    ("max_iter = true", r"max_iter must be an integer in \[1, 10000\], got True"),
    ("dt = 1e300", r"dt must be a positive number up to 10, got 1e\+300"),
    ("q = [1e300, 1, 1, 1, 1, 1]", "q must be a list of 6 finite numbers within"),
    ("solver = 'acado'", "solver must be one of rti, converged"),
    ("dt = -0.1", "dt must be a positive number"),
    ("gain = 3", "unknown key"),
    ("q = [0, 0, 1, 1, 1, 1]\nq_terminal = [0, 0, 1, 1, 1, 1]", "would not track"),
])
def test_inconsistent_settings_file_is_config_error(tmp_path, body, message):
    path = tmp_path / "nmpc.toml"
    path.write_text(f"[nmpc]\n{body}\n")
    with pytest.raises(ConfigError, match=message):
        NMPCSettings.load(path)
    with pytest.raises(ConfigError, match=message):
        make_controller("mpc", config=path)


def test_settings_file_overrides_preset(tmp_path):
    path = tmp_path / "nmpc.toml"
    path.write_text("[nmpc]\nq = [50, 50, 10, 10, 10, 10]\nsolver = 'converged'\n")
    ctrl = make_controller("mpc-stiff", config=path)
    assert ctrl.settings.q == (50.0, 50.0, 10.0, 10.0, 10.0, 10.0) and ctrl.settings.solver == "converged"
    assert nmpc_preset("mpc-stiff").q[:2] == (100.0, 100.0)
    assert make_controller("mpc", solver="converged").settings.solver == "converged"
    (tmp_path / "broken.toml").write_text("[nmpc\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        NMPCSettings.load(tmp_path / "broken.toml")


def test_cli_bad_settings_file_is_one_line_error(tmp_path, code_cache):
    path = tmp_path / "bad.toml"
    path.write_text("[nmpc]\nq = [1, 2]\n")
    res = subprocess.run([sys.executable, "-m", "fieldkit", "simulate", "--controller", "mpc", "--duration", "1",
                          "--controller-config", str(path)], capture_output=True, text=True)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "q must be a list of 6 finite numbers" in lines[0]
