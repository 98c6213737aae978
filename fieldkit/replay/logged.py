"""What a log says about its run: the reference it followed, the controller that flew, its failed solves.

Shared by the counterfactual replay, the open-loop replay and the twin
calibration (:mod:`fieldkit.replay.calibrate`), below all three.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.recording.recording import STATE_COLUMNS, Recording
from fieldkit.sim.reference import SinePathTable, TableReference, fit_sine_path

__all__ = ["logged_reference", "logged_controller_name", "failed_solves", "reference_for", "shifted"]


def logged_reference(rec: Recording, t0: float = 0.0) -> TableReference:
    """The logged reference as a reference object, times counted from ``t0``.

    Past its last sample the path continues at its last velocity (along the
    sine, for a sine path): the log ends, the mission did not, and an NMPC's
    4 s horizon at the end of a replay would otherwise see a boat asked to stop.

    Raises:
        RecordingError: The recording has no (usable) reference table.
    """
    if not rec.has("reference"):
        raise RecordingError("the recording has no reference table: the replay needs the reference the boat "
                             "was asked to follow (map the reference topic)")
    ref = rec.table("reference")[list(STATE_COLUMNS)].dropna()
    if len(ref) < 2:
        raise RecordingError("the reference table has fewer than two usable samples")
    return TableReference.from_arrays(ref.index.to_numpy(float) - t0, ref.to_numpy(float), name="logged",
                                      end="continue")


def logged_controller_name(rec: Recording, given: str | None = None) -> str:
    """The controller that ran: ``given``, else the name in the recording's controller info."""
    name = given or rec.meta.get("controller")
    if not name:
        raise RecordingError("the recording does not say which controller ran (no controller info topic); "
                             "name the logged controller to measure the closure error")
    return str(name)


def failed_solves(rec: Recording) -> int:
    """Controller steps whose solver failed: an NMPC fallback, or a CBF filter QP that OSQP did not solve.

    Such a step applied a fallback command, not the controller's: a run with
    any is flagged (``solver_failed``) rather than compared as if it were clean.
    """
    if not rec.has("controller"):
        return 0
    table = rec.table("controller")
    failed = np.zeros(len(table), bool)
    if "status" in table:
        failed |= table["status"].astype(str).str.contains("fallback").to_numpy()
    if "qp_status" in table:
        failed |= table["qp_status"].astype(str).str.startswith("OSQP").to_numpy()
    return int(failed.sum())


def reference_for(ref: TableReference, deployed: Any, fits: dict[bytes, Any] | None = None
                  ) -> TableReference | SinePathTable:
    """The logged reference, with its sine path function when a deployed CBF's barrier asks for one.

    ``fits`` keeps the fits of the references seen before, by their samples: a replay of several
    recordings with one reference (the twin logs of a calibration) fits the sine once."""
    from dataclasses import replace

    kinds = {d.cbf.barrier for d in deployed if d.cbf is not None}
    if not kinds & {"auto", "sine-path"}:
        return ref
    if fits is None:
        fitted = fit_sine_path(ref)
    else:  # the fit is a function of the samples alone
        ts, cols, _ = ref._arrays
        key = b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in (ts, cols[0], cols[1]))
        if key not in fits:
            fits[key] = fit_sine_path(ref)
        fitted = None if fits[key] is None else replace(fits[key], table=ref)
    if fitted is None and "sine-path" in kinds:
        raise RecordingError("the deployed CBF's barrier is 'sine-path', but the logged reference is not a sine "
                             "(y = A sin(k x + phi) within 1 mm): set [cbf] barrier = \"cross-track\"")
    return fitted or ref


def shifted(rec: Recording, t0: float) -> Recording:
    """``rec`` with every table's times moved by ``t0`` [s] (a run simulated from 0 put on the log's clock)."""
    import pandas as pd

    if t0 == 0.0:
        return rec
    tables = {}
    for role, df in rec.tables.items():
        df = df.copy()
        df.index = pd.Index(df.index.to_numpy(float) + t0, name="t_s")
        tables[role] = df
    return Recording(tables, rec.meta, rec.findings)
