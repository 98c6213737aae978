"""SIGINT / SIGTERM during real ``import``, ``simulate``, ``replay`` and ``demo`` subprocesses: nothing lost, nothing half-written.

Each case starts the real CLI, waits for a point in its work, sends the
signal and then checks what a user relies on: exit 130 (SIGINT) or 143 (SIGTERM) with one line on stderr, the
previous result byte for byte intact, no temporary file or folder left, and
a rerun that completes.

The point is reached by a handshake, never a sleep: with
``FIELDKIT_FAILPOINT=<name>:<dir>`` the store stops at the named point
(``store.tmp_created``: a temporary exists and its cleanup is not registered
yet; ``store.between_renames``: the previous result is hidden and the new one
not yet in place), creates ``<dir>/<name>.reached`` and waits for
``<dir>/<name>.go``. The signal is sent while the process stands there, so
each case lands in the same window every run, however loaded the machine.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from fieldkit.atomic.temporaries import TMP_MARK

ROOT = Path(__file__).resolve().parents[1]
EXCITATION = ROOT / "recordings" / "excitation_run.mcap"
PAPER_RUN = ROOT / "recordings" / "paper_run"
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _start(*args: str, failpoint: tuple[str, Path] | None = None) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("FIELDKIT_FAILPOINT", None)
    if failpoint is not None:
        env["FIELDKIT_FAILPOINT"] = f"{failpoint[0]}:{failpoint[1]}"
    return subprocess.Popen([sys.executable, "-m", "fieldkit", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if TMP_MARK in p.name or ".fieldkit-write-" in p.name)


#: A guard against a hung command, not a deadline: a 600 s simulation reaches its first temporary after about
#: 10 s on a quiet machine and took over 60 s at load 17 (the 60 s this guard had failed a stress run there).
HANG_S = 900.0


def _wait_for(proc: subprocess.Popen, ready, timeout_s: float = HANG_S) -> bool:
    """Poll ``ready()`` every 2 ms until it holds (True) or the process ended (False)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if ready():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.002)
    proc.kill()  # a hung command must not outlive the test (it would wait at its failpoint for ever)
    proc.communicate()
    raise AssertionError("the command neither reached the trigger point nor finished")


def _signal_at(proc: subprocess.Popen, name: str, folder: Path, sig: int) -> tuple[int, str]:
    """Wait until the process stands at failpoint ``name``, send ``sig``, let it go on; its exit code and stderr."""
    reached = _wait_for(proc, (folder / f"{name}.reached").exists)
    if not reached:
        _, err = proc.communicate(timeout=HANG_S)
        raise AssertionError(f"the command ended before failpoint {name}: {err}")
    proc.send_signal(sig)
    (folder / f"{name}.go").touch()
    _, err = proc.communicate(timeout=HANG_S)
    return proc.returncode, err


def _interrupt(proc: subprocess.Popen, sig: int) -> tuple[int, str]:
    if proc.poll() is None:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=HANG_S)
    return proc.returncode, err


