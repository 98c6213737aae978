"""Small result folders for the report tests, written with the library as replay / sweep / reproduce write them.

Runs are short simulations of the paper scenario under the baseline
controller (no compilation, milliseconds); the folders follow the
result-folder contract (result.json ``kind``, ``runs/<name>/`` stored
recordings, ``disturbance.parquet``, ``ensemble.parquet``, sweep rows).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from fieldkit.recording.store import save_recording
from fieldkit.results.files import write_result

T_START = 5.0


def sim(seed: int, duration: float = 20.0, scale: float = 1.0):
    from fieldkit.control.registry import make_controller
    from fieldkit.sim import get_scenario, simulate

    return simulate(make_controller("baseline"), get_scenario("paper", scale), duration_s=duration, seed=seed)


def window_mae(rec, t_start: float) -> float:
    """MAE over t ≥ t_start computed directly from the tables (reference sampled at the state times)."""
    st, ref = rec.table("state"), rec.table("reference")
    keep = st.index >= t_start
    return float(np.mean(np.hypot(st["x"][keep] - ref["x"][keep], st["y"][keep] - ref["y"][keep])))


def replay_folder(root: Path, name: str = "replay") -> tuple[Path, dict]:
    logged, other = sim(1), sim(2)
    out = root / name
    (out / "runs").mkdir(parents=True)
    runs = {"logged": logged, "closure": logged, "mpc-cbf": other}
    for n, r in runs.items():
        save_recording(r, out / "runs" / n)
    d = logged.table("disturbance")
    psi = logged.table("state")["psi"].to_numpy()
    X = np.cos(psi) * d["X"] - np.sin(psi) * d["Y"]
    Y = np.sin(psi) * d["X"] + np.cos(psi) * d["Y"]
    rng = np.random.default_rng(0)
    dist = pd.DataFrame({"X": X + 0.05 * rng.standard_normal(len(d)), "Y": Y, "N": d["N"], "X_true": X,
                         "Y_true": Y, "N_true": d["N"]}, index=pd.Index(d.index, name="t_s"))
    dist.to_parquet(out / "disturbance.parquet")
    ens = pd.DataFrame([{"member": m, "controller": c, "mae_m": 0.2 + 0.01 * m + (0.05 if c == "logged" else 0),
                         "effort_n": 50 + m, "m11": 12 + 0.1 * m} for m in range(5) for c in ("closure", "mpc-cbf")])
    ens.to_parquet(out / "ensemble.parquet")
    mae = {n: window_mae(r, T_START) for n, r in runs.items()}
    result = {"closure_error_m": 0.0123, "disturbance_rms_error": {"X": 0.05, "Y": 0.0, "N": 0.0},
              "runs": {n: {"mae_m": mae[n], "effort_n": 40.0 + i, "samples": 150, "rate_hz": 10.0}
                       for i, n in enumerate(runs)},
              "differences": {"mpc-cbf": {"mae_pct": 100 * (mae["mpc-cbf"] - mae["logged"]) / mae["logged"],
                                          "effort_pct": 2.5, "band95": {"mae_pct": [-30.0, -10.0],
                                                                        "effort_pct": [1.0, 4.0]}}},
              "source": "recordings/paper_run", "mode": "closed-loop", "logged_controller": "baseline",
              "controllers": ["mpc-cbf"], "params": None, "ensemble": 5, "t_start_s": T_START}
    write_result(out, "replay", result)
    return out, result


def sweep_rows() -> list[dict]:
    rows = []
    for scale in (0.7, 1.6, 2.5):
        for seed in (0, 1):
            for c, k in (("mpc", 1.0), ("mpc-cbf", 0.8)):
                rows.append({"scale": scale, "seed": seed, "controller": c, "mae_m": k * 0.1 * scale + 0.01 * seed,
                             "effort_n": 80 + 5 * scale + (4 if c == "mpc-cbf" else 0) + seed,
                             "relaxed_steps": 0})
    return rows


def sweep_folder(root: Path, name: str = "sweep") -> tuple[Path, dict]:
    out = root / name
    out.mkdir(parents=True)
    result = {"rows": sweep_rows(), "summary": {"mean_mae_reduction_pct": 19.5, "mean_effort_increase_pct": 4.4,
                                                "fraction_cbf_better": 1.0},
              "scales": [0.7, 1.6, 2.5], "seeds": 2, "controllers": ["mpc", "mpc-cbf"], "duration_s": 100.0,
              "scenario": "paper"}
    write_result(out, "sweep", result)
    return out, result


def reproduce_folder(root: Path) -> tuple[Path, dict]:
    out = root / "reproduce"
    (out / "single").mkdir(parents=True)
    single = {"mpc": sim(3), "mpc-cbf": sim(4)}
    for n, r in single.items():
        save_recording(r, out / "single" / n)
    sweep_folder(out, "sweep")
    result = {"single": {n: {"mae_m": window_mae(r, 0.0)} for n, r in single.items()},
              "sweep": {"mean_mae_reduction_pct": 19.5},
              "single_settings": {"seeds": [0, 1, 2, 3, 4]},
              "table": [{"quantity": "single run MAE, MPC", "paper": 0.27, "fieldkit": 0.2018, "unit": "m",
                         "min": 0.1861, "max": 0.2191, "n": 5},
                        {"quantity": "sweep mean MAE change", "paper": -17.82, "fieldkit": -19.5, "unit": "%"}]}
    write_result(out, "reproduce", result)
    return out, result


IDENTIFIED_TOML = """# identified by fieldkit sysid from excitation.mcap
[vessel]
m11 = 12.1
m22 = 23.5
m33 = 1.52
d11 = 6.05
d22 = 8.2
d33 = 1.34
a_d = 0.45
b_d = 0.9
f_max = 6.0

