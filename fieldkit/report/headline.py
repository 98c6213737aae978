"""The block every result report opens with: the question, the answer with its band and verdict, the closure
error beside it, and one sentence on what limits trust.

One definition of "vs" everywhere: a counterfactual is compared with the
**closure replay** — the logged controller replayed with the same model in the
same reconstructed water — so the model's and the reconstruction's errors
cancel; that is ``differences.<ctrl>.mae_pct`` / ``effort_pct`` of
``result.json``. The difference against the raw log is a second, labelled
column (``mae_pct_vs_logged``, or from the replay's own run metrics when the
result predates that key). Verdicts (``verdict``, ``verdict_effort``,
``verdict_reason``) and the ``trust`` block are shown when the result has
them; an older result shows its point estimate, median and band without a
verdict, and flags a tracking difference smaller than the closure error.
The builders take the typed result (:class:`~fieldkit.results.types.ReplaySummary`, ``SweepSummary``) and read
its fields as attributes; what those fields hold (per run, per controller) is read as the file has it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from fieldkit.report.document import Cell, ReportBuilder, Section, Table

if TYPE_CHECKING:
    from fieldkit.results.types import ReplaySummary, SweepSummary

__all__ = ["replay_answer", "sweep_answer", "VS_CLOSURE", "VS_LOG", "band_of"]

VS_CLOSURE = "vs closure replay"
VS_LOG = "vs log"


def band_of(band: Any, key: str) -> tuple[float, float] | None:
    """The ``[lo, hi]`` of ``band[key]`` (a pair or ``{"lo", "hi"}``), or None."""
    if not isinstance(band, Mapping):
        return None
    v = band.get(key)
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v):
        return float(v[0]), float(v[1])
    if isinstance(v, Mapping) and "lo" in v and "hi" in v:
        return float(v["lo"]), float(v["hi"])
    return None


def _vs_log(result: ReplaySummary, name: str, d: Mapping[str, Any], what: str) -> float | None:
    """The counterfactual's change against the raw log [%]: the result's key, else from its run metrics."""
    if d.get(f"{what}_pct_vs_logged") is not None:
        return float(d[f"{what}_pct_vs_logged"])
    runs = result.runs or {}
    col = "mae_m" if what == "mae" else "effort_n"
    a, b = (runs.get(name) or {}).get(col), (runs.get("logged") or {}).get(col)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b:
        from fieldkit.metrics import pct_change

        return float(pct_change(float(a), float(b)))
    return None


def _band_cells(b: ReportBuilder, key: str, d: Mapping[str, Any], what: str) -> tuple[list[Cell], Cell]:
    """The band as words for the answer line and as one table cell (with the median when there is one)."""
    bnd = band_of(d.get("band95"), f"{what}_pct")
    median = (d.get("median") or {}).get(f"{what}_pct") if isinstance(d.get("median"), Mapping) else None
    if bnd is None:
        return [], "no ensemble"
    digits = 2 if abs(bnd[1] - bnd[0]) < 1.0 else 1     # a narrow band keeps its width visible
    lo = b.num(f"{key}.band95.{what}_pct.lo", bnd[0], digits, signed=True)
    hi = b.num(f"{key}.band95.{what}_pct.hi", bnd[1], digits, signed=True)
    words: list[Cell] = [" (95 % band ", lo, " to ", hi, " %"]
    if median is not None:
        words += [", median ", b.num(f"{key}.median.{what}_pct", median, digits, signed=True), " %"]
    words.append(")")
    return words, (f"{bnd[0]:+.{digits}f} … {bnd[1]:+.{digits}f}"
                   + (f" (median {float(median):+.{digits}f})" if median is not None else ""))


def _below_closure(result: ReplaySummary, d: Mapping[str, Any]) -> bool:
    """Whether the MAE difference in metres is smaller than the closure error (an older result's only flag)."""
    closure = result.closure_error_m
    base = ((result.runs or {}).get("closure") or {}).get("mae_m")
    pct = d.get("mae_pct")
    if not (isinstance(closure, (int, float)) and isinstance(base, (int, float)) and isinstance(pct, (int, float))):
        return False
    return abs(float(pct)) / 100.0 * float(base) < float(closure)


def _trust_sentence(result: ReplaySummary, diffs: Mapping[str, Mapping[str, Any]]) -> str:
    trust = result.trust
    method = next((str(d["band_method"]) for d in diffs.values() if d.get("band_method")), None)
    if isinstance(trust, Mapping):
        reasons = [str(r) for r in trust.get("reasons") or []]
        if reasons:
            return "What limits trust: " + reasons[0].rstrip(".") + "."
        if trust.get("trustworthy"):
            if method and "parameter" in method:
                band = ("the 95 % band is from the parameter ensemble only: it covers the identified parameters' "
                        "uncertainty, not the log's noise or the reconstruction's error")
            elif method and "twin" in method:
                band = ("the 95 % band is twin-calibrated: it carries the replay's own error as simulated twins of "
                        "this run show it, and assumes the real water behaves like theirs")
            elif method:
                band = f"the 95 % band is from the {method}"
            else:
                band = "a difference is resolved only when its 95 % band excludes zero"
            return ("What limits trust: the closure error is within its limit, so the replay reproduces the run; "
                    f"{band}.")
    reason = next((str(d["verdict_reason"]) for d in diffs.values() if d.get("verdict_reason")), None)
    if reason:
        return "What limits trust: " + reason.rstrip(".") + "."
    return ("What limits trust: the closure error — how far the replayed logged controller ends from the log — bounds "
            "what this replay resolves; a tracking difference smaller than it is within the replay's own error.")


def replay_answer(b: ReportBuilder, result: ReplaySummary, figures: tuple = ()) -> Section:
    """The headline of a closed-loop replay: question, answer per controller with band and verdict, closure error,
    trust; then the answer table (vs closure replay first, vs log second) and ``figures`` (the ensemble)."""
    diffs = {str(k): dict(v) for k, v in (result.differences or {}).items()}
    logged = str(result.logged_controller or "the logged controller")
    names = ", ".join(diffs) or "another controller"
    question: tuple[Cell, ...] = (f"Question: would {names} have tracked the reference closer than {logged} did, and "
                                  "at what effort, in the same water (the disturbance reconstructed from the log)?",)
    closure = result.closure_error_m
    trust = result.trust if isinstance(result.trust, Mapping) else {}
    lines: list[tuple[Cell, ...]] = [question]
    rows = []
    for name, d in diffs.items():
        key = f"differences.{name}"
        mae = b.num(f"{key}.mae_pct", d.get("mae_pct"), 1, "%", signed=True)
        eff = b.num(f"{key}.effort_pct", d.get("effort_pct"), 1, "%", signed=True)
        mae_band, mae_cell = _band_cells(b, key, d, "mae")
        eff_band, eff_cell = _band_cells(b, key, d, "effort")
        verdict, verdict_e = d.get("verdict"), d.get("verdict_effort")
        line: list[Cell] = [f"Answer: {name} {VS_CLOSURE}: MAE ", mae, " %", *mae_band]
        if verdict:
            line += [" — ", str(verdict)]
        elif _below_closure(result, d):
            line += [" — smaller than the closure error"]
        line += ["; effort ", eff, " %", *eff_band]
        if verdict_e:
            line += [" — ", str(verdict_e)]
        lines.append(tuple(line + ["."]))
        vs_mae, vs_eff = _vs_log(result, name, d, "mae"), _vs_log(result, name, d, "effort")
        rows.append((name, mae, mae_cell, str(verdict or ("below closure error" if _below_closure(result, d) else "–")),
                     eff, eff_cell, str(verdict_e or "–"),
                     b.num(f"{key}.mae_pct_vs_logged", vs_mae, 1, signed=True),
                     b.num(f"{key}.effort_pct_vs_logged", vs_eff, 1, signed=True)))
    vs_log = trust.get("closure_error_vs_log_m") if trust else None
    closure_line: list[Cell] = ["Closure error ", b.num("closure_error_m", closure, 4, "m"), " m (the logged controller "
                                "replayed in the reconstructed water, against "
                                + ("the best estimate of the track" if vs_log is not None else "the log") + ")"]
    if vs_log is not None:
        closure_line += [", ", b.num("trust.closure_error_vs_log_m", vs_log, 4), " m against the raw log"]
    if trust:
        closure_line += ["; noise floor ", b.num("trust.noise_floor_m", trust.get("noise_floor_m"), 4), " m, limit ",
                         b.num("trust.closure_limit_m", trust.get("closure_limit_m"), 4), " m: ",
                         "trustworthy" if trust.get("trustworthy") else "not trustworthy"]
    lines.append(tuple(closure_line + ["."]))
    lines.append((_trust_sentence(result, diffs),))
    table = Table("The answer", ("controller", f"MAE {VS_CLOSURE} [%]", "95 % band [%]", "verdict",
                                 f"effort {VS_CLOSURE} [%]", "95 % band [%]", "verdict", f"MAE {VS_LOG} [%]",
                                 f"effort {VS_LOG} [%]"), tuple(rows),
                  f"{VS_CLOSURE}: against the logged controller replayed with the same model in the same water (the "
                  f"replay's answer); {VS_LOG}: against the raw log (includes the model's closure error). Negative "
                  "MAE change: the controller would have tracked closer.")
    return Section("Answer", paragraphs=tuple(lines), tables=(table,) if rows else (), figures=figures, role="answer")


def sweep_answer(b: ReportBuilder, result: SweepSummary, prefix: str = "sweep") -> Section:
    """The headline of a disturbance sweep (a simulation: there is no log, hence no closure error)."""
    summary = dict(result.summary or {})
    frac = summary.get("fraction_cbf_better")
    return Section("Answer", paragraphs=(
        ("Question: across disturbance scales and seeds, does MPC-CBF track closer than MPC, and at what effort?",),
        ("Answer: MPC-CBF vs MPC, mean MAE reduction ",
         b.num(f"{prefix}.mean_mae_reduction_pct", summary.get("mean_mae_reduction_pct"), 2), " %, mean effort "
         "increase ", b.num(f"{prefix}.mean_effort_increase_pct", summary.get("mean_effort_increase_pct"), 2),
         " %, MPC-CBF better in ", b.num(f"{prefix}.fraction_cbf_better_pct", 100 * frac if frac is not None
                                         else None, 0), " % of the points (band: the seeds' range in the figure)."),
        ("Closure error: not applicable — a simulated study, both controllers in the same generated water.",),
        ("What limits trust: the study is a simulation of the model; it says how the controllers compare on that "
         "model's boat, not on the logged one.",)), role="answer")
