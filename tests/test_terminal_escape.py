"""Strings from a recording never reach a terminal raw (issue 12 item 4).

A bag whose topic names (and a frame id) hold an ANSI clear-screen, an OSC
title sequence, a newline that would forge an ``[error]`` finding line, a
carriage return and a right-to-left override is run through ``inspect``,
``import`` and ``map``: no control character reaches stdout or stderr, every
hostile name is printed in its escaped form, and no forged line appears.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from bags import float32_array, odom_stream, write_mcap

from fieldkit.cli import main
from fieldkit.io.readers.typestores import default_store
from fieldkit.safe_text import escape, escape_lines, one_line

ROOT = Path(__file__).resolve().parents[1]
HOSTILE = ["/a\x1b[2J", "/b\n[error] fake finding", "/c\rX", "/d\x1b]0;pwned\x07\u202e"]
THRUST = "/thr\x1b[2J"
CONTROL = [chr(c) for c in range(32) if chr(c) not in "\n"] + ["\x7f", "\x9b", "\u202e", "\u2028"]


def test_escape_by_hand():
    assert escape("/vessel/odom") == "/vessel/odom"
    assert escape("/a\x1b[2J") == "/a\\x1b[2J"
    assert escape("/b\n[error] x") == "/b\\n[error] x"
    assert escape("a\rb\tc") == "a\\rb\\tc"
    assert escape("x\u202ey\u2028z\x9b") == "x\\u202ey\\u2028z\\x9b"
    assert escape("caf\u00e9 \u6e2f") == "caf\u00e9 \u6e2f"  # printable unicode stays readable
    # backslashes are doubled, so a name that literally spells an escape differs from the control character
    assert escape("a\\x1b") == "a\\\\x1b" != escape("a\x1b")
    assert escape_lines("row 1\nrow\x1b 2\ttab") == "row 1\nrow\\x1b 2\ttab"
    assert one_line(" first\nsecond\x1b[2J\r\\d \n") == "first\\nsecond\\x1b[2J\\r\\d"


@pytest.fixture(scope="module")
def hostile_bag(tmp_path_factory) -> Path:
    st = default_store("cdr")
    streams = [odom_stream(st, "/vessel/odom", n=60, frames=("map\x1b[31m",))]
    streams += [odom_stream(st, name, n=20 + i) for i, name in enumerate(HOSTILE)]
    streams.append((THRUST, "std_msgs/msg/Float32MultiArray",
                    [(10**18 + k * 10**8, float32_array(st, [1, 2, 3, 4])) for k in range(60)]))
    return write_mcap(tmp_path_factory.mktemp("hostile") / "hostile.mcap", streams)


def _assert_safe(text: str) -> None:
    bad = sorted({repr(c) for c in text if c in CONTROL})
    assert not bad, f"raw control characters reached the terminal: {bad}"
    assert not any(line.lstrip().startswith("[error] fake") for line in text.splitlines()), text


def test_inspect_escapes_topic_names(hostile_bag, capsys):
    assert main(["inspect", str(hostile_bag)]) == 0
    out, err = capsys.readouterr()
    _assert_safe(out + err)
    for name in HOSTILE + [THRUST]:
        assert escape(name) in out
    listing, table = out.split("What this recording can answer")
    assert len(listing.splitlines()) == 1 + len(HOSTILE) + 2  # the summary, one line per topic, no forged line
    body = [ln for ln in table.splitlines()[4:-1]]             # the capability table's rows, between its borders
    assert body and all(ln.startswith("│") and ln.rstrip().endswith("│") for ln in body), table  # none broken


def test_import_escapes_roles_and_findings(hostile_bag, tmp_path, capsys):
    assert main(["import", str(hostile_bag), "--out", str(tmp_path / "imp")]) == 0
    out, err = capsys.readouterr()
    _assert_safe(out + err)
    assert escape(THRUST) in err  # the guessed thrust role, escaped


def test_map_comments_stay_comments(hostile_bag, tmp_path, capsys):
    target = tmp_path / "mapping.toml"
    assert main(["map", str(hostile_bag), "--out", str(target)]) == 0
    _assert_safe("".join(capsys.readouterr()))
    text = target.read_text()
    assert not any(line.startswith("[error]") for line in text.splitlines())
    parsed = tomllib.loads(text)  # a newline in a topic name did not inject TOML
    assert parsed["thrust"]["topic"] == THRUST  # the value keeps the real name (TOML-escaped)
    assert main(["map", str(hostile_bag)]) == 0
    _assert_safe("".join(capsys.readouterr()))


def test_error_message_with_a_hostile_topic_is_one_safe_line(hostile_bag, tmp_path, capsys):
    code = main(["import", str(hostile_bag), "--out", str(tmp_path / "x"), "--odom", "/none\n[error] fake\x1b[2J"])
    _, err = capsys.readouterr()
    assert code == 2
    _assert_safe(err)
    assert len(err.strip().splitlines()) == 1 and err.startswith("fieldkit: error: ")


def test_real_terminal_bytes(hostile_bag):
    """The same through a real process: the bytes written to the pipes hold no ESC, CR or forged line."""
    res = subprocess.run([sys.executable, "-m", "fieldkit", "inspect", str(hostile_bag)], capture_output=True,
                         cwd=ROOT)
    assert res.returncode == 0
    for stream in (res.stdout, res.stderr):
        assert b"\x1b" not in stream and b"\r" not in stream and b"\x07" not in stream
        assert b"\n[error] fake" not in stream
    assert b"/a\\x1b[2J" in res.stdout


def test_json_output_keeps_names_exact_and_escaped(hostile_bag, capsys):
    """``--json`` is for programs: the names round-trip exactly, and the text itself holds no control byte."""
    import json

    assert main(["inspect", "--json", str(hostile_bag)]) == 0
    out = capsys.readouterr().out
    _assert_safe(out.replace("\n", ""))
    assert {t["name"] for t in json.loads(out)["topics"]} == {*HOSTILE, THRUST, "/vessel/odom"}
