"""SIGINT / SIGTERM during real ``import``, ``simulate`` and ``replay`` subprocesses: nothing lost, nothing half-written.

Each case starts the real CLI, waits for a point in its work (its first
progress line on stderr, the temporary output folder appearing, or a seeded
random delay after start-up), sends the signal and then checks what a user
relies on: exit 130 (SIGINT) or 143 (SIGTERM) with one line on stderr, the
previous result byte for byte intact, no temporary file or folder left, and
a rerun that completes.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from fieldkit.io.store import TMP_MARK

ROOT = Path(__file__).resolve().parents[1]
EXCITATION = ROOT / "recordings" / "excitation_run.mcap"
PAPER_RUN = ROOT / "recordings" / "paper_run"
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _start(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "fieldkit", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if TMP_MARK in p.name or ".fieldkit-write-" in p.name)


def _wait_for(proc: subprocess.Popen, ready, timeout_s: float = 60.0) -> bool:
    """Poll ``ready()`` every 2 ms until it holds (True) or the process ended (False)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if ready():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.002)
    raise AssertionError("the command neither reached the trigger point nor finished")


def _interrupt(proc: subprocess.Popen, sig: int) -> tuple[int, str]:
    if proc.poll() is None:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def _assert_clean_exit(code: int, err: str, sig: int) -> None:
    assert code == EXIT[sig], err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith(f"fieldkit: interrupted by {signal.Signals(sig).name}"), err


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _tmp_appears(parent: Path):
    return lambda: any(TMP_MARK in p.name for p in parent.iterdir())


@pytest.fixture(scope="module")
def previous_import(tmp_path_factory):
    """An earlier import at 2 Hz (the new one is at the state rate, so the two are told apart)."""
    out = tmp_path_factory.mktemp("imp") / "trial"
    res = subprocess.run([sys.executable, "-m", "fieldkit", "import", str(EXCITATION), "--out", str(out),
                          "--rate", "2"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    return out


@pytest.mark.parametrize("trigger,sig", [("stderr", signal.SIGINT), ("tmp", signal.SIGINT),
                                         ("tmp", signal.SIGTERM), ("random", signal.SIGTERM)])
def test_interrupted_import_keeps_the_previous_one(tmp_path, previous_import, trigger, sig):
    out = tmp_path / "trial"
    shutil.copytree(previous_import, out)
    before = _snapshot(out)
    rows_before = len(pd.read_parquet(out / "aligned.parquet"))
    proc = _start("import", str(EXCITATION), "--out", str(out))
    if trigger == "stderr":  # the mapping lines come just before the tables are built and written
        assert proc.stderr is not None
        proc.stderr.readline()
    elif trigger == "tmp":
        _wait_for(proc, _tmp_appears(tmp_path))
    else:
        assert proc.stderr is not None
        proc.stderr.readline()
        time.sleep(random.Random(12).uniform(0.0, 0.08))
    code, err = _interrupt(proc, sig)
    assert _leftovers(tmp_path) == []
    if code in (0, -sig):  # finished before the signal landed (or it hit the exiting interpreter): the new import
        assert len(pd.read_parquet(out / "aligned.parquet")) > rows_before
    else:
        _assert_clean_exit(code, err, sig)
        assert _snapshot(out) == before  # the previous import, every file byte for byte
    rerun = subprocess.run([sys.executable, "-m", "fieldkit", "import", str(EXCITATION), "--out", str(out)],
                           capture_output=True, text=True, cwd=ROOT)
    assert rerun.returncode == 0, rerun.stderr
    assert len(pd.read_parquet(out / "aligned.parquet")) > rows_before and _leftovers(tmp_path) == []


def test_sigterm_during_simulate_leaves_no_partial_bag(tmp_path):
    bag = tmp_path / "run"
    proc = _start("simulate", "--duration", "600", "--out", str(bag))
    reached = _wait_for(proc, _tmp_appears(tmp_path))
    code, err = _interrupt(proc, signal.SIGTERM)
    assert reached, "the bag was written before the signal could be sent"
    _assert_clean_exit(code, err, signal.SIGTERM)
    assert not bag.exists() and _leftovers(tmp_path) == []
    rerun = subprocess.run([sys.executable, "-m", "fieldkit", "simulate", "--duration", "5", "--out", str(bag)],
                           capture_output=True, text=True, cwd=ROOT)
    assert rerun.returncode == 0, rerun.stderr
    assert (bag / "metadata.yaml").is_file() and _leftovers(tmp_path) == []


def test_sigint_during_replay_keeps_the_previous_result(tmp_path):
    out = tmp_path / "replay"
    args = ["replay", str(PAPER_RUN), "--controllers", "mpc", "--out", str(out)]
    first = subprocess.run([sys.executable, "-m", "fieldkit", *args], capture_output=True, text=True, cwd=ROOT)
    assert first.returncode == 0, first.stderr
    before = _snapshot(out)
    proc = _start(*args, "--t-start", "15")
    reached = _wait_for(proc, _tmp_appears(tmp_path))
    code, err = _interrupt(proc, signal.SIGINT)
    assert reached, "the replay finished before the signal could be sent"
    _assert_clean_exit(code, err, signal.SIGINT)
    assert _snapshot(out) == before and _leftovers(tmp_path) == []


def test_sigkill_leftovers_are_removed_by_the_next_run(tmp_path):
    """SIGKILL cannot be handled: the staging folder stays, but the next write of that target removes it."""
    bag = tmp_path / "run"
    proc = _start("simulate", "--duration", "600", "--out", str(bag))
    reached = _wait_for(proc, _tmp_appears(tmp_path))
    code, _ = _interrupt(proc, signal.SIGKILL)
    assert reached and code == -signal.SIGKILL
    stale = [p for p in tmp_path.iterdir() if TMP_MARK in p.name]
    assert stale and not bag.exists()
    for p in stale:  # older than the ten minutes a live temporary on a shared disk is given
        os.utime(p, (time.time() - 3600, time.time() - 3600))
    rerun = subprocess.run([sys.executable, "-m", "fieldkit", "simulate", "--duration", "2", "--out", str(bag)],
                           capture_output=True, text=True, cwd=ROOT)
    assert rerun.returncode == 0, rerun.stderr
    assert (bag / "metadata.yaml").is_file() and _leftovers(tmp_path) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_sweep_keeps_every_finished_task_and_resumes(tmp_path, sig):
    out = tmp_path / "sweep"
    args = ["sweep", "--scales", "0.7:2.5:24", "--controllers", "mpc", "--duration", "5", "--workers", "1",
            "--out", str(out)]
    def finished() -> list[Path]:
        return [p for p in (out / "tasks").glob("*.parquet") if TMP_MARK not in p.name] if out.is_dir() else []

    proc = _start(*args)
    reached = _wait_for(proc, lambda: len(finished()) >= 1)
    code, err = _interrupt(proc, sig)
    assert reached, "the sweep finished before the signal could be sent"
    _assert_clean_exit(code, err, sig)
    saved = {p.name: p.read_bytes() for p in finished()}
    assert 1 <= len(saved) < 24 and _leftovers(tmp_path) == []
    rerun = subprocess.run([sys.executable, "-m", "fieldkit", *args, "--json"], capture_output=True, text=True,
                           cwd=ROOT)
    assert rerun.returncode == 0, rerun.stderr
    result = json.loads(rerun.stdout)
    assert result["resumed"] == len(saved) and len(result["rows"]) == 24
    assert all((out / "tasks" / name).read_bytes() == data for name, data in saved.items())  # not rewritten
    assert _leftovers(tmp_path) == []
