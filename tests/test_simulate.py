"""Closed-loop simulator: determinism, tracking, recording contents, CLI errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from fieldkit.control import BaselineController
from fieldkit.errors import ConfigError, SimulationError
from fieldkit.metrics import control_effort, tracking_metrics
from fieldkit.sim import WaypointReference, get_scenario, simulate


def test_seeded_runs_are_bit_identical_and_seeds_differ():
    sc = get_scenario("paper")
    a = simulate(BaselineController(), sc, duration_s=20, seed=7)
    b = simulate(BaselineController(), sc, duration_s=20, seed=7)
    c = simulate(BaselineController(), sc, duration_s=20, seed=8)
    for role in ("state", "thrust", "disturbance", "imu"):
        assert np.array_equal(a.table(role).to_numpy(), b.table(role).to_numpy())
    assert not np.allclose(a.states(), c.states())


def test_baseline_tracks_sine_without_disturbance():
    rec = simulate(BaselineController(), get_scenario("calm"), duration_s=100)
    m = tracking_metrics(rec, t_start_s=10.0)
    assert m.mae_m < 0.05
    assert m.samples == 900 and m.rate_hz == pytest.approx(10.0)
    assert np.abs(rec.thrust.to_numpy()).max() <= 6.0


def test_baseline_tracks_waypoints():
    ref = WaypointReference()
    rec = simulate(BaselineController(), get_scenario("calm"), duration_s=60, reference=ref)
    m = tracking_metrics(rec, t_start_s=5.0)
    assert m.mae_m < 0.05


def test_recording_tables_and_ground_truth():
    rec = simulate(BaselineController(), get_scenario("paper"), duration_s=10, seed=1)
    assert set(rec.tables) == {"state", "thrust", "reference", "disturbance", "imu", "controller"}
    assert len(rec.state) == 100 and len(rec.table("imu")) == 500
    dist = rec.table("disturbance")
    assert dist["Y"].abs().max() > 0.05  # beam-on disturbance is present
    assert dist["vc"].between(0, 0.2).all()
    # imu yaw rate is the state's yaw rate at the control instants
    imu = rec.table("imu")
    np.testing.assert_allclose(imu["wz"].to_numpy()[::5], rec.state["r"].to_numpy(), atol=1e-12)
    frame = rec.to_pandas()
    assert {"x", "f1", "reference_x", "disturbance_X"} <= set(frame.columns)
    with pytest.raises(TypeError):
        rec.tables["state"] = rec.state  # read-only mapping


def test_metrics_follow_paper_definition():
    thrust = np.array([[1.0, -1.0, 0.5, 0.0], [2.0, 0.0, 0.0, -2.0]])
    assert control_effort(thrust) == pytest.approx(np.sqrt(2.5**2 + 4.0**2))


def test_bad_simulation_input():
    with pytest.raises(ConfigError, match="unknown scenario 'river'"):
        get_scenario("river")
    with pytest.raises(SimulationError, match="duration"):
        simulate(BaselineController(), get_scenario("calm"), duration_s=-1)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fieldkit", *args], capture_output=True, text=True)


def test_cli_simulate_json():
    res = run_cli("simulate", "--scenario", "calm", "--duration", "12", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["controller"] == "baseline" and out["path"] is None
    assert set(out["metrics"]) == {"mae_m", "effort_n", "samples", "rate_hz", "duration_s"}
    assert out["metrics"]["samples"] == 120 and out["metrics"]["duration_s"] == pytest.approx(12.0)


@pytest.mark.parametrize("args,message", [
    (("--scenario", "river"), "unknown scenario 'river'"),
    (("--duration", "-5"), "--duration must be in [0.1, 86400] s"),
    (("--out", "/nonexistent-dir/run.mcap", "--format", "mcap"), "directory /nonexistent-dir does not exist"),
    (("--disturbance-scale", "-1"), "--disturbance-scale must be"),
    (("--params", "/nonexistent.toml"), "parameter file /nonexistent.toml does not exist"),
])
def test_cli_bad_input_is_one_line(args, message):
    res = run_cli("simulate", *args)
    assert res.returncode != 0
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