[sysid]
segments = 24
thrust_gains = [1.0, 1.0, 1.0, 1.0]
warnings = ["sway barely excited <b>"]
poorly_identifiable = []

[sysid.std]
m11 = 0.1
m22 = 0.4
m33 = 0.01
d11 = 0.05
d22 = 0.1
d33 = 0.02

[sysid.ci95]
m11 = [11.9, 12.3]
m22 = [22.7, 24.3]
m33 = [1.50, 1.54]
d11 = [5.95, 6.15]
d22 = [8.0, 8.4]
d33 = [1.30, 1.38]

[sysid.validation]
sim_mae_m = 0.12
baseline_sim_mae_m = 0.15
nrmse_u = 0.1
nrmse_v = 0.2
nrmse_r = 0.3
"""


def hostile_import(root: Path) -> Path:
    """An import folder of a bag whose topic and frame id are HTML."""
    from bags import odom_stream, write_rosbag2

    from fieldkit.io import open_recording
    from fieldkit.io.export import export_tables
    from fieldkit.io.readers.typestores import default_store

    bag = root / "hostile_bag"
    write_rosbag2(bag, [odom_stream(default_store("cdr"), topic="/<script>alert(1)</script>", n=40,
                                    frames=("<img src=x onerror=alert(2)>",))])
    out = root / "hostile_import"
    export_tables(open_recording([bag]), out)
    return out


#: What the counterfactual replay adds to ``differences.<ctrl>`` and the top level (issue 18's contract).
VERDICT_KEYS = {"mae_pct_vs_logged": -8.0, "effort_pct_vs_logged": 1.3,
                "median": {"mae_pct": -19.0, "effort_pct": 2.4},
                "verdict": "resolved", "verdict_effort": "not resolved",
                "verdict_reason": "the MAE band clears zero by more than the closure error; the effort band does not"}
TRUST = {"closure_error_m": 0.0123, "noise_floor_m": 0.004, "closure_limit_m": 0.05, "trustworthy": True,
         "reasons": ["closure error 1.2 cm is within the 5 cm limit set by the odometry noise"]}


def demo_folder(root: Path, verdicts: bool = True) -> tuple[Path, dict]:
    """A demo result folder as ``fieldkit demo`` lays it out: an import, an identification and a replay (with the
    counterfactual verdicts and the trust block when ``verdicts``)."""
    from fieldkit.io.export import export_tables
    from fieldkit.results.files import read_result

    out = root / "demo"
    out.mkdir(parents=True)
    export_tables(sim(1), out / "paper_run")
    (out / "identified.toml").write_text(IDENTIFIED_TOML)
    replay, _ = replay_folder(out, "replay")
    result = read_result(replay)
    if verdicts:
        result["differences"]["mpc-cbf"].update(VERDICT_KEYS)
        result["trust"] = TRUST
    write_result(replay, "replay", result)
    demo = {"parts": {"import": "paper_run", "identify": "identified.toml", "replay": "replay"},
            "replay": result}
    write_result(out, "demo", demo)
    return out, result
