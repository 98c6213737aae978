"""``fieldkit demo`` on the bundled recordings produces the report and the Rerun recording."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from fieldkit.atomic.temporaries import TMP_MARK
from fieldkit.cli import main
from fieldkit.demo import default_recordings_dir
from fieldkit.report import render_report


def test_demo_end_to_end(tmp_path, capsys, monkeypatch):
    # in a code cache of its own: ``fieldkit compile`` builds every library the demo loads, the demo none
    cache = tmp_path / "cache"
    monkeypatch.setenv("FIELDKIT_CACHE_DIR", str(cache))
    assert main(["compile"]) == 0
    compiled = capsys.readouterr()
    libraries = sorted(p.name for p in cache.glob("*.so"))
    assert f"{len(libraries)} libraries compiled in" in compiled.out and len(libraries) >= 5
    assert "compiling the demo's solvers" in compiled.err  # said before the step, not after
    assert compiled.err.count(": ready (") == 4  # and each of its four tasks when it is done: no silent minute
    assert {name.split("-")[0] for name in libraries} >= {"fk_rti_qp_n40", "fk_hocbf_sine_path"}
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert sorted(p.name for p in cache.glob("*.so")) == libraries  # nothing compiled by the demo
    assert main(["compile"]) == 0 and capsys.readouterr().out.startswith("0 libraries compiled")
    assert f"report: {out / 'report' / 'report.html'}" in captured.out
    assert f"Rerun recording: {out / 'demo.rrd'}" in captured.out
    assert "[5/5]" in captured.err                                   # progress, step by step
    assert "[4/5] replay 50 % done" in captured.err                  # and within the long replay step
    assert "[4/5] replay 100 % done" in captured.err                 # the twin calibration, to its end
    for step, stage in enumerate(("inspect", "import", "identify", "replay", "report"), 1):  # each stage's time
        assert re.search(rf"\[{step}/5\] {stage} done in \d+\.\d s \(CPU \d+\.\d s\)", captured.err), stage
    assert re.search(r"stage times \(wall / CPU\): inspect [\d.]+ / [\d.]+ s, .*; total [\d.]+ / [\d.]+ s",
                     captured.err)
    result = json.loads((out / "result.json").read_text())
    assert result["kind"] == "demo" and set(result["parts"]) == {"import", "identify", "replay"}
    report = json.loads((out / "report" / "report.json").read_text())
    n = report["numbers"]
    assert n["replay.closure_error_m"] == result["replay"]["closure_error_m"]
    assert "replay.differences.mpc-cbf.mae_pct" in n and abs(n["params.m11.value"] - 12.0) < 0.5
    html = (out / "report" / "report.html").read_text()
    assert "The day after the trial: demo" in html and TMP_MARK not in html  # named by its place, not the staging
    assert "closure error" in captured.out and "95 % band" in captured.out  # the replay's answer, with its bands
    assert html.count("data:image/png;base64,") == len(list((out / "report" / "figures").iterdir())) >= 8
    rerun = Path(sys.executable).with_name("rerun")
    assert subprocess.run([str(rerun), "rrd", "verify", str(out / "demo.rrd")], capture_output=True).returncode == 0
    # the .rrd a helper process wrote beside the pages is the one the report of the folder writes, and so are the
    # figures it drew (thrust, identification) and every number: byte for byte, value for value
    again = render_report(out, tmp_path / "again", rrd=tmp_path / "again.rrd", command=f"fieldkit demo --out {out}")
    pd.testing.assert_frame_equal(_rrd_frame(out / "demo.rrd"), _rrd_frame(again.rrd))
    drawn = {p.name: p.read_bytes() for p in (out / "report" / "figures").iterdir()}
    assert drawn == {p.name: p.read_bytes() for p in (again.folder / "figures").iterdir()}
    assert {"replay_thrust.png", "replay_disturbance.png", "residuals.png"} <= set(drawn)
    assert json.loads(again.json.read_text())["numbers"] == n
    assert (default_recordings_dir() / "paper_run").is_dir()
    # answer first: the headline before every other section, labelled against the closure replay
    assert [s["title"] for s in report["sections"]][:2] == ["Answer", "Trajectories"]
    assert "mpc-cbf vs closure replay" in html and "MAE vs log [%]" in html and "mpc-cbf vs mpc" not in html
    _first_screen(out / "report" / "report.html", result["replay"], tmp_path)


def _rrd_frame(path: Path) -> pd.DataFrame:
    from rerun.chunk import RrdReader

    return RrdReader(str(path)).stream().collect().reader(index="bag_time").to_pandas()


def _first_screen(html: Path, replay: dict, tmp_path: Path) -> None:
    """In headless Chromium at 1400 x 900, the answer, its band, the closure error (and the verdict once the
    replay gives one) are on the first screen of the real demo's page."""
    from cdp import chromium_or_skip
    from test_report_browser import _assert_first_screen

    chromium = chromium_or_skip()
    d = replay["differences"]["mpc-cbf"]
    words = ["Question:", "Answer: mpc-cbf vs closure replay", "What limits trust:"]
    if d.get("verdict"):
        words.append(str(d["verdict"]))
    keys = ["replay.differences.mpc-cbf.mae_pct", "replay.closure_error_m"]
    if d.get("band95"):
        keys += ["replay.differences.mpc-cbf.band95.mae_pct.lo", "replay.differences.mpc-cbf.band95.mae_pct.hi"]
    _assert_first_screen(chromium, html, keys, words, tmp_path / "demo_first_screen.png")


