"""How `fieldkit import` makes its folder durable: every file and folder flushed once, before the swap.

The real ``os.fsync`` runs; it is wrapped only to record which path each call flushed (``/proc/self/fd``).
"""

import errno
import os
import threading
from pathlib import Path

import pytest

from fieldkit.atomic import fsops
from fieldkit.atomic.store import replace_dir
from fieldkit.cli import main
from fieldkit.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
EXCITATION = ROOT / "recordings" / "excitation_run.mcap"

pytestmark = pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd")


def _recording_fsync(monkeypatch, fail: str | None = None) -> list[tuple[str, str]]:
    """Wrap os.fsync: append (path flushed, thread name) per call; raise EIO for a path ending in ``fail``."""
    calls: list[tuple[str, str]] = []
    real = os.fsync
    lock = threading.Lock()

    def fsync(fd: int) -> None:
        path = os.readlink(f"/proc/self/fd/{fd}")
        with lock:
            calls.append((path, threading.current_thread().name))
        if fail is not None and path.endswith(fail):
            raise OSError(errno.EIO, "Input/output error")
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return calls


def test_import_flushes_each_output_file_and_folder_once_then_the_parent_after_the_swap(tmp_path, monkeypatch):
    out = tmp_path / "trial"
    calls = _recording_fsync(monkeypatch)
    assert main(["import", str(EXCITATION), "--out", str(out)]) == 0
    written = sorted(p.name for p in out.iterdir())
    assert "aligned.parquet" in written and "audit.json" in written and ".fieldkit" in written
    paths = [Path(p) for p, _ in calls]
    staged = [p for p in paths if p.parent.name.startswith(".trial") and p.parent.parent == tmp_path]
    assert sorted(p.name for p in staged) == written  # every file of the folder flushed exactly once
    folders = [p for p in paths if p.parent == tmp_path and p.name.startswith(".trial")]
    assert len(folders) == 1  # the staging folder itself (its entries), once
    assert paths[-1] == tmp_path  # the parent last: after the rename that published the folder
    assert len(paths) == len(written) + 2  # nothing else: no temporary file, rename and fsync per file


def test_a_disk_error_while_flushing_in_a_thread_keeps_the_earlier_folder(tmp_path, monkeypatch):
    out = tmp_path / "report"
    with replace_dir(out, "import") as tmp:
        (tmp / "audit.json").write_text("first")
    calls = _recording_fsync(monkeypatch, fail="state.parquet")
    with pytest.raises(ConfigError, match=r"cannot write .*report: Input/output error"):
        with replace_dir(out, "import") as tmp:
            for name in ("audit.json", "state.parquet", "imu.parquet", "aligned.parquet"):
                (tmp / name).write_text("second")
    assert (out / "audit.json").read_text() == "first" and not (out / "state.parquet").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # the staging folder removed
    assert any(name == "fieldkit-fsync" for _, name in calls)  # the failing flush ran in a worker thread


def test_fsync_tree_reaches_every_file_and_folder_of_a_nested_tree(tmp_path, monkeypatch):
    for rel in ("a", "b/c", "b/d/e", "f/g"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(rel)
    (tmp_path / "link").symlink_to(tmp_path / "a")
    calls = _recording_fsync(monkeypatch)
    fsops.fsync_tree(tmp_path)
    flushed = sorted(os.path.relpath(p, tmp_path) for p, _ in calls)
    assert flushed == sorted([".", "a", "b", "b/c", "b/d", "b/d/e", "f", "f/g"])  # no link, each once
