"""File-system steps of a safe output: an atomic folder exchange, fsync, and the modes the umask asks for.

- :func:`exchange` swaps two paths in one system call (Linux ``renameat2``
  with ``RENAME_EXCHANGE``), so the old or the new result is at the path at
  every instant, even under SIGKILL or a power cut;
- :func:`fsync_file` / :func:`fsync_tree` / :func:`fsync_dir` make the bytes
  and the names durable before a rename publishes them (a crash after the
  rename then never shows a renamed but empty file);
- :func:`umask_mode` gives ``0o666 & ~umask`` (files) or ``0o777 & ~umask``
  (folders): ``mkstemp``/``mkdtemp`` make their temporaries 0600/0700, which
  are chmod-ed to these before they are renamed into place.
"""

from __future__ import annotations

import ctypes
import errno
import os
import sys
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path

__all__ = ["exchange", "fsync_file", "fsync_tree", "fsync_dir", "umask_mode", "current_umask", "run_jobs"]

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
#: errno values that mean "this kernel or file system cannot exchange": fall back to two renames.
_NO_EXCHANGE = {errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV}


def _renameat2() -> object | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)  # the C library this process runs on (find_library("c") runs
        func = libc.renameat2  # `ldconfig -p` in a child process to find its name)
    except (OSError, AttributeError):  # no libc, or a libc older than glibc 2.28
        return None
    func.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    func.restype = ctypes.c_int
    return func


def exchange(a: Path, b: Path) -> bool:
    """Swap the paths ``a`` and ``b`` (both must exist) atomically; False where the platform cannot.

    Raises:
        OSError: the exchange was possible but failed (permissions, a missing path, ...).
    """
    func = _renameat2()
    if func is None:
        return False
    rc = func(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)  # type: ignore[operator]
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in _NO_EXCHANGE:
        return False
    raise OSError(err, os.strerror(err), str(b))


def fsync_file(path: Path) -> None:
    """Flush a regular file's bytes to the disk."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: Path) -> None:
    """Flush a folder's entries (a rename into it) to the disk; a no-op where folders cannot be opened."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as err:  # some file systems refuse fsync on a folder; the rename is still atomic
        if err.errno not in (errno.EINVAL, errno.EBADF, errno.ENOTSUP):
            raise
    finally:
        os.close(fd)


def fsync_tree(root: Path) -> None:
    """fsync every regular file below ``root`` and every folder (``root`` included); raise the first error.

    The flushes run side by side (a few threads), not one after the other: each
    fsync waits for a journal commit, and concurrent ones share a commit, so a
    folder of seven files is flushed in the time of one or two commits instead
    of eight. Nothing is published meanwhile (the caller renames ``root`` only
    after this returns), so the order among them does not matter.
    """
    paths: list[tuple[Path, bool]] = []
    for folder, _dirs, files in os.walk(root, topdown=False):
        for name in files:
            p = Path(folder) / name
            if p.is_file() and not p.is_symlink():
                paths.append((p, False))
        paths.append((Path(folder), True))
    _fsync_all(paths)


#: most flushes in flight at once (each is a thread waiting on the disk, not a core)
_FSYNC_THREADS = 8


def _fsync_all(paths: list[tuple[Path, bool]]) -> None:
    """fsync every ``(path, is_folder)`` of ``paths`` with up to :data:`_FSYNC_THREADS` threads."""
    run_jobs([partial(fsync_dir if folder else fsync_file, path) for path, folder in paths], _FSYNC_THREADS,
             "fieldkit-fsync", caller_works=False)


def run_jobs(jobs: Sequence[Callable[[], object]], threads: int, name: str, caller_works: bool = True) -> None:
    """Run ``jobs`` on up to ``threads`` threads, taken in their order; raise the first error here.

    With ``caller_works`` this thread takes jobs too (``threads - 1`` helpers); else it only waits for
    ``threads`` helpers, named ``name``. One job runs here. Once a job fails or this thread is interrupted
    no further job is started, and every helper is joined before this returns or raises, even when an
    interrupt lands while waiting for them: nothing the jobs write changes after that. An interrupt (a
    ``BaseException`` that is no ``Exception``) is raised before any job's error, and of those, the
    first job's.
    """
    import threading

    todo = list(enumerate(jobs))
    errors: list[tuple[int, BaseException]] = []
    lock = threading.Lock()

    def work() -> None:
        while True:
            with lock:
                if errors or not todo:
                    return
                i, job = todo.pop(0)
            try:
                job()
            except BaseException as err:  # raised by the calling thread
                with lock:
                    errors.append((i, err))
                return

    if len(todo) < 2:
        work()
        helpers = []
    else:
        helpers = [threading.Thread(target=work, name=name, daemon=True)
                   for _ in range(min(threads - 1 if caller_works else threads, len(todo)))]
        for t in helpers:
            t.start()
        try:
            if caller_works:
                work()
        except BaseException as err:  # an interrupt between two jobs
            with lock:
                errors.append((-1, err))
    for t in helpers:
        while t.is_alive():
            try:
                t.join()
            except BaseException as err:  # interrupted while waiting: wait on, then raise it
                with lock:
                    errors.append((-1, err))
    if errors:
        raise min(errors, key=lambda e: (isinstance(e[1], Exception), e[0]))[1]


def current_umask() -> int:
    """The process's umask, read without changing it where the kernel reports it (Linux ≥ 4.7)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # elsewhere the only way to read it is to set it (and put it back at once)
    os.umask(mask)
    return mask


def umask_mode(folder: bool = False) -> int:
    """The mode a newly created file (``0o666``) or folder (``0o777``) gets under the current umask."""
    return (0o777 if folder else 0o666) & ~current_umask()
