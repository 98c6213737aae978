"""The README's front part quotes numbers; each comes from a committed result file under reports/ and this test
fails when the README and those files disagree (so a re-run that moves a number moves the README with it)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _front() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return " ".join(text[:text.index("## Tour of the CLI")].split())   # one line: wrapping does not matter


def _signed(v: float, digits: int) -> str:
    return f"{v:+.{digits}f}".replace("-", "−")


def _demo_phrases() -> list[str]:
    report = json.loads((ROOT / "reports" / "demo_report.json").read_text())
    n = report["numbers"]
    replay = report["data"]["result"]["replay"]
    d = replay["differences"]["mpc-cbf"]
    k = "replay.differences.mpc-cbf"
    assert n[f"{k}.mae_pct"] == d["mae_pct"]                     # the page's number is the replay's

    def band(what: str) -> str:                                   # as the page shows it: 2 digits if narrow
        lo, hi = n[f"{k}.band95.{what}_pct.lo"], n[f"{k}.band95.{what}_pct.hi"]
        digits = 2 if abs(hi - lo) < 1.0 else 1
        return f"{_signed(lo, digits)} to {_signed(hi, digits)} %"

    return [
        f"the MAE by **{_signed(n[f'{k}.mae_pct'], 1)} %** (95 % band {band('mae')}), verdict *{d['verdict']}*",
        f"for **{_signed(n[f'{k}.effort_pct'], 1)} %** effort (band {band('effort')}), *{d['verdict_effort']}*",
        f"closure error is **{100 * n['replay.closure_error_m']:.2f} cm** against the best estimate of the track "
        f"({100 * n['replay.trust.closure_error_vs_log_m']:.2f} cm against the raw log, whose own noise floor is "
        f"{100 * n['replay.trust.noise_floor_m']:.2f} cm), within the {100 * n['replay.trust.closure_limit_m']:g} cm "
        "limit",
        f"against the raw log the MAE change is {_signed(n[f'{k}.mae_pct_vs_logged'], 1)} %",
        f"{100 * n['replay.disturbance_rms_error.force_rel']:.1f} % RMS from the simulator's truth",
        "the band comes from the " + str(d["band_method"]),
        "using the **identified** parameters" if replay.get("params") else "using the paper's parameters",
    ]


def _reproduce_phrases() -> list[str]:
    report = json.loads((ROOT / "reports" / "reproduce" / "report.json").read_text())
    table = {row[0]: row[1:] for s in report["sections"] for t in s["tables"]
             if list(t["columns"][:3]) == ["quantity", "paper", "fieldkit"] for row in t["rows"]}

    def fk(q: str, i: int = 1) -> float:          # 0 paper, 1 fieldkit, 2 min over seeds, 3 max over seeds
        return float(table[q][i])

    def half(v: float) -> str:                     # to the nearest 0.5, as the README rounds a range
        return f"{round(2 * v) / 2:g}"

    mae, eff = "sweep: mean MAE change, MPC-CBF vs MPC", "sweep: mean effort change, MPC-CBF vs MPC"
    n = report["numbers"]
    pairs = int(fk("sweep: independent (scale, seed) pairs where MPC-CBF has the lower MAE"))
    efforts = (fk("sweep: mean effort change, stiff NMPC vs MPC"), fk("sweep: mean effort change, weighted CBF vs MPC"))
    return [
        f"over {n['sweep.scales']} disturbance scales × {n['sweep.seeds']} seeds",
        f"lowers the MAE of the MPC in all {pairs} independent (scale, seed) pairs (sign test p = "
        f"{fk('sweep: sign-test p-value of that count'):.0e})",
        f"by {-fk(mae):.1f} % on average (95 % interval "
        f"{-fk('sweep: 95 % interval of that mean over the pairs, high'):.1f}–"
        f"{-fk('sweep: 95 % interval of that mean over the pairs, low'):.1f} %; {-fk(mae, 3):.1f}–{-fk(mae, 2):.1f} % "
        f"for each seed's sweep alone; paper: {-fk(mae, 0):.1f} %)",
        f"for {fk(eff):.1f} % more effort ({fk(eff, 2):.1f}–{fk(eff, 3):.1f} %; paper: {fk(eff, 0):.1f} %)",
        f"peaks at about {fk('sweep: largest MAE reduction over the scales'):.0f} % near scale "
        f"{fk('sweep: scale of the largest MAE reduction'):g}",
        f"the stiff NMPC (position weights 100) {_signed(fk('sweep: mean MAE change, stiff NMPC vs MPC'), 1)} % MAE",
        f"the acceleration-weighted CBF filter {_signed(fk('sweep: mean MAE change, weighted CBF vs MPC'), 1)} %",
        f"each for about {half(min(efforts))}–{half(max(efforts))} % more effort",
    ]


@pytest.mark.parametrize("phrase", _demo_phrases() + _reproduce_phrases())
def test_readme_quotes_the_committed_results(phrase: str) -> None:
    assert phrase in _front(), f"README.md does not say (as reports/ does): {phrase!r}"


def test_readme_pictures_exist() -> None:
    front = (ROOT / "README.md").read_text(encoding="utf-8").split("## Tour of the CLI")[0]
    pictures = [line.split("](", 1)[1].split(")", 1)[0] for line in front.splitlines() if line.startswith("![")]
    assert len(pictures) >= 4
    for p in pictures:
        assert (ROOT / p).is_file() and (ROOT / p).read_bytes().startswith(b"\x89PNG"), p
