"""The day after a trial, end to end on the bundled recordings (``fieldkit demo``).

1. inspect ``recordings/paper_run`` (topics, rates, audit);
2. import it (aligned tables, audit) into ``DIR/paper_run``;
3. identify the boat from ``recordings/excitation_run.mcap`` into ``DIR/identified.toml``;
4. replay the logged MPC run with MPC and MPC-CBF into ``DIR/replay`` (with the closure error);
5. report everything into ``DIR/report/report.html`` and a Rerun recording ``DIR/demo.rrd``.

``DIR/result.json`` (kind ``demo``) lists the parts, so ``fieldkit report DIR`` renders it again.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fieldkit.errors import ConfigError

__all__ = ["DemoResult", "run_demo", "default_recordings_dir", "DEMO_CONTROLLERS"]

#: The counterfactual controllers of the demo's replay.
DEMO_CONTROLLERS = ("mpc", "mpc-cbf")
_STEPS = 5


@dataclass(frozen=True)
class DemoResult:
    """Where the demo put its outputs, and the headline numbers."""

    out_dir: Path
    report: Path
    rrd: Path
    params: Path
    replay: Path
    summary: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"out_dir": str(self.out_dir), "report": str(self.report), "rrd": str(self.rrd),
                "params": str(self.params), "replay": str(self.replay), "summary": self.summary,
                "timings_s": self.timings_s}


def default_recordings_dir() -> Path:
    """The ``recordings/`` folder of a fieldkit checkout (beside the package), else ``./recordings``."""
    beside = Path(__file__).resolve().parent.parent / "recordings"
    return beside if beside.is_dir() else Path("recordings")


def run_demo(out_dir: str | Path, recordings: str | Path | None = None,
             progress: Callable[[int, int, str], None] | None = None) -> DemoResult:
    """Run the whole day-after-the-trial job into ``out_dir`` (replaced as a whole when it completes).

    Args:
        out_dir: Output folder; an earlier demo there is replaced only once the new one is complete.
        recordings: Folder with ``paper_run/`` and ``excitation_run.mcap`` (default: the bundled ones).
        progress: Called as ``progress(step, steps, what)`` before each step.
    """
    from fieldkit.io import open_recording
    from fieldkit.io.audit import inspect_recording
    from fieldkit.io.export import export_tables
    from fieldkit.io.store import replace_dir, write_result
    from fieldkit.report import render_report
    from fieldkit.sysid import identify

    rec_dir = Path(recordings) if recordings is not None else default_recordings_dir()
    paper, excitation = rec_dir / "paper_run", rec_dir / "excitation_run.mcap"
    for p in (paper, excitation):
        if not p.exists():
            raise ConfigError(f"the demo needs the bundled recording {p} (run it from a fieldkit checkout, or "
                              "regenerate the recordings with scripts/make_recordings.py)")
    out_dir = Path(out_dir)
    if out_dir.is_dir() and any(out_dir.iterdir()) and not _is_demo(out_dir):
        raise ConfigError(f"cannot write the demo into {out_dir}: it is a non-empty folder that holds no earlier "
                          "demo; choose a new or empty folder")
    say = progress or (lambda step, steps, what: None)
    timings: dict[str, float] = {}

    def timed(name: str, step: int, what: str, fn: Callable[[], Any]) -> Any:
        say(step, _STEPS, what)
        start = time.perf_counter()
        value = fn()
        timings[name] = round(time.perf_counter() - start, 3)
        return value

    with replace_dir(out_dir) as tmp:
        inspection = timed("inspect", 1, f"inspect {paper}", lambda: inspect_recording([paper]))
        logged = timed("import", 2, f"import {paper}", lambda: open_recording([paper]))
        export_tables(logged, tmp / "paper_run")
        fit = timed("identify", 3, f"identify the boat from {excitation}",
                    lambda: identify(open_recording([excitation])))
        fit.save(tmp / "identified.toml", source=str(excitation))
        replay = timed("replay", 4, "replay the logged run with " + " and ".join(DEMO_CONTROLLERS),
                       lambda: _replay(paper, logged, fit.params, tmp / "replay"))
        write_result(tmp, "demo", {"parts": {"import": "paper_run", "identify": "identified.toml",
                                             "replay": "replay"},
                                   "identify_recording": str(excitation),
                                   "inspect": {"format": inspection.get("format"),
                                               "message_count": inspection.get("message_count"),
                                               "topics": len(inspection.get("topics") or [])},
                                   "replay": replay})
        timed("report", 5, "write the report and the Rerun recording",
              lambda: render_report(tmp, tmp / "report", rrd=tmp / "demo.rrd"))
    return DemoResult(out_dir, out_dir / "report" / "report.html", out_dir / "demo.rrd", out_dir / "identified.toml",
                      out_dir / "replay", replay, timings)


def _is_demo(path: Path) -> bool:
    from fieldkit.errors import RecordingError
    from fieldkit.io.store import read_result

    try:
        return read_result(path).get("kind") == "demo"
    except RecordingError:
        return False


def _replay(source: Path, logged: Any, params: Any, out: Path) -> dict[str, Any]:
    """Closed-loop replay of the logged run under :data:`DEMO_CONTROLLERS`; returns the replay's summary.

    TODO(lead): at merge, replace the body with the replay library of issue 8, e.g.
    ``fieldkit.replay.replay(logged, controllers=DEMO_CONTROLLERS, params=params, out=out)`` (it reconstructs
    the disturbance from the log and writes the same result folder). Until then this stand-in re-simulates
    the paper scenario with the seed the bundled recording was made with (the generated disturbance, not a
    reconstructed one) and writes the result folder of the contract with ``"stand_in": true``.
    """
    try:  # the replay library, when it is installed (issue 8)
        from fieldkit import replay as replay_lib  # type: ignore[attr-defined]
    except ImportError:
        replay_lib = None
    if replay_lib is not None and hasattr(replay_lib, "replay_to_folder"):  # pragma: no cover - after the merge
        return dict(replay_lib.replay_to_folder(source, out, controllers=DEMO_CONTROLLERS, params=params))
    return _simulated_replay(source, logged, params, out)


def _simulated_replay(source: Path, logged: Any, params: Any, out: Path) -> dict[str, Any]:
    from fieldkit.control.registry import make_controller
    from fieldkit.io.store import replace_dir, save_recording, write_result
    from fieldkit.metrics import compare_runs, position_mae, tracking_metrics
    from fieldkit.sim import get_scenario, simulate
    from fieldkit.sim.bounds import disturbance_bound

    t_start = 15.0
    scale = float(logged.meta.get("scale") or 1.0) if hasattr(logged, "meta") else 1.0
    scenario = get_scenario("paper", scale)
    seed = 2024  # the seed of recordings/paper_run (scripts/make_recordings.py)
    logged_ctrl = str(_logged_controller(logged) or "mpc")
    runs = {"logged": logged}
    bound = disturbance_bound(scenario, params)
    for name in dict.fromkeys([logged_ctrl, *DEMO_CONTROLLERS]):
        ctrl = make_controller(name, params, disturbance_bound=bound)  # used by the CBF filters only
        rec = simulate(ctrl, scenario, seed=seed, params=params)
        runs["closure" if name == logged_ctrl else name] = rec
        if name == logged_ctrl and name in DEMO_CONTROLLERS:
            runs[name] = rec
    metrics = {n: tracking_metrics(r, t_start) for n, r in runs.items()}
    st_log, st_cl = logged.table("state"), runs["closure"].table("state")
    import numpy as np

    cx = np.interp(st_log.index, st_cl.index, st_cl["x"])
    cy = np.interp(st_log.index, st_cl.index, st_cl["y"])
    closure = position_mae(st_log["x"] - cx, st_log["y"] - cy)
    diffs = compare_runs({n: m.to_dict() for n, m in metrics.items()}, "logged", keys=("mae_m", "effort_n"))
    summary = {"closure_error_m": closure, "disturbance_rms_error": None,
               "runs": {n: {k: v for k, v in m.to_dict().items() if k != "t_start_s"} for n, m in metrics.items()},
               "differences": {n: {"mae_pct": d["mae_m_pct"], "effort_pct": d["effort_n_pct"], "band95": None}
                               for n, d in diffs.items() if n in DEMO_CONTROLLERS},
               "source": str(source), "mode": "closed-loop", "logged_controller": logged_ctrl,
               "controllers": list(DEMO_CONTROLLERS), "params": "identified.toml", "ensemble": None,
               "t_start_s": t_start, "stand_in": True}
    with replace_dir(out) as tmp:
        (tmp / "runs").mkdir()
        for n, r in runs.items():
            save_recording(r, tmp / "runs" / n)
        write_result(tmp, "replay", summary)
    return summary


def _logged_controller(rec: Any) -> str | None:
    """The controller name the recording's ``/controller/info`` carries (``meta["controller"]``), if any."""
    name = rec.meta.get("controller") if hasattr(rec, "meta") else None
    return str(name) if name else None