def _assert_clean_exit(code: int, err: str, sig: int) -> None:
    assert code == EXIT[sig], err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith(f"fieldkit: interrupted by {signal.Signals(sig).name}"), err


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def previous_import(tmp_path_factory):
    """An earlier import at 2 Hz (the new one is at the state rate, so the two are told apart)."""
    out = tmp_path_factory.mktemp("imp") / "trial"
    res = subprocess.run([sys.executable, "-m", "fieldkit", "import", str(EXCITATION), "--out", str(out),
                          "--rate", "2"], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    return out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_import_keeps_the_previous_one(tmp_path, previous_import, sig):
    """A signal while the import's first temporary is being created: the previous import stays, byte for byte.

    This is the window that made the test flaky: blocking the signal in the
    main thread alone let pyarrow's threads take it, and the handler then ran
    inside the block and left the temporary folder behind.
    """
    out, hooks = tmp_path / "trial", tmp_path / "hooks"
    hooks.mkdir()
    shutil.copytree(previous_import, out)
    before = _snapshot(out)
    proc = _start("import", str(EXCITATION), "--out", str(out), failpoint=("store.tmp_created", hooks))
    code, err = _signal_at(proc, "store.tmp_created", hooks, sig)
    _assert_clean_exit(code, err, sig)
    assert _snapshot(out) == before  # the previous import, every file byte for byte
    assert _leftovers(tmp_path) == []
    _assert_rerun_imports(out, tmp_path, len(pd.read_parquet(out / "aligned.parquet")))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_between_the_renames_of_a_swap_completes_it(tmp_path, previous_import, sig):
    """A signal between the two renames of the folder swap is held until the new import is in place."""
    out, hooks = tmp_path / "trial", tmp_path / "hooks"
    hooks.mkdir()
    shutil.copytree(previous_import, out)
    rows_before = len(pd.read_parquet(out / "aligned.parquet"))
    proc = _start("import", str(EXCITATION), "--out", str(out), failpoint=("store.between_renames", hooks))
    code, err = _signal_at(proc, "store.between_renames", hooks, sig)
    _assert_clean_exit(code, err, sig)
    assert len(pd.read_parquet(out / "aligned.parquet")) > rows_before  # the complete new import, not a mix
    assert (out / "audit.json").is_file()
    assert _leftovers(tmp_path) == []


def test_sigint_after_the_first_progress_line_of_an_import(tmp_path, previous_import):
    """Wherever a signal lands after start-up: the previous import or the complete new one, nothing else."""
    out = tmp_path / "trial"
    shutil.copytree(previous_import, out)
    before = _snapshot(out)
    rows_before = len(pd.read_parquet(out / "aligned.parquet"))
    proc = _start("import", str(EXCITATION), "--out", str(out))
    assert proc.stderr is not None
    proc.stderr.readline()  # the mapping lines come just before the tables are built and written
    code, err = _interrupt(proc, signal.SIGINT)
    assert _leftovers(tmp_path) == []
    if code in (0, -signal.SIGINT):  # finished before the signal landed: the new import
        assert len(pd.read_parquet(out / "aligned.parquet")) > rows_before
    else:
        _assert_clean_exit(code, err, signal.SIGINT)
        now = _snapshot(out)
        assert now == before or len(pd.read_parquet(out / "aligned.parquet")) > rows_before
    _assert_rerun_imports(out, tmp_path, rows_before)


def _assert_rerun_imports(out: Path, parent: Path, rows_before: int) -> None:
    rerun = subprocess.run([sys.executable, "-m", "fieldkit", "import", str(EXCITATION), "--out", str(out)],
                           capture_output=True, text=True, cwd=ROOT, env=_plain_env())
    assert rerun.returncode == 0, rerun.stderr
    assert len(pd.read_parquet(out / "aligned.parquet")) > rows_before and _leftovers(parent) == []


def _plain_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "FIELDKIT_FAILPOINT"}


def test_sigterm_during_simulate_leaves_no_partial_bag(tmp_path):
    bag, hooks = tmp_path / "run", tmp_path / "hooks"
    hooks.mkdir()
    proc = _start("simulate", "--duration", "600", "--out", str(bag), failpoint=("store.tmp_created", hooks))
    code, err = _signal_at(proc, "store.tmp_created", hooks, signal.SIGTERM)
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
    hooks = tmp_path / "hooks"
    hooks.mkdir()
    proc = _start(*args, "--t-start", "15", failpoint=("store.tmp_created", hooks))
    code, err = _signal_at(proc, "store.tmp_created", hooks, signal.SIGINT)
    _assert_clean_exit(code, err, signal.SIGINT)
    assert _snapshot(out) == before and _leftovers(tmp_path) == []


