"""The counterfactual against a truth it did not see: twin trials, the deployed controller, verdicts, windows.

A twin trial is a simulated day where the truth is known: controller A runs
on seeded water and is logged (with odometry noise), controller B runs on the
same water (the true counterfactual), and the replay of A's log with B is
compared with it.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fieldkit.cli import main
from fieldkit.control.cbf import CBFSettings
from fieldkit.control.registry import make_controller
from fieldkit.io import open_recording
from fieldkit.io.writers.noise import OdomNoise, noisy_states
from fieldkit.metrics import position_mae, tracking_metrics
from fieldkit.model.paramfile import ParameterFile
from fieldkit.model.params import VesselParams
from fieldkit.recording.recording import Recording
from fieldkit.replay import replay_closed_loop
from fieldkit.replay.counterfactual import TrueWater
from fieldkit.replay.trust import best_trajectory, verdict
from fieldkit.sim import get_scenario, simulate, simulate_many
from fieldkit.sim.bounds import disturbance_bound

REPO = Path(__file__).resolve().parents[1]
PAPER_RUN = REPO / "recordings" / "paper_run"
PAPER_RUN_CBF = REPO / "recordings" / "paper_run_cbf"
RTK = OdomNoise(position_std_m=0.01, position_walk_m=0.001, heading_std_rad=0.005, heading_walk_rad=0.001)


def _cbf_config(tmp_path: Path, **cbf: object) -> Path:
    lines = ["[cbf]"] + [f"{k} = {json.dumps(v)}" for k, v in cbf.items()]
    path = tmp_path / "deployed.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _log(rec: Recording, controller: str, noise: OdomNoise | None, seed: int) -> Recording:
    tables = {k: v for k, v in rec.tables.items() if k in ("state", "thrust", "reference", "imu", "disturbance")}
    if noise is not None:
        tables["state"] = noisy_states(rec.table("state"), noise, seed)
    return Recording(tables, {"controller": controller})


def test_with_the_true_boat_and_the_true_water_the_replay_is_the_simulation(tmp_path):
    """The pipeline itself adds no error: replaying a clean log in its own water equals ``simulate`` of B."""
    scen = replace(get_scenario("paper"), duration_s=20.0)
    bound = disturbance_bound(scen)
    cbf = CBFSettings(w_bar=bound.w_bar, w_bar_yaw=bound.w_bar_yaw)
    config = _cbf_config(tmp_path, w_bar=bound.w_bar, w_bar_yaw=bound.w_bar_yaw)
    logged = simulate(make_controller("mpc"), scen, seed=3)
    truth = simulate(make_controller("mpc-cbf", cbf_settings=cbf), scen, seed=3)
    res = replay_closed_loop(_log(logged, "mpc", None, 0), ("mpc-cbf",), parameters=ParameterFile(VesselParams()),
                             disturbance=TrueWater(scen, 3), x0=scen.x0, config=config)
    # to the end: past the log's last reference sample the logged sine path continues, as the real one did
    np.testing.assert_allclose(res.runs["closure"].states(), logged.states(), atol=1e-7)
    np.testing.assert_allclose(res.runs["mpc-cbf"].states(), truth.states(), atol=1e-7)
    assert res.info["barrier_reference"] == "logged-sine"  # the filter that flew: h = y - sin(x)


def test_the_replayed_cbf_runs_the_settings_of_the_controller_config(tmp_path):
    config = _cbf_config(tmp_path, c=0.3, k=[1.5, 2.5], w_bar=0.1, w_bar_yaw=0.05, barrier="cross-track")
    rec = open_recording(PAPER_RUN).window(0.0, 15.0)
    res = replay_closed_loop(rec, ("mpc-cbf",), config=config)
    s = res.info["controller_settings"]["mpc-cbf"]
    assert s["cbf"] == {"c": 0.3, "k": [1.5, 2.5], "w_bar": 0.1, "w_bar_yaw": 0.05, "norm": "unweighted",
                        "weights": None, "barrier": "cross-track"}
    assert s["sources"]["cbf.w_bar"] == f"controller config {config}"
    assert s["sources"]["cbf.norm"] == "fieldkit default"
    assert res.info["barrier_reference"] == "logged" and res.info["w_bar_mode"] == "deployed"  # no sine asked


def test_without_config_or_controller_info_the_result_names_the_defaults():
    rec = open_recording(PAPER_RUN).window(0.0, 15.0)
    res = replay_closed_loop(rec, ("mpc-cbf",))
    s = res.info["controller_settings"]["mpc-cbf"]
    assert s["cbf"]["w_bar"] == CBFSettings().w_bar and s["cbf"]["c"] == 0.2
    assert {s["sources"][k] for k in ("cbf.c", "cbf.k", "cbf.w_bar", "cbf.barrier", "nmpc.q")} == {"fieldkit default"}
    observed = replay_closed_loop(rec, ("mpc-cbf",), w_bar="observed")
    o = observed.info["controller_settings"]["mpc-cbf"]
    assert o["cbf"]["w_bar"] == pytest.approx(observed.info["observed_w_bar"])
    assert o["sources"]["cbf.w_bar"].startswith("observed")


def test_verdicts_follow_the_band_and_the_closure_limit():
    assert verdict([-3.0, -1.0], True) == "resolved" and verdict([1.0, 2.0], True) == "resolved"
    assert verdict([-1.0, 0.5], True) == "not resolved"  # a difference smaller than its band
    assert verdict(None, True) == "not resolved"
    assert verdict([-3.0, -1.0], False) == "not trustworthy"
    rec = open_recording(PAPER_RUN).window(0.0, 15.0)
    strict = replay_closed_loop(rec, ("mpc-cbf",), closure_limit_m=1e-4)
    d = strict.differences["mpc-cbf"]
    assert d["verdict"] == "not trustworthy" and "exceeds the limit" in d["verdict_reason"]
    assert strict.info["trust"]["trustworthy"] is False
    assert any("NOT TRUSTWORTHY" in line for line in strict.summary_lines())


def test_cli_line_and_json_carry_the_verdict(capsys, tmp_path):
    code = main(["replay", str(PAPER_RUN), "--controllers", "mpc-cbf", "--out", str(tmp_path / "r"), "--no-bags",
                 "--json"])
    out = capsys.readouterr().out
    assert code == 0
    data = json.loads(out)
    d = data["differences"]["mpc-cbf"]
    assert d["verdict"] == "not resolved" and "no band" in d["verdict_reason"]  # no band without --calibrate
    assert {"closure_error_m", "noise_floor_m", "closure_error_vs_log_m", "trustworthy"} <= set(data["trust"])
    assert {"mae_pct", "effort_pct", "band95", "mae_pct_vs_logged"} <= set(d)  # the earlier keys stay


def test_closure_error_honours_the_metrics_window():
    """With a window that excludes the start-up transient the closure error is measured over that window only."""
    rec = open_recording(PAPER_RUN)
    full = replay_closed_loop(rec, ("mpc",))
    late = replay_closed_loop(rec, ("mpc",), t_start_s=15.0)
    closure = late.runs["closure"].table("state")
    best = best_trajectory(rec.aligned()[["x", "y"]].dropna())
    keep = closure[closure.index >= 15.0]
    t = keep.index.to_numpy(float)
    by_hand = position_mae(keep["x"].to_numpy() - np.interp(t, best.index, best["x"]),
                           keep["y"].to_numpy() - np.interp(t, best.index, best["y"]))
    assert late.closure_error_m == pytest.approx(by_hand, rel=1e-9)
    assert late.closure_error_m != pytest.approx(full.closure_error_m, rel=1e-3)
    assert late.info["trust"]["noise_floor_m"] > 0


@pytest.fixture(scope="module")
def excitation_params(tmp_path_factory):
    """The boat identified from the bundled excitation run, as `fieldkit identify` writes it."""
    out = tmp_path_factory.mktemp("ident") / "boat.toml"
    assert main(["identify", str(REPO / "recordings" / "excitation_run.mcap"), "--out", str(out)]) == 0
    return out


def test_the_bundled_pair_is_predicted_inside_its_band(excitation_params, tmp_path):
    """paper_run replayed with the MPC-CBF that flew in paper_run_cbf: the true change lies in the band.

    Both bundled runs are the paper scenario at scale 1 on seed 2024 (scripts/make_recordings.py), so the
    true change is re-simulated here from the scenario, independently of the replay. The two logs' own MAE
    change differs from it (they share one odometry drift); it is checked to be on the same side of zero.
    """
    from fieldkit.model.paramfile import load_parameter_file
    from fieldkit.sim.simulate import scenario_controller

    paper = get_scenario("paper")
    bound = disturbance_bound(paper)
    config = _cbf_config(tmp_path, c=0.2, k=[2.0, 2.0], w_bar=bound.w_bar, w_bar_yaw=bound.w_bar_yaw,
                         barrier="sine-path")
    true_mae = {c: tracking_metrics(simulate(scenario_controller(c, None, paper), paper, seed=2024,
                                             imu_rate_hz=10.0)).mae_m for c in ("mpc", "mpc-cbf")}
    true_change = 100 * (true_mae["mpc-cbf"] - true_mae["mpc"]) / true_mae["mpc"]
    logged, flown = open_recording(PAPER_RUN), open_recording(PAPER_RUN_CBF)
    measured = 100 * (tracking_metrics(flown).mae_m - tracking_metrics(logged).mae_m) / tracking_metrics(logged).mae_m
    res = replay_closed_loop(logged, ("mpc-cbf",), parameters=load_parameter_file(excitation_params),
                             config=config, calibrate=8, seed=1)
    d = res.differences["mpc-cbf"]
    lo, hi = d["band95"]["mae_pct"]
    assert lo <= true_change <= hi, (true_change, lo, hi)
    assert abs(d["mae_pct"] - true_change) <= 1.5 and measured < 0 and hi < 0
    assert hi - lo <= 5.0 and d["verdict"] == "resolved" and d["band_method"] == "twin calibration"


def test_the_band_holds_the_truth_in_most_twin_trials():
    """Coverage over 20 seeded twin trials (short runs, four twins each) is at least 80 %."""
    pfile = ParameterFile(VesselParams(m11=12.6, m22=23.0, m33=1.45, d11=6.3, d22=7.7, d33=1.4),
                          cov_names=("m11", "m22", "d11", "d22"), cov=np.diag([0.6, 1.0, 0.3, 0.4]) ** 2)
    true = VesselParams()
    covered, widths = 0, []
    for i in range(20):
        logged, other = ("mpc", "mpc-cbf") if i % 2 == 0 else ("mpc-cbf", "mpc")
        scen = replace(get_scenario("paper", 0.7 + 0.09 * i), duration_s=25.0)
        ctrls = [make_controller(c, pfile.params) for c in (logged, other)]
        runs = simulate_many(ctrls, scen, [40 + i] * 2, params=true, imu_rate_hz=10.0)
        a, b = (tracking_metrics(r).mae_m for r in runs)
        res = replay_closed_loop(_log(runs[0], logged, RTK, i), (other,), parameters=pfile, calibrate=4, seed=i)
        lo, hi = res.differences[other]["band95"]["mae_pct"]
        covered += lo <= 100 * (b - a) / a <= hi
        widths.append(hi - lo)
    assert covered >= 16, (covered, widths)
    assert float(np.median(widths)) <= 10.0


def test_a_known_steady_current_is_reconstructed_within_twenty_percent():
    """Waves and a steady 0.15 m/s current at 60 degrees: the estimate is within 20 % (RMS) after 20 s."""
    import math

    from fieldkit.sim.disturbances import CurrentSettings

    scen = replace(get_scenario("paper"), wind=None, duration_s=60.0,
                   current=CurrentSettings(sigma=0.0, mean=0.15, direction=math.pi / 3))
    rec = simulate(make_controller("mpc"), scen, seed=4)
    res = replay_closed_loop(_log(rec, "mpc", RTK, 4), ("mpc",))
    est = res.info["current_estimate"]
    assert est["rms_error_rel"] <= 0.20, est
    tau = res.disturbance
    late = tau[tau.index >= 20.0]
    # the truth, computed here from the scenario, not read back through the code under test
    assert float(late["uc"].mean()) == pytest.approx(0.15 * math.cos(math.pi / 3), abs=0.03)
    assert float(late["vc"].mean()) == pytest.approx(0.15 * math.sin(math.pi / 3), abs=0.03)


def test_the_split_current_leaves_the_closure_along_the_logged_track_unchanged():
    """Current as a velocity plus the exact residual force: the logged controller still closes as tightly."""
    rec = open_recording(PAPER_RUN).window(0.0, 30.0)
    split = replay_closed_loop(rec, ("mpc",), current="estimated")
    lumped = replay_closed_loop(rec, ("mpc",), current="lumped")
    assert split.closure_error_m == pytest.approx(lumped.closure_error_m, abs=0.003)
    assert {"uc", "vc", "X_res", "Y_res", "N_res"} <= set(split.disturbance.columns)


def test_settings_logged_on_the_controller_info_are_the_ones_replayed(tmp_path):
    """A run flown with a non-default filter: its bag's /controller/info carries the settings, the replay runs them."""
    from fieldkit.io.writers import write_recording

    scen = replace(get_scenario("paper"), duration_s=8.0)
    flown = CBFSettings(c=0.25, k=(1.5, 2.5), w_bar=0.15, w_bar_yaw=0.07, barrier="cross-track")
    rec = simulate(make_controller("mpc-cbf", cbf_settings=flown), scen, seed=2)
    bag = write_recording(rec, tmp_path / "flown", format="rosbag2-mcap", odom_noise=False)
    imported = open_recording(bag)
    assert imported.meta["controller_settings"]["cbf"]["c"] == 0.25
    assert "settings" not in imported.table("controller").columns  # metadata, not a column of the table
    res = replay_closed_loop(imported, ("mpc-cbf", "mpc-stiff"))
    s = res.info["controller_settings"]
    assert s["mpc-cbf"]["cbf"]["c"] == 0.25 and s["mpc-cbf"]["cbf"]["k"] == [1.5, 2.5]
    assert s["mpc-cbf"]["cbf"]["barrier"] == "cross-track"
    assert s["mpc-cbf"]["sources"]["cbf.w_bar"] == "recording's controller info"
    assert s["mpc-stiff"]["nmpc"]["q"][0] == 100.0  # the logged NMPC weights do not turn mpc-stiff into mpc
    # the closure run is the filter that flew, so it reproduces the clean log
    assert res.info["trust"]["closure_error_m"] < 0.005


def test_the_twins_give_the_same_band_on_a_process_pool():
    """The calibration twins' replays run on the executor seam: two worker processes give the same band."""
    from fieldkit.replay import replay

    rec = open_recording(PAPER_RUN).window(0.0, 12.0)
    here = replay(rec, ["mpc-cbf"], calibrate=3, seed=5)
    pooled = replay(rec, ["mpc-cbf"], calibrate=3, seed=5, workers=2)
    assert pooled.differences["mpc-cbf"]["band95"] == here.differences["mpc-cbf"]["band95"]
    assert pooled.info["calibration"]["twins"] == 3
