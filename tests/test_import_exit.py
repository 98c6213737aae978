"""How the process of one `fieldkit import` ends: at once, once its results are written and its output flushed.

The real command runs as a new process (``python -c`` over :func:`fieldkit.cli.main`, as the console script
calls it). An ``atexit`` handler registered before the command stands for the interpreter's teardown: it
must not run after a finished import (``os._exit`` skips the teardown), and must still run when the import
fails, so errors take the normal exit. The files and the printed summary are those of the same import run
in process (where :func:`~fieldkit.cli.main` is given ``argv`` and returns).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fieldkit.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXCITATION = ROOT / "recordings" / "excitation_run.mcap"
#: the console script's call, with a stand-in for the interpreter's teardown registered first
ENTRY = ("import atexit, sys; atexit.register(print, 'teardown ran', file=sys.stderr); "
         "from fieldkit.cli import main; sys.exit(main())")


def _run(args: list[str], stdout: int | object = subprocess.PIPE) -> subprocess.CompletedProcess:
    env = {**os.environ, "CI": "1"}
    return subprocess.run([sys.executable, "-c", ENTRY, *args], stdout=stdout, stderr=subprocess.PIPE, text=True,
                          cwd=ROOT, env=env, timeout=300)


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_finished_import_leaves_without_the_teardown_and_writes_what_the_in_process_import_writes(tmp_path, capsys):
    assert main(["import", str(EXCITATION), "--out", str(tmp_path / "in")]) == 0
    said = capsys.readouterr().out
    proc = _run(["import", str(EXCITATION), "--out", str(tmp_path / "new")])
    assert proc.returncode == 0, proc.stderr
    assert "teardown ran" not in proc.stderr
    first = said.splitlines()[0].replace(str(tmp_path / "in"), str(tmp_path / "new"))
    lines = proc.stdout.splitlines()
    assert first.startswith("wrote 6000 rows") and lines[0] == first
    assert "report" in lines[-2] and proc.stdout.endswith("\n")  # the capability table, to its last line
    got, want = _files(tmp_path / "new"), _files(tmp_path / "in")
    assert "aligned.parquet" in want and got == want


def test_the_json_summary_written_to_a_file_is_complete(tmp_path, capsys):
    """A file is block-buffered: leaving at once must not lose the summary's last block."""
    assert main(["import", str(EXCITATION), "--out", str(tmp_path / "in"), "--json"]) == 0
    want = json.loads(capsys.readouterr().out)
    with (tmp_path / "summary.json").open("w") as fh:
        proc = _run(["import", str(EXCITATION), "--out", str(tmp_path / "new"), "--json"], stdout=fh)
    assert proc.returncode == 0 and "teardown ran" not in proc.stderr, proc.stderr
    got = json.loads((tmp_path / "summary.json").read_text())
    assert got == want and got["rows"] == 6000 and got["capabilities"][-1]["name"] == "report"


def test_a_failed_import_still_takes_the_normal_exit(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_bytes(b"not a recording\n" * 64)
    proc = _run(["import", str(bad), "--out", str(tmp_path / "o")])
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("fieldkit: error: ") and "Traceback" not in proc.stderr
    assert proc.stderr.rstrip().endswith("teardown ran")
    assert not (tmp_path / "o").exists()


def test_a_profiled_import_takes_the_normal_exit_so_the_profile_is_written(tmp_path):
    env = {**os.environ, "CI": "1"}
    proc = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(tmp_path / "import.prof"), "-m", "fieldkit",
                           "import", str(EXCITATION), "--out", str(tmp_path / "o")], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    import pstats

    stats = pstats.Stats(str(tmp_path / "import.prof"))
    assert any(name == "run_import" for _file, _line, name in stats.stats)  # type: ignore[attr-defined]


#: allocate and free 64 MiB twice (bytearray zero-fills, so every page is touched); print the page faults of the
#: second time
REUSE = ("import resource, sys\n"
         "from fieldkit.cli.import_run import keep_freed_memory\n"
         "tuned = keep_freed_memory() if sys.argv[1] == 'tuned' else None\n"
         "b = bytearray(64 << 20); del b\n"
         "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
         "b = bytearray(64 << 20); del b\n"
         "print(tuned, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)\n")


@pytest.mark.skipif(not sys.platform.startswith("linux") or os.confstr("CS_GNU_LIBC_VERSION") is None,
                    reason="glibc's mallopt")
def test_the_import_process_reuses_the_memory_it_frees():
    """By default glibc maps a 64 MiB block on its own and unmaps it when freed: the next one faults in anew."""
    runs = {}
    for mode in ("tuned", "default"):
        proc = subprocess.run([sys.executable, "-c", REUSE, mode], capture_output=True, text=True, cwd=ROOT,
                              timeout=60)
        assert proc.returncode == 0, proc.stderr
        runs[mode] = proc.stdout.split()
    assert runs["tuned"][0] == "True" and int(runs["tuned"][1]) < 100, runs
    assert int(runs["default"][1]) > 32 * int(runs["tuned"][1]) + 30, runs  # 16 384 pages, or 32 huge ones


THREADS = ("import os, sys\n"
           "from fieldkit.cli.import_run import one_blas_thread\n"
           "took = one_blas_thread() if sys.argv[1] == 'one' else None\n"
           "import numpy\n"
           "print(took, len(os.listdir('/proc/self/task')), one_blas_thread())\n")


@pytest.mark.skipif(not Path("/proc/self/task").is_dir() or (os.cpu_count() or 1) < 2, reason="needs /proc, 2 cores")
def test_the_import_process_starts_numpy_without_blas_worker_threads():
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                            "GOTO_NUM_THREADS")}
    runs = {}
    for mode in ("one", "default"):
        proc = subprocess.run([sys.executable, "-c", THREADS, mode], capture_output=True, text=True, cwd=ROOT,
                              env=env, timeout=60)
        assert proc.returncode == 0, proc.stderr
        runs[mode] = proc.stdout.split()
    if int(runs["default"][1]) < 2:
        pytest.skip(f"this numpy's BLAS starts no worker threads ({runs})")
    assert runs["one"] == ["True", "1", "False"], runs  # and too late once numpy is imported
    assert runs["default"][2] == "False"
