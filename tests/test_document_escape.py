"""Strings from a recording never reach a report or the terminal raw (issue 16, class 8).

A recording whose topic names and frame id hold ESC, BEL, a CSI sequence
(ESC [ and the C1 byte U+009B), CR and U+202E is imported and reported:
``report.md`` and ``report.html`` hold none of those characters raw, but
their visible escapes (so the names stay recognisable), and ``report.json``
keeps the exact names as data. ``view`` of a file whose name holds them
prints the escaped name. (The sweep summary is covered in test_sweep_inputs.)
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from bags import float32_array, odom_stream, write_mcap

from fieldkit.cli import main
from fieldkit.io.readers.typestores import default_store
from fieldkit.report.document import Number, Report, Section, Table
from fieldkit.report.render import render_html, render_markdown
from fieldkit.safe_text import document

RAW = ["\x1b", "\x07", "\x9b", "\r", "\u202e"]
NAME = "/odd\x1b[2J\x07\x9b31m\rX\u202e"
FRAME = "map\x1b[31m\u202e"


def test_document_by_hand() -> None:
    assert document("/vessel/odom") == "/vessel/odom"
    assert document(NAME) == "/odd\\x1b[2J\\x07\\x9b31m\\rX\\u202e"
    assert document("C:\\runs\\a\nb\tc") == "C:\\runs\\a\\nb\\tc"  # backslashes kept, newline and tab visible
    assert document("caf\u00e9 \u6e2f") == "caf\u00e9 \u6e2f"


def test_rendered_pages_hold_no_raw_control_character() -> None:
    report = Report(title=f"report of {NAME}", kind="import", source=NAME, sections=(
        Section(f"topic {NAME}", paragraphs=((f"frame {FRAME} ", Number(f"audit.{NAME}.count", 3.0, 0)),),
                tables=(Table(f"t {NAME}", (f"col {NAME}",), ((NAME,),), f"note {NAME}"),),
                items=((NAME,),)),))
    for page in (render_html(report), render_markdown(report)):
        assert not [c for c in RAW if c in page], [repr(c) for c in RAW if c in page]
        assert "/odd\\x1b[2J\\x07\\x9b31m\\rX\\u202e" in page and "map\\x1b[31m\\u202e" in page


@pytest.fixture(scope="module")
def hostile_import(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("hostile-report")
    st = default_store("cdr")
    streams = [odom_stream(st, NAME, n=80, frames=(FRAME,)),
               ("/thr\x1b[2J\u202e", "std_msgs/msg/Float32MultiArray",
                [(10**18 + k * 10**8, float32_array(st, [1, 2, 3, 4])) for k in range(80)])]
    bag = write_mcap(base / "hostile.mcap", streams)
    assert main(["import", str(bag), "--out", str(base / "imp"), "--odom", NAME,
                 "--thrust", "/thr\x1b[2J\u202e"]) == 0
    return base


def _strings(obj: Any) -> list[str]:
    if isinstance(obj, dict):
        return [*obj.keys(), *[s for v in obj.values() for s in _strings(v)]]
    if isinstance(obj, list):
        return [s for v in obj for s in _strings(v)]
    return [obj] if isinstance(obj, str) else []


def test_report_md_and_html_of_hostile_topic_names(hostile_import: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = hostile_import / "rep"
    assert main(["report", str(hostile_import / "imp"), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    for name in ("report.md", "report.html"):
        text = (out / name).read_text(encoding="utf-8")
        assert not [c for c in RAW if c in text], (name, [repr(c) for c in RAW if c in text])
        assert "/odd\\x1b[2J\\x07\\x9b31m\\rX\\u202e" in text, name  # recognisable, escaped
    assert any(NAME in s for s in _strings(json.loads((out / "report.json").read_text())))  # exact, as data
    assert not [c for c in RAW if c in captured.out + captured.err]


def test_view_prints_a_hostile_file_name_escaped(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    rrd = tmp_path / "run\x1b[2J\u202e.rrd"
    src = Path(__file__).resolve().parents[1] / "recordings"
    found = next(iter(sorted(src.rglob("*.rrd"))), None)
    if found is not None:
        shutil.copy(found, rrd)
    else:
        rrd.write_bytes(b"RRF2" + b"\0" * 60)
    code = main(["view", str(rrd), "--no-spawn"])
    captured = capsys.readouterr()
    assert not [c for c in RAW if c in captured.out + captured.err], (captured.out, captured.err)
    assert "run\\x1b[2J\\u202e.rrd" in captured.out + captured.err, (code, captured)
