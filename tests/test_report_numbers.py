"""The report's numbers as the page shows them: signs, digits, bands, the vs-log column and the trust line.

Fast, in-process tests of the headline (``report.headline``), the number cells (``report.model.Number``) and the
result sections' number rows, built from small hand-written result dictionaries whose expected text is written
out by hand — no simulation, so the mutation run (``make mutate``) can rerun them for every mutant.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from fieldkit.report import headline
from fieldkit.report.document import Number, ReportBuilder, Section
from fieldkit.report.headline import band_of
from fieldkit.report.render import render_markdown
from fieldkit.results.types import ReplaySummary, SweepSummary


def replay_answer(b: ReportBuilder, result: dict, figures: tuple = ()) -> Section:
    """The headline of the replay result whose ``result.json`` content is ``result`` (the typed summary of it)."""
    return headline.replay_answer(b, ReplaySummary.from_dict(result), figures)


def sweep_answer(b: ReportBuilder, result: dict, prefix: str = "sweep") -> Section:
    return headline.sweep_answer(b, SweepSummary.from_dict(result), prefix)


def _md(*sections: Section) -> str:
    b = ReportBuilder("t", "replay", "src")
    for s in sections:
        b.add(s)
    return render_markdown(b.build())


def _text(section: Section) -> str:
    b = ReportBuilder("t", "replay", "src")
    b.add(section)
    return render_markdown(b.build())


@pytest.mark.parametrize(("value", "digits", "signed", "text"), [
    (-12.345, 1, True, "-12.3"), (12.345, 1, True, "+12.3"), (-12.345, 2, False, "-12.35"), (0.5, 0, False, "0"),
    (3, 0, True, "+3"), (-3, 0, True, "-3"), (-3, 0, False, "-3"), (7, 2, False, "7"), (True, 1, False, "yes"),
    (False, 1, False, "no"), (None, 1, True, "–"), (math.nan, 1, True, "–"), (math.inf, 2, False, "–"),
    (-0.0004, 3, True, "-0.000"), (1.0, 4, False, "1.0000"),
])
def test_a_number_keeps_its_sign_and_digits(value, digits, signed, text):
    assert Number("k", value, digits, signed=signed).text == text


def test_the_builder_stores_full_precision_and_refuses_a_key_with_two_values():
    b = ReportBuilder("t", "replay", "src")
    n = b.num("a", -1.23456789, 2, "%", signed=True)
    assert (n.key, n.value, n.digits, n.unit, n.signed, n.text) == ("a", -1.23456789, 2, "%", True, "-1.23")
    assert b.num("a", -1.23456789).value == -1.23456789  # the same value again is fine
    assert b.num("i", 4).value == 4 and isinstance(b.num("i", 4).value, int)
    assert b.num("nan", math.nan).value != b.num("nan", math.nan).value  # NaN twice is the same number
    with pytest.raises(ValueError, match="registered twice"):
        b.num("a", 1.23456789)
    assert b.build().numbers == {"a": -1.23456789, "i": 4, "nan": pytest.approx(math.nan, nan_ok=True)}


def test_band_of_reads_pairs_and_lo_hi_and_nothing_else():
    assert band_of({"m": [-3, 2.5]}, "m") == (-3.0, 2.5)
    assert band_of({"m": {"lo": -1, "hi": 4}}, "m") == (-1.0, 4.0)
    assert band_of({"m": [1, 2, 3]}, "m") is None and band_of({"m": ["a", 1]}, "m") is None
    assert band_of({"m": {"lo": 1}}, "m") is None and band_of([1, 2], "m") is None and band_of({}, "m") is None


def _replay_result(**extra):
    result = {
        "logged_controller": "mpc",
        "closure_error_m": 0.0123,
        "runs": {"logged": {"mae_m": 0.40, "effort_n": 10.0}, "closure": {"mae_m": 0.50, "effort_n": 12.0},
                 "mpc-cbf": {"mae_m": 0.30, "effort_n": 15.0}},
        "differences": {"mpc-cbf": {"mae_pct": -40.0, "effort_pct": 25.0,
                                    "band95": {"mae_pct": [-52.25, -31.5], "effort_pct": [20.0, 20.5]},
                                    "median": {"mae_pct": -41.0, "effort_pct": 20.25}}},
    }
    result.update(extra)
    return result


def test_the_answer_line_shows_each_number_with_its_sign_and_band():
    b = ReportBuilder("t", "replay", "src")
    md = _text(replay_answer(b, _replay_result()))
    assert ("Answer: mpc-cbf vs closure replay: MAE -40.0 % (95 % band -52.2 to -31.5 %, median -41.0 %); "
            "effort +25.0 % (95 % band +20.00 to +20.50 %, median +20.25 %).") in md
    # the vs-log column from the run metrics: 100 (0.30 - 0.40) / 0.40 and 100 (15 - 10) / 10
    assert b.numbers["differences.mpc-cbf.mae_pct_vs_logged"] == pytest.approx(-25.0)
    assert b.numbers["differences.mpc-cbf.effort_pct_vs_logged"] == pytest.approx(50.0)
    assert "| mpc-cbf | -40.0 | -52.2 … -31.5 (median -41.0) | – | +25.0 | +20.00 … +20.50 (median +20.25) | – " \
           "| -25.0 | +50.0 |" in md
    assert b.numbers["differences.mpc-cbf.band95.mae_pct.lo"] == -52.25
    assert b.numbers["differences.mpc-cbf.band95.effort_pct.hi"] == 20.5
    assert "Closure error 0.0123 m (the logged controller replayed in the reconstructed water, against the log)." in md


def test_the_result_key_of_the_vs_log_change_wins_over_the_run_metrics():
    result = _replay_result()
    result["differences"]["mpc-cbf"]["mae_pct_vs_logged"] = -7.5
    b = ReportBuilder("t", "replay", "src")
    replay_answer(b, result)
    assert b.numbers["differences.mpc-cbf.mae_pct_vs_logged"] == -7.5
    assert b.numbers["differences.mpc-cbf.effort_pct_vs_logged"] == pytest.approx(50.0)
    result["runs"]["logged"]["mae_m"] = 0  # no change against a zero
    b = ReportBuilder("t", "replay", "src")
    del result["differences"]["mpc-cbf"]["mae_pct_vs_logged"]
    replay_answer(b, result)
    assert b.numbers["differences.mpc-cbf.mae_pct_vs_logged"] is None


def test_verdicts_and_the_trust_block_are_shown():
    trust = {"closure_error_vs_log_m": 0.0456, "noise_floor_m": 0.0078, "closure_limit_m": 0.05, "trustworthy": True,
             "reasons": []}
    result = _replay_result(trust=trust)
    d = result["differences"]["mpc-cbf"]
    d.update(verdict="resolved", verdict_effort="not resolved", band_method="twin calibration")
    b = ReportBuilder("t", "replay", "src")
    md = _text(replay_answer(b, result))
    assert "MAE -40.0 % (95 % band -52.2 to -31.5 %, median -41.0 %) — resolved; effort +25.0 %" in md
    assert "median +20.25 %) — not resolved." in md
    assert ("Closure error 0.0123 m (the logged controller replayed in the reconstructed water, against the best "
            "estimate of the track), 0.0456 m against the raw log; noise floor 0.0078 m, limit 0.0500 m: "
            "trustworthy.") in md
    assert "the 95 % band is twin-calibrated" in md
    trust.update(trustworthy=False, reasons=["the closure error 9.0 cm exceeds the limit 5.0 cm."])
    md = _text(replay_answer(ReportBuilder("t", "replay", "src"), result))
    assert "limit 0.0500 m: not trustworthy." in md
    assert "What limits trust: the closure error 9.0 cm exceeds the limit 5.0 cm." in md


@pytest.mark.parametrize(("method", "words"), [
    ("parameter ensemble only", "the 95 % band is from the parameter ensemble only"),
    ("bootstrap", "the 95 % band is from the bootstrap."),
    (None, "a difference is resolved only when its 95 % band excludes zero."),
])
def test_the_trust_sentence_names_the_band_method(method, words):
    result = _replay_result(trust={"trustworthy": True, "reasons": []})
    if method:
        result["differences"]["mpc-cbf"]["band_method"] = method
    assert words in _text(replay_answer(ReportBuilder("t", "replay", "src"), result))


def test_an_older_result_flags_a_difference_smaller_than_the_closure_error():
    # |−2 %| of the closure run's 0.50 m is 0.010 m < 0.0123 m: within the replay's own error
    result = _replay_result()
    result["differences"] = {"mpc-cbf": {"mae_pct": -2.0, "effort_pct": 1.0}}
    md = _text(replay_answer(ReportBuilder("t", "replay", "src"), result))
    assert "MAE -2.0 % — smaller than the closure error; effort +1.0 %." in md
    assert "| below closure error |" in md and "no ensemble" in md
    # |−3 %| of 0.50 m is 0.015 m > 0.0123 m: not flagged
    result["differences"]["mpc-cbf"]["mae_pct"] = -3.0
    md = _text(replay_answer(ReportBuilder("t", "replay", "src"), result))
    assert "MAE -3.0 %; effort +1.0 %." in md and "below closure error" not in md
    result["differences"]["mpc-cbf"]["verdict_reason"] = "the band includes 0"
    assert "What limits trust: the band includes 0." in _text(replay_answer(ReportBuilder("t", "r", "s"), result))


def test_the_sweep_answer_shows_the_summary_numbers():
    b = ReportBuilder("t", "sweep", "src")
    md = _text(sweep_answer(b, {"summary": {"mean_mae_reduction_pct": 19.456, "mean_effort_increase_pct": -3.214,
                                            "fraction_cbf_better": 0.875}}))
    assert "mean MAE reduction 19.46 %, mean effort increase -3.21 %, MPC-CBF better in 88 % of the points" in md
    assert b.numbers["sweep.fraction_cbf_better_pct"] == 87.5


def test_the_sweep_section_means_over_seeds_per_scale(tmp_path: Path):
    from fieldkit.report.result_report import sweep_sections

    rows = [{"controller": c, "scale": s, "seed": k, "mae_m": m, "effort_n": e, "relaxed_steps": r}
            for c, s, k, m, e, r in [("mpc", 1.0, 0, 0.2, 10.0, 0), ("mpc", 1.0, 1, 0.4, 12.0, 0),
                                     ("mpc-cbf", 1.0, 0, 0.1, 11.0, 2), ("mpc-cbf", 1.0, 1, 0.3, 13.0, 3)]]
    result = {"scenario": "paper", "duration_s": 60, "rows": rows,
              "summary": {"mean_mae_reduction_pct": 41.7, "mean_effort_increase_pct": 9.1, "fraction_cbf_better": 1.0,
                          "sign_test_p": 0.5, "better": 2, "pairs": 2}}
    b = ReportBuilder("t", "sweep", "src")
    sections = sweep_sections(b, tmp_path, SweepSummary.from_dict(result))
    n = b.numbers
    assert n["sweep.mean.mpc.1.scale"] == 1.0
    assert n["sweep.mean.mpc.1.mae_m"] == pytest.approx(0.3) and n["sweep.mean.mpc-cbf.1.mae_m"] == pytest.approx(0.2)
    assert n["sweep.mean.mpc.1.effort_n"] == pytest.approx(11.0) and n["sweep.mean.mpc-cbf.1.relaxed"] == 5
    assert (n["sweep.scales"], n["sweep.seeds"], n["sweep.controllers"], n["sweep.duration_s"]) == (1, 2, 2, 60)
    assert (n["sweep.better"], n["sweep.pairs"], n["sweep.fraction_cbf_better_pct"]) == (2, 2, 100.0)
    md = _md(*sections)
    assert "Lower MAE in 2 of 2 independent (scale, seed) pairs (two-sided sign test p = 0.5)." in md
    assert "| mpc-cbf | 1.00 | 0.2000 | 12.00 | 5 |" in md


def test_a_registered_number_cannot_change_to_nan_or_from_it():
    b = ReportBuilder("t", "replay", "src")
    b.num("a", 1.0)
    with pytest.raises(ValueError, match="registered twice"):
        b.num("a", math.nan)
    b.num("n", math.nan)
    with pytest.raises(ValueError, match="registered twice"):
        b.num("n", 1.0)


def test_a_number_defaults_to_three_digits_and_no_unit():
    n = ReportBuilder("t", "replay", "src").num("k", 1.23456)
    assert (n.text, n.unit, n.signed) == ("1.235", "", False)


def test_sections_take_the_day_after_order_and_keep_their_order_within_a_role():
    from fieldkit.report.document import day_after_order

    roles = ["provenance", "", "errors", "answer", "zzz", "study", "errors", "audit"]
    sections = [Section(f"s{i}", role=r) for i, r in enumerate(roles)]
    # "" and a role not in the list rank with "study", stably: s1, s4, s5 in their given order
    assert [s.title for s in day_after_order(sections)] == ["s3", "s2", "s6", "s1", "s4", "s5", "s7", "s0"]


def test_the_built_report_and_its_json_hold_what_the_builder_collected():
    from fieldkit.report.document import Figure, Table

    b = ReportBuilder("Counterfactual replay: run", "replay", "runs/run")
    b.data["result"] = {"kind": "replay"}
    fig = Figure("f.png", "F", b"\x89PNG", render=lambda fmt: f"<{fmt}>".encode())
    b.add(Section("Provenance", role="provenance"))
    b.add(Section("Answer", tables=(Table("T", ("a", "b"), (("x", b.num("k", -2.5, 1, signed=True)),)),),
                  figures=(fig,), role="answer"))
    report = b.build()
    assert (report.title, report.kind, report.source) == ("Counterfactual replay: run", "replay", "runs/run")
    assert report.numbers == {"k": -2.5} and report.data == {"result": {"kind": "replay"}}
    assert [s.title for s in report.sections] == ["Answer", "Provenance"] and report.figures == (fig,)
    assert report.to_json() == {
        "title": "Counterfactual replay: run", "kind": "replay", "source": "runs/run", "numbers": {"k": -2.5},
        "data": {"result": {"kind": "replay"}},
        "sections": [{"title": "Answer", "tables": [{"title": "T", "columns": ["a", "b"], "rows": [["x", -2.5]]}],
                      "figures": ["figures/f.png"]},
                     {"title": "Provenance", "tables": [], "figures": []}]}


def test_a_figure_is_written_in_each_format_it_can_be_drawn_in():
    from fieldkit.report.document import Figure

    fig = Figure("trajectory.png", "T", b"\x89PNG", render=lambda fmt: f"<{fmt}>".encode())
    assert fig.file("png") == ("trajectory.png", b"\x89PNG")
    assert fig.file("svg") == ("trajectory.svg", b"<svg>") and fig.file("pdf") == ("trajectory.pdf", b"<pdf>")
    with pytest.raises(ValueError, match="figure format 'eps': choose among png, svg, pdf"):
        fig.file("eps")
    with pytest.raises(ValueError, match="figure only.png exists only as PNG"):
        Figure("only.png", "T", b"\x89PNG").file("svg")


def test_the_whole_answer_block_of_a_trustworthy_replay():
    """Every line, header and number key of the answer, for a candidate that tracked worse (+12.5 %)."""
    result = _replay_result(trust={"closure_error_vs_log_m": 0.0456, "noise_floor_m": 0.0078, "closure_limit_m": 0.05,
                                   "trustworthy": True, "reasons": []})
    result["differences"]["mpc-cbf"].update(mae_pct=12.5, verdict="not resolved", verdict_effort="resolved",
                                            band_method="twin calibration")
    result["runs"]["mpc-cbf"]["mae_m"] = 0.5  # vs log: 100 (0.5 − 0.4) / 0.4 = +25 %
    b = ReportBuilder("t", "replay", "src")
    section = replay_answer(b, result)
    assert (section.title, section.role, section.tables[0].title) == ("Answer", "answer", "The answer")
    assert section.tables[0].note == (
        "vs closure replay: against the logged controller replayed with the same model in the same water (the "
        "replay's answer); vs log: against the raw log (includes the model's closure error). Negative MAE change: "
        "the controller would have tracked closer.")
    md = _text(section)
    assert ("Question: would mpc-cbf have tracked the reference closer than mpc did, and at what effort, in the same "
            "water (the disturbance reconstructed from the log)?") in md
    assert ("Answer: mpc-cbf vs closure replay: MAE +12.5 % (95 % band -52.2 to -31.5 %, median -41.0 %) — not "
            "resolved; effort +25.0 % (95 % band +20.00 to +20.50 %, median +20.25 %) — resolved.") in md
    assert ("What limits trust: the closure error is within its limit, so the replay reproduces the run; the 95 % "
            "band is twin-calibrated: it carries the replay's own error as simulated twins of this run show it, and "
            "assumes the real water behaves like theirs.") in md
    assert ("| controller | MAE vs closure replay [%] | 95 % band [%] | verdict | effort vs closure replay [%] | "
            "95 % band [%] | verdict | MAE vs log [%] | effort vs log [%] |") in md
    assert ("| mpc-cbf | +12.5 | -52.2 … -31.5 (median -41.0) | not resolved | +25.0 | +20.00 … +20.50 (median "
            "+20.25) | resolved | +25.0 | +50.0 |") in md
    assert b.numbers == pytest.approx({
        "differences.mpc-cbf.mae_pct": 12.5, "differences.mpc-cbf.effort_pct": 25.0,
        "differences.mpc-cbf.band95.mae_pct.lo": -52.25, "differences.mpc-cbf.band95.mae_pct.hi": -31.5,
        "differences.mpc-cbf.median.mae_pct": -41.0, "differences.mpc-cbf.band95.effort_pct.lo": 20.0,
        "differences.mpc-cbf.band95.effort_pct.hi": 20.5, "differences.mpc-cbf.median.effort_pct": 20.25,
        "differences.mpc-cbf.mae_pct_vs_logged": 25.0, "differences.mpc-cbf.effort_pct_vs_logged": 50.0,
        "closure_error_m": 0.0123, "trust.closure_error_vs_log_m": 0.0456, "trust.noise_floor_m": 0.0078,
        "trust.closure_limit_m": 0.05})


def test_a_result_without_differences_or_logged_controller_still_asks_its_question():
    result = {"closure_error_m": 0.01, "trust": "not a table"}
    b = ReportBuilder("t", "replay", "src")
    section = replay_answer(b, result)
    md = _text(section)
    assert ("Question: would another controller have tracked the reference closer than the logged controller did"
            in md)
    assert section.tables == () and "Closure error 0.0100 m" in md and "noise floor" not in md
    two = _replay_result()
    two["differences"]["mpc"] = {"mae_pct": 1.0, "effort_pct": 1.0}
    assert "would mpc-cbf, mpc have tracked" in _text(replay_answer(ReportBuilder("t", "r", "s"), two))


@pytest.mark.parametrize(("trust", "method", "reason", "sentence"), [
    ({"trustworthy": True, "reasons": []}, "parameter ensemble only", None,
     "What limits trust: the closure error is within its limit, so the replay reproduces the run; the 95 % band is "
     "from the parameter ensemble only: it covers the identified parameters' uncertainty, not the log's noise or "
     "the reconstruction's error."),
    ({"trustworthy": False, "reasons": ["the closure error 9.0 cm exceeds the limit 5.0 cm...", "second"]}, None,
     None, "What limits trust: the closure error 9.0 cm exceeds the limit 5.0 cm."),
    (None, None, "the 95 % band includes 0.", "What limits trust: the 95 % band includes 0."),
    (None, None, None, "What limits trust: the closure error — how far the replayed logged controller ends from the "
                       "log — bounds what this replay resolves; a tracking difference smaller than it is within the "
                       "replay's own error."),
])
def test_the_trust_sentence_in_full(trust, method, reason, sentence):
    result = _replay_result()
    if trust is not None:
        result["trust"] = trust
    d = result["differences"]["mpc-cbf"]
    if method:
        d["band_method"] = method
    if reason:
        d["verdict_reason"] = reason
    assert f"\n{sentence}\n" in _text(replay_answer(ReportBuilder("t", "replay", "src"), result))


@pytest.mark.parametrize(("band", "cell"), [
    ([2.0, 3.0], "+2.0 … +3.0"),    # a band 1 % wide: one digit
    ([2.0, 3.5], "+2.0 … +3.5"),
    ([2.0, 2.99], "+2.00 … +2.99"),  # narrower: two digits, so its width stays visible
])
def test_a_narrow_band_keeps_two_digits(band, cell):
    result = _replay_result()
    result["differences"]["mpc-cbf"] = {"mae_pct": 2.5, "effort_pct": 1.0, "band95": {"mae_pct": band}}
    md = _text(replay_answer(ReportBuilder("t", "replay", "src"), result))
    assert f"| +2.5 | {cell} | – |" in md and "| +1.0 | no ensemble | – |" in md


def test_a_median_that_is_not_a_table_is_left_out():
    result = _replay_result()
    result["differences"]["mpc-cbf"]["median"] = [1.0, 2.0]
    md = _text(replay_answer(ReportBuilder("t", "replay", "src"), result))
    assert "MAE -40.0 % (95 % band -52.2 to -31.5 %); effort" in md and "median" not in md


@pytest.mark.parametrize(("pct", "closure", "base", "flagged"), [
    (-2.48, 0.0123, 0.5, False),   # 2.48 % of 0.5 m is 0.0124 m, just above the closure error
    (-2.44, 0.0123, 0.5, True),    # 0.0122 m: just below
    (-2.0, None, 0.5, False),      # no closure error: nothing to compare with
    (-2.0, 0.0123, None, False),   # no closure run
])
def test_the_closure_flag_compares_metres_with_metres(pct, closure, base, flagged):
    result = _replay_result(closure_error_m=closure)
    result["differences"] = {"mpc-cbf": {"mae_pct": pct, "effort_pct": 1.0}}
    if base is None:
        del result["runs"]["closure"]
    else:
        result["runs"]["closure"]["mae_m"] = base
    md = _text(replay_answer(ReportBuilder("t", "replay", "src"), result))
    assert ("smaller than the closure error" in md) is flagged


def test_the_whole_answer_block_of_a_sweep():
    b = ReportBuilder("t", "sweep", "src")
    section = sweep_answer(b, {"summary": {"mean_mae_reduction_pct": 12.0, "mean_effort_increase_pct": 3.5,
                                           "fraction_cbf_better": 0.5}}, prefix="study")
    assert (section.title, section.role) == ("Answer", "answer")
    md = _text(section)
    assert "Question: across disturbance scales and seeds, does MPC-CBF track closer than MPC, and at what effort?" in md
    assert "Closure error: not applicable — a simulated study, both controllers in the same generated water." in md
    assert ("What limits trust: the study is a simulation of the model; it says how the controllers compare on that "
            "model's boat, not on the logged one.") in md
    assert b.numbers == {"study.mean_mae_reduction_pct": 12.0, "study.mean_effort_increase_pct": 3.5,
                         "study.fraction_cbf_better_pct": 50.0}
    b = ReportBuilder("t", "sweep", "src")
    sweep_answer(b, {"summary": {}})  # a summary without numbers: dashes, no crash
    assert b.numbers == {"sweep.mean_mae_reduction_pct": None, "sweep.mean_effort_increase_pct": None,
                         "sweep.fraction_cbf_better_pct": None}


def test_the_effort_change_against_the_log_is_the_results_own_when_it_has_one():
    result = _replay_result()
    result["differences"]["mpc-cbf"]["effort_pct_vs_logged"] = 3.25  # the runs would give +50 %
    b = ReportBuilder("t", "replay", "src")
    replay_answer(b, result)
    assert b.numbers["differences.mpc-cbf.effort_pct_vs_logged"] == 3.25


def test_the_answer_carries_its_figures():
    from fieldkit.report.document import Figure

    fig = Figure("ensemble.png", "E", b"\x89PNG")
    assert replay_answer(ReportBuilder("t", "replay", "src"), _replay_result(), (fig,)).figures == (fig,)
