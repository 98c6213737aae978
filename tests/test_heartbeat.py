"""``scripts/heartbeat.sh``: make's long steps (pip's silent install) say they are still running."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "heartbeat.sh"


def test_a_long_step_says_it_is_still_running_and_keeps_its_exit_status(tmp_path):
    """The command ends only once two heartbeats are on the output (a handshake, not a sleep), with status 3."""
    out = tmp_path / "out.txt"
    wait_two = f"until [ \"$(grep -c 'still installing' {out})\" -ge 2 ]; do sleep 0.05; done; exit 3"
    with out.open("w") as stream:
        proc = subprocess.run(["bash", str(SCRIPT), "installing", "bash", "-c", wait_two], stdout=stream,
                              stderr=subprocess.PIPE, text=True, env={**os.environ, "HEARTBEAT_S": "1"},
                              timeout=600)
    assert proc.returncode == 3, proc.stderr
    lines = out.read_text().splitlines()
    assert len(lines) >= 2 and all(line.startswith("== make: still installing: ") for line in lines)
    assert all(line.endswith(" s so far") for line in lines)


def test_a_quick_step_is_not_interrupted_and_succeeds(tmp_path):
    proc = subprocess.run(["bash", str(SCRIPT), "writing", "bash", "-c", f"echo done > {tmp_path / 'f'}"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and (tmp_path / "f").read_text() == "done\n"
