"""The command line as a user first meets it: every --help keeps the bracketed units and tables its help strings
name, boolean flags carry no value placeholder, ``fieldkit --version`` prints the package version, and
``fieldkit view`` without a display points at the web viewer."""

from __future__ import annotations

import re
import subprocess
import sys
from typing import Any

import pytest
import typer.main

from fieldkit import __version__
from fieldkit.cli import app, main

BRACKETED = re.compile(r"\[[^\]\s]+\]")


def _commands() -> dict[str, Any]:
    group: Any = typer.main.get_command(app)
    return {"": group, **{name: group.commands[name] for name in sorted(group.commands)}}


def _help(command: str) -> str:
    args = ([command] if command else []) + ["--help"]
    res = subprocess.run([sys.executable, "-m", "fieldkit", *args], capture_output=True, text=True,
                         env={"COLUMNS": "100", "PATH": "/usr/bin:/bin"})
    assert res.returncode == 0, res.stderr
    return " ".join(res.stdout.split())


def test_every_help_keeps_its_bracketed_units() -> None:
    commands = _commands()
    assert {"replay", "import", "identify", "report", "view", "sweep"} <= set(commands)
    wanted_total = 0
    for name, cmd in commands.items():
        shown = _help(name)
        texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
        wanted = sorted({m for t in texts for m in BRACKETED.findall(t)})
        wanted_total += len(wanted)
        missing = [w for w in wanted if w not in shown]
        assert missing == [], f"fieldkit {name} --help lost {missing}"
        assert "<bool>" not in shown and "BOOLEAN" not in shown, name
    assert wanted_total >= 10  # [s], [Hz], [vessel], [nmpc], [cbf], [N] ... are really there to check
    replay = _help("replay")
    assert "TOML with [nmpc] and/or [cbf] settings" in replay and "metrics window [s]" in replay
    assert "--bags / --no-bags" in replay and "--json " in replay


def test_version_prints_the_package_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"fieldkit {__version__}"
    res = subprocess.run([sys.executable, "-m", "fieldkit", "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.strip() == f"fieldkit {__version__}"


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _tiny_rrd(path):
    import reportkit

    from fieldkit.viz import write_rrd

    return write_rrd(path, {"logged": reportkit.sim(1, duration=1.0)})


def test_view_without_a_display_prints_the_web_viewer_command(tmp_path, capsys, monkeypatch) -> None:
    rrd = _tiny_rrd(tmp_path / "run.rrd")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", str(rrd)]) == 0
    out = capsys.readouterr().out
    assert f"rerun --serve-web --web-viewer-port 9090 --port 9876 {rrd}" in out
    assert f"fieldkit view --web {rrd}" in out and "http://localhost:9090/?url=rerun%2Bhttp" in out


def test_view_web_serves_the_viewer_page(tmp_path) -> None:
    """``fieldkit view --web`` answers HTTP on its port with the web viewer (polled until it is up, then stopped)."""
    import os
    import signal
    import time
    import urllib.request

    rrd = _tiny_rrd(tmp_path / "run.rrd")
    web, grpc = _free_port(), _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "fieldkit", "view", "--web", str(rrd), "--web-port", str(web),
                             "--grpc-port", str(grpc)], stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()                       # the handshake: printed just before rerun starts
        assert f"http://localhost:{web}/?url=" in line and str(grpc) in line
        deadline, page = time.monotonic() + 60, ""
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2) as r:
                    page = r.read().decode("utf-8", "replace")
                break
            except OSError:
                time.sleep(0.2)
        assert "<html" in page.lower() and "rerun" in page.lower()
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