def test_demo_never_replaces_a_foreign_folder(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["demo", "--out", str(tmp_path)]) == 2
    assert "not a demo folder written by fieldkit" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine"


#: ``fieldkit demo`` through the CLI, with the demo itself replaced by a report of the process's threads.
_DEMO_THREADS = ("import os, sys\n"
                 "import fieldkit.demo as demo\n"
                 "def threads(*args, **kwargs):\n"
                 "    import numpy\n"
                 "    print('threads', len(os.listdir('/proc/self/task')), os.environ.get('OPENBLAS_NUM_THREADS'))\n"
                 "    raise SystemExit(0)\n"
                 "demo.run_demo = threads\n"
                 "from fieldkit.cli import main\n"
                 "sys.exit(main(['demo', '--out', sys.argv[1]]))\n")


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs /proc")
def test_the_demo_command_starts_numpy_on_one_blas_thread(tmp_path):
    """Its helper process works on the other core, where a second BLAS thread of this process would spin."""
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                            "GOTO_NUM_THREADS")}
    proc = subprocess.run([sys.executable, "-c", _DEMO_THREADS, str(tmp_path / "demo")], capture_output=True,
                          text=True, env=env, timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0, proc.stderr
    assert "threads 1 1" in proc.stdout, proc.stdout


#: ``fieldkit demo`` as the console script runs it (``main()`` reading sys.argv), the demo replaced by a stub
#: that registers an exit handler: the process must end with its output flushed and without the teardown.
_DEMO_EXIT = ("import atexit, sys\n"
              "from pathlib import Path\n"
              "import fieldkit.demo as demo\n"
              "from fieldkit.demo import DemoResult\n"
              "def stub(out, recordings=None, progress=None, workers=None):\n"
              "    atexit.register(lambda: print('teardown ran', flush=True))\n"
              "    out = Path(out)\n"
              "    return DemoResult(out, out / 'r.html', out / 'd.rrd', out / 'p.toml', out / 'replay')\n"
              "demo.run_demo = stub\n"
              "from fieldkit.cli import main\n"
              "sys.argv = ['fieldkit', 'demo', '--out', sys.argv[1]]\n"
              "sys.exit(main())\n")


def test_the_demo_command_ends_without_the_interpreters_teardown(tmp_path):
    proc = subprocess.run([sys.executable, "-c", _DEMO_EXIT, str(tmp_path / "demo")], capture_output=True,
                          text=True, timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0, proc.stderr
    assert f"report: {tmp_path / 'demo' / 'r.html'}" in proc.stdout  # flushed before the process ended
    assert "teardown ran" not in proc.stdout