def test_sigkill_leftovers_are_removed_by_the_next_run(tmp_path):
    """SIGKILL cannot be handled: the staging folder stays, but the next write of that target removes it."""
    bag, hooks = tmp_path / "run", tmp_path / "hooks"
    hooks.mkdir()
    proc = _start("simulate", "--duration", "600", "--out", str(bag), failpoint=("store.tmp_created", hooks))
    code, _ = _signal_at(proc, "store.tmp_created", hooks, signal.SIGKILL)
    assert code == -signal.SIGKILL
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
    """24 tasks in 4 groups of 6, run in the process: the signal lands as the second group starts
    (failpoint ``sweep.group_started@2``), so exactly the first group's six runs are stored."""
    out, hooks = tmp_path / "sweep", tmp_path / "hooks"
    hooks.mkdir()
    args = ["sweep", "--scales", "0.7:2.5:24", "--controllers", "mpc", "--duration", "5", "--workers", "1",
            "--out", str(out)]

    def finished() -> list[Path]:
        return [p for p in (out / "tasks").glob("*.parquet") if TMP_MARK not in p.name] if out.is_dir() else []

    proc = _start(*args, failpoint=("sweep.group_started@2", hooks))
    code, err = _signal_at(proc, "sweep.group_started", hooks, sig)
    _assert_clean_exit(code, err, sig)
    saved = {p.name: p.read_bytes() for p in finished()}
    assert len(saved) == 6 and _leftovers(tmp_path) == []
    rerun = subprocess.run([sys.executable, "-m", "fieldkit", *args, "--json"], capture_output=True, text=True,
                           cwd=ROOT, env=_plain_env())
    assert rerun.returncode == 0, rerun.stderr
    result = json.loads(rerun.stdout)
    assert result["resumed"] == len(saved) and len(result["rows"]) == 24
    assert all((out / "tasks" / name).read_bytes() == data for name, data in saved.items())  # not rewritten
    assert _leftovers(tmp_path) == []


def test_an_interrupt_that_escaped_generated_code_still_exits_130(tmp_path):
    """``python -m fieldkit``: Ctrl-C landing inside code run by ``exec`` (a dataclass being created) exits 130.

    CPython remembers such a KeyboardInterrupt and, at the end of ``python -m``,
    killed the process with SIGINT (status -2) after fieldkit had handled it and
    asked for 130: the flake of ``test_sigint_after_the_first_progress_line_of_an_import``
    (1 run in 20 under load). The interrupt is planted, not timed: the command's
    body raises it from inside ``exec``, where a real signal lands at random.
    """
    (tmp_path / "planted_main.py").write_text(
        "import sys\n"
        "import fieldkit.cli.import_run as import_run\n"
        "from fieldkit.cli import main\n"
        "def body(**kwargs):\n"
        "    exec('raise KeyboardInterrupt')\n"
        "import_run.run_import = body\n"
        f"sys.exit(main(['import', {str(EXCITATION)!r}, '--out', {str(tmp_path / 'trial')!r}]))\n",
        encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    proc = subprocess.run([sys.executable, "-m", "planted_main"], capture_output=True, text=True, cwd=tmp_path,
                          env=env, timeout=HANG_S)
    _assert_clean_exit(proc.returncode, proc.stderr, signal.SIGINT)
    assert not (tmp_path / "trial").exists()


def _alive_in_group(pgid: int) -> list[str]:
    """The processes of group ``pgid`` that still run (an exited one nobody reaped yet does not count)."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            alive.append(stat.parent.name)
    return alive


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs /proc")
def test_sigint_while_the_demos_helper_works_keeps_the_previous_demo_and_stops_the_helper(tmp_path):
    """Ctrl-C in the replay step, while the helper process runs the calibration twins' true runs: exit 130,
    the earlier demo byte for byte, no temporary, and no process of the command's group left running."""
    out = tmp_path / "demo"
    first = subprocess.run([sys.executable, "-m", "fieldkit", "demo", "--out", str(out), "--workers", "2"],
                           capture_output=True, text=True, cwd=ROOT)
    assert first.returncode == 0, first.stderr
    before = _snapshot(out)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "fieldkit", "demo", "--out", str(out), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
                            start_new_session=True)
    lines = []
    assert proc.stderr is not None
    for line in proc.stderr:  # the handshake: the replay's first progress line (the helper is at work then)
        lines.append(line)
        if "[4/5] replay 25 % done" in line:
            break
    else:
        proc.wait()
        raise AssertionError(f"the demo ended before its replay reported progress: {''.join(lines)}")
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal sends it: to the whole group
    rest, err = proc.communicate(timeout=HANG_S)
    _assert_clean_exit(proc.returncode, "".join(lines) + err, signal.SIGINT)
    assert _snapshot(out) == before and _leftovers(tmp_path) == []
    deadline = time.monotonic() + HANG_S  # the helper is stopped by the command before it exits; its reaping
    while _alive_in_group(proc.pid) and time.monotonic() < deadline:  # by the kernel may trail the exit by a tick
        time.sleep(0.01)
    assert _alive_in_group(proc.pid) == []
