"""The frozen result of a replay, its JSON summary and its result folder."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import pandas as pd

from fieldkit.recording.recording import Recording

__all__ = ["ReplayResult", "check_replaceable"]


def check_replaceable(out_dir: Path, kind: str = "replay") -> None:
    """Refuse to replace a folder that is neither new, empty nor an earlier ``kind`` result fieldkit wrote.

    Raises:
        ConfigError: the parent is missing, or ``out_dir`` holds something else (see
            :func:`fieldkit.atomic.owner.check_folder`).
    """
    from fieldkit.atomic.owner import check_folder, check_parent
    from fieldkit.atomic.temporaries import recover_hidden

    check_parent(out_dir, writable=False)
    recover_hidden(out_dir)
    check_folder(out_dir, kind)


@dataclass(frozen=True)
class ReplayResult:
    """What a replay found, and every run it made.

    Attributes:
        mode: ``"closed-loop"`` or ``"open-loop"``.
        source: Path of the replayed recording (or its description).
        logged_controller: Name of the controller that ran (closure reference), or None.
        controllers: The counterfactual controllers, by registered name.
        runs: Recording of every run: ``logged``, ``closure`` (closed loop), one per controller.
        metrics: Per run, the summary of :meth:`to_dict` ``runs`` (tracking metrics as in
            ``fieldkit simulate``; open loop: command differences).
        differences: Per counterfactual controller, MAE and effort change against the
            closure run [%] (``mae_pct``, ``effort_pct``; against the raw log: ``*_vs_logged``),
            the median and 95 % band (``band95``: twin-calibrated with ``calibrate``, else the
            parameter ensemble's; ``band95_parameters``), ``verdict``, ``verdict_effort`` and
            ``verdict_reason`` (:mod:`fieldkit.replay.trust`).
        closure_error_m: Position MAE of the closure run against the best estimate of the true
            trajectory (``info["trust"]`` has the noise floor and the error against the raw log), or None.
        disturbance: The reconstructed disturbance (inertial ``X, Y, N``, plus the
            ``*_true`` columns for simulated recordings), or None.
        disturbance_rms_error: RMS error of the reconstruction against the truth, or None.
        ensemble: One row per (member, run) of the ensemble, or None.
        params: Parameter file used, or None for the paper's parameters.
        t_start_s: Start of the metrics window [s].
        info: Further facts: ``trust`` (closure error, noise floor, limit, reasons), ``calibration``
            (the twins), ``controller_settings`` (what ran and where each setting came from),
            ``current_estimate``, the smoothing window, the CBF's w̄, the band of the closure error.
    """

    mode: str
    source: str
    logged_controller: str | None
    controllers: tuple[str, ...]
    runs: Mapping[str, Recording]
    metrics: Mapping[str, Mapping[str, Any]]
    differences: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    closure_error_m: float | None = None
    disturbance: pd.DataFrame | None = None
    disturbance_rms_error: Mapping[str, float] | None = None
    ensemble: pd.DataFrame | None = None
    params: str | None = None
    t_start_s: float = 0.0
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "controllers", tuple(self.controllers))
        for name in ("runs", "metrics", "differences", "info"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))
        if self.disturbance is not None:
            object.__setattr__(self, "disturbance", self.disturbance.copy())
        if self.ensemble is not None:
            object.__setattr__(self, "ensemble", self.ensemble.copy())

    @property
    def ensemble_size(self) -> int | None:
        return None if self.ensemble is None else int(self.ensemble["member"].nunique())

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary (``fieldkit replay --json``; ``result.json`` of the folder)."""
        rms = self.disturbance_rms_error
        return {"closure_error_m": self.closure_error_m,
                "disturbance_rms_error": None if rms is None else dict(rms),
                "runs": {k: dict(v) for k, v in self.metrics.items()},
                "differences": {k: dict(v) for k, v in self.differences.items()},
                "source": self.source, "mode": self.mode, "logged_controller": self.logged_controller,
                "controllers": list(self.controllers), "params": self.params, "ensemble": self.ensemble_size,
                "t_start_s": self.t_start_s, **{k: v for k, v in self.info.items()}}

    def summary_lines(self) -> list[str]:
        """A few human-readable lines: every run, the closure error and every difference with its band."""
        lines = []
        if self.mode == "open-loop":
            logged = next(iter(self.metrics.values()), {}).get("logged_effort_n")
            lines.append(f"open-loop replay of {self.source}: logged effort {logged:.2f} N" if logged is not None
                         else f"open-loop replay of {self.source}")
            for name, m in self.metrics.items():
                rms = ", ".join(f"{x:.3f}" for x in m["rms_diff_n"])
                lines.append(f"  {name:<18} RMS difference to the logged commands f1..f4 [{rms}] N, "
                             f"effort {m['effort_n']:.2f} N{_failures(m)}")
            return lines
        lines.append(f"closed-loop replay of {self.source} (logged controller {self.logged_controller}, "
                     f"{self.ensemble_size or 0} ensemble members)")
        for name, m in self.metrics.items():
            extra = ""
            if "band95" in m:
                lo, hi = m["band95"]["mae_m"]
                extra = f" (95 % band {lo:.4f}–{hi:.4f})"
            relaxed = f", {m['relaxed_steps']} relaxed step(s)" if "relaxed_steps" in m else ""
            lines.append(f"  {name:<18} MAE {m['mae_m']:.4f} m{extra}, effort {m['effort_n']:.2f} N{relaxed}"
                         f"{_failures(m)}")
        closure_m = float("nan") if self.closure_error_m is None else self.closure_error_m
        trust = self.info.get("trust") or {}
        if "noise_floor_m" in trust:
            closure = (f"closure error {closure_m:.4f} m (the logged controller replayed vs the best estimate of the "
                       f"true track; the log's own noise floor {trust['noise_floor_m']:.4f} m, vs the raw log "
                       f"{trust['closure_error_vs_log_m']:.4f} m)")
        else:
            closure = f"closure error {closure_m:.4f} m (the logged controller replayed vs the log)"
        if "closure_error_band95_m" in self.info:
            lo, hi = self.info["closure_error_band95_m"]
            closure += f", 95 % band {lo:.4f}–{hi:.4f} m"
        lines.append(closure)
        how = self.info.get("reconstruction") or {}
        if how:
            note = f": {how['imu_note']}" if how.get("imu_note") else ""
            source = "the odometry fused with the IMU" if how.get("method") == "imu+odometry" else "the odometry alone"
            lines.append(f"disturbance reconstructed from {source}{note}")
        if self.disturbance_rms_error is not None:
            e = self.disturbance_rms_error
            lines.append(f"reconstructed disturbance vs truth: RMS error {100 * e['force_rel']:.1f} % of the force "
                         f"(X {e['X_n']:.3f} N, Y {e['Y_n']:.3f} N, N {e['N_nm']:.3f} N m)")
        for name, d in self.differences.items():
            text = (f"{name} vs {self.logged_controller} (closure replay): MAE {d['mae_pct']:+.1f} %, effort {d['effort_pct']:+.1f} % "
                    f"(closure error {100 * closure_m:.1f} cm)")
            if d.get("band95"):
                (a, b), (c, e2) = d["band95"]["mae_pct"], d["band95"]["effort_pct"]
                how = f" ({d['band_method']})" if d.get("band_method") else ""
                text += f", 95 % band{how} MAE {a:+.2f} to {b:+.2f} %, effort {c:+.2f} to {e2:+.2f} %"
            if d.get("verdict"):
                text += f" -> MAE: {d['verdict'].upper()}, effort: {d['verdict_effort'].upper()}"
            lines.append(text)
            if d.get("verdict_reason"):
                lines.append(f"  ({d['verdict_reason']})")
        for name, d in self.differences.items():
            if d.get("mae_pct_vs_logged") is not None:
                lines.append(f"{name} vs the raw log: MAE {d['mae_pct_vs_logged']:+.1f} %, effort "
                             f"{d['effort_pct_vs_logged']:+.1f} % (includes the model's closure error)")
        settings = self.info.get("controller_settings") or {}
        for name, s in settings.items():
            cbf = s.get("cbf")
            if cbf:
                src = s["sources"].get("cbf.w_bar", "?")
                lines.append(f"{name} replayed with c {cbf['c']} m, k {cbf['k']}, w_bar {cbf['w_bar']:.4g} m/s^2, "
                             f"barrier {cbf['barrier']} (w_bar from: {src})")
        return lines

    def save(self, out_dir: str | Path, bags: bool = True, executor: Any = None) -> Path:
        """Write the replay folder: ``result.json``, ``runs/<name>/``, ``disturbance.parquet``,
        ``ensemble.parquet`` and (``bags``) ``bags/<name>/`` as rosbag2-MCAP; atomic as a folder.

        With an ``executor`` whose workers are other processes (:mod:`fieldkit.study.beside`), every other
        bag is written there while this process writes the rest; the files are the same."""
        from fieldkit.atomic.store import atomic_parquet, replace_dir
        from fieldkit.recording.store import save_recording
        from fieldkit.results.types import ReplaySummary
        from fieldkit.study.beside import Beside, runs_elsewhere

        out_dir = Path(out_dir)
        check_replaceable(out_dir)
        with replace_dir(out_dir, "replay") as tmp:
            here: list[tuple[Recording, Path]] = []
            writing = None
            if bags:
                (tmp / "bags").mkdir()
                here = [(rec, tmp / "bags" / name) for name, rec in self.runs.items()]
                if runs_elsewhere(executor):
                    writing, here = Beside(executor, _write_bag, here[1::2]), here[0::2]
            (tmp / "runs").mkdir()
            for name, rec in self.runs.items():
                save_recording(rec, tmp / "runs" / name)
            if self.disturbance is not None:
                atomic_parquet(self.disturbance, tmp / "disturbance.parquet")
            if self.ensemble is not None:
                atomic_parquet(self.ensemble, tmp / "ensemble.parquet")
            for job in here:
                _write_bag(job)
            if writing is not None:
                writing.result()
            ReplaySummary.from_dict(self.to_dict()).save(tmp)
        return out_dir


def _write_bag(job: tuple[Recording, Path]) -> Path:
    """One run as a rosbag2-MCAP bag (exact odometry), as the replay folder keeps it."""
    from fieldkit.io.writers import write_recording

    rec, path = job
    return write_recording(rec, path, format="rosbag2-mcap", odom_noise=False)


def _failures(m: Mapping[str, Any]) -> str:
    n = m.get("failed_solves") or 0
    return f"; {n} FAILED SOLVE(S): fallback commands, not comparable" if n else ""
