"""The temporaries beside an output: their names, the stale ones a killed process left, a result a swap hid.

Every temporary fieldkit makes for ``path`` is named
``.<name>.fieldkit-tmp-<pid>-...`` in ``path``'s folder, so the pid finds the
ones whose process no longer runs (:func:`remove_stale_temporaries`) and a
previous result hidden by an interrupted swap is found and put back
(:func:`recover_hidden`).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

__all__ = ["TMP_MARK", "tmp_prefix", "remove_stale_temporaries", "recover_hidden", "alive"]

#: Part of the name of every temporary file or folder fieldkit makes next to an output.
TMP_MARK = ".fieldkit-tmp-"


def tmp_prefix(path: Path) -> str:
    """Prefix of the temporaries made for ``path``: ``.<name>.fieldkit-tmp-<pid>-`` (the pid finds stale ones)."""
    return f".{path.name}{TMP_MARK}{os.getpid()}-"


#: A temporary younger than this is never removed as stale (it may belong to another host on a shared disk).
_STALE_AFTER_S = 600.0


def remove_stale_temporaries(path: str | Path) -> list[Path]:
    """Remove the temporaries beside ``path`` left by a killed fieldkit process (SIGKILL, power cut).

    A temporary counts as stale when the process named in it no longer runs
    and it is older than ten minutes. Finished results are never touched:
    only names carrying :data:`TMP_MARK` for this very target; a previous
    result hidden by a swap that was killed is first put back when ``path``
    is missing (:func:`recover_hidden`). Returns what was removed.
    """
    import time

    path = Path(path)
    recover_hidden(path)
    removed: list[Path] = []
    for p, pid in _temporaries(path):
        if alive(pid):
            continue
        try:
            if time.time() - p.lstat().st_mtime < _STALE_AFTER_S:
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            removed.append(p)
        except OSError:
            continue
    return removed


def _temporaries(path: Path) -> list[tuple[Path, int]]:
    """The temporaries beside ``path`` with the pid in their name."""
    parent = path.parent if str(path.parent) else Path(".")
    head = f".{path.name}{TMP_MARK}"
    try:
        entries = [p for p in parent.iterdir() if p.name.startswith(head)]
    except OSError:
        return []
    out = []
    for p in entries:
        pid_text = p.name[len(head):].split("-", 1)[0]
        if pid_text.isdigit():
            out.append((p, int(pid_text)))
    return out


def recover_hidden(path: str | Path) -> Path | None:
    """Put back the previous result that a killed swap left hidden, when nothing is at ``path``.

    Where the platform cannot exchange two folders atomically, a swap renames
    the previous result to ``.<name>.fieldkit-tmp-<pid>-old-*`` before it
    renames the new one in; a SIGKILL between the two leaves nothing at
    ``path``. The next write (or read) of ``path`` renames the newest such
    folder of a process that no longer runs back into place. Returns it, or None.
    """
    path = Path(path)
    if os.path.lexists(path):
        return None
    hidden = [(p, pid) for p, pid in _temporaries(path) if "-old-" in p.name and p.is_dir() and not alive(pid)]
    for p, _ in sorted(hidden, key=lambda item: item[0].lstat().st_mtime, reverse=True):
        try:
            os.rename(p, path)
        except OSError:
            continue
        return path
    return None


def alive(pid: int) -> bool:
    """Whether process ``pid`` may still run (this one, or one that exists or that we may not signal)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True
    return True
