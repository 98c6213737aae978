"""Files and folders that are never half-written.

Every output of fieldkit goes through this module:

- :func:`atomic_write_bytes` / :func:`atomic_write_text` / :func:`atomic_parquet`
  write to a temporary name in the target's directory and rename it into
  place, so a reader (or an interrupted run) sees the old file or the new
  one, never a partial one;
- :func:`replace_dir` builds a whole result folder beside the target and
  swaps it in only once it is complete.

A stored recording (:mod:`fieldkit.recording.store`) and a result folder's
``result.json`` (:mod:`fieldkit.results.files`) are written through it.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from fieldkit.atomic import fsops
from fieldkit.atomic.owner import MARKER_FILE, check_file, check_folder, check_parent, marker_text
from fieldkit.atomic.temporaries import remove_stale_temporaries, tmp_prefix
from fieldkit.errors import ConfigError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["check_not_input", "staging_dir", "atomic_write_bytes", "atomic_write_text", "atomic_parquet",
           "atomic_target", "replace_dir", "mark_folder"]

def _tmp_sibling(path: Path, suffix: str = "") -> Path:
    parent = check_parent(path, writable=False)
    remove_stale_temporaries(path)
    fd, name = tempfile.mkstemp(prefix=tmp_prefix(path), suffix=suffix, dir=parent)
    os.close(fd)
    _failpoint("store.tmp_created")  # the temporary exists, its cleanup is not registered yet
    return Path(name)


_HELD = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back while a temporary is created or renamed (main thread, POSIX).

    A signal that arrives meanwhile is delivered when the block ends, so it
    can never fall between creating a temporary and registering its cleanup,
    nor between the two renames that swap a result folder.

    Blocking the signals in the main thread alone is not enough: the kernel
    then hands a process-directed signal to another thread (pyarrow's and
    BLAS's pools), and CPython runs the Python handler in the main thread at
    its next bytecode, inside the block. So the Python handlers are swapped
    for one that only records the signal, and what it recorded is raised
    again once the real handlers are back.
    """
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum: int, frame: object) -> None:
        pending.append(signum)

    previous = {s: signal.signal(s, hold) for s in _HELD}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, set(_HELD))
    try:
        yield
    finally:
        for held, handler in previous.items():
            signal.signal(held, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a signal still queued for this thread lands here
        for signum in dict.fromkeys(pending):
            signal.raise_signal(signum)


def _failpoint(name: str) -> None:
    """Pause at a named point when ``FIELDKIT_FAILPOINT=name[@N]:DIR`` is set (the tests' handshake).

    Every pass of the point, in any process, is counted in ``DIR/name.passes``;
    from the ``N``-th pass on (default 1) the passing process appends its pid to
    ``DIR/name.reached`` and waits until ``DIR/name.go`` exists. A test can so
    send a signal while a process is known to stand at ``name``, or kill a
    worker while every worker stands still, with no sleep and no race. Does
    nothing (one dictionary lookup) otherwise. The signal tests, the sweep and
    ``scripts/stress_tests.sh`` use it; see docs/robustness.md.
    """
    spec = os.environ.get("FIELDKIT_FAILPOINT")
    if not spec or not spec.startswith(name) or spec[len(name):len(name) + 1] not in (":", "@"):
        return
    import fcntl
    import time

    rest = spec[len(name):]
    first = 1
    if rest.startswith("@"):
        count, _, rest = rest[1:].partition(":")
        first = int(count)
    else:
        rest = rest[1:]
    folder = Path(rest)
    reached, go = folder / f"{name}.reached", folder / f"{name}.go"
    with open(folder / f"{name}.passes", "ab") as fh:  # a pass counter shared by processes: one byte a pass
        fcntl.flock(fh, fcntl.LOCK_EX)
        fh.write(b".")
        fh.flush()
        passes = os.fstat(fh.fileno()).st_size
        if passes >= first and not go.exists():
            with open(reached, "a") as out:
                out.write(f"{os.getpid()}\n")
    if passes < first:
        return
    while not go.exists():
        time.sleep(0.005)


@contextmanager
def _replacing(path: Path, suffix: str = "", kind: str | None = None,
               is_own: Callable[[Path], bool] | None = None) -> Iterator[Path]:
    """Yield a temporary sibling of ``path`` to write; renamed onto ``path`` when the block succeeds.

    With ``kind`` (an output the user named), ``path`` must be new or an earlier
    file of that kind that ``is_own`` recognises (:func:`fieldkit.atomic.owner.check_file`);
    without it (a file inside a result folder being written) it must not be a
    link, a folder or a device. The temporary gets the mode the umask asks for
    and is flushed to the disk before the rename; the folder after it. On any
    error or interrupt the temporary file is removed; an OS error becomes a
    :class:`ConfigError`.
    """
    check_file(path, kind or "output", is_own) if kind is not None else _check_plain(path)
    tmp: Path | None = None
    try:
        with _signals_deferred():
            tmp = _tmp_sibling(path, suffix)
        yield tmp
        os.chmod(tmp, fsops.umask_mode())
        fsops.fsync_file(tmp)
        with _signals_deferred():
            os.replace(tmp, path)
            tmp = None
        fsops.fsync_dir(path.parent if str(path.parent) else Path("."))
    except OSError as err:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise ConfigError(f"cannot write {path}: {err.strerror or err}") from None
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise


def _check_plain(path: Path) -> None:
    """A file inside a result folder: never through a link, onto a folder or onto a device."""
    import stat

    try:
        st = path.lstat()
    except OSError:
        return
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"cannot write {path}: it is a directory")
    if not stat.S_ISREG(st.st_mode):
        check_file(path, "output")  # a link or a device: the one message for it


def check_not_input(out: str | Path, inputs: Sequence[str | Path | None]) -> Path:
    """Refuse an output path that is one of ``inputs``, lies inside an input folder, or holds an input.

    Writing there would overwrite (or, for a result folder that is
    replaced, delete) the data being read. Paths are compared after
    resolving symbolic links, so ``./a/../bag`` and a link to the bag count.

    Raises:
        ConfigError: ``out`` overlaps an input.
    """
    out = Path(out)
    target = out.resolve()
    for item in inputs:
        if item is None:
            continue
        src = Path(item).resolve()
        if target == src:
            raise ConfigError(f"cannot write {out}: it is one of the inputs ({item}); choose another output path")
        if src.is_dir() and target.is_relative_to(src):
            raise ConfigError(f"cannot write {out}: it is inside the input folder {item}; choose a path outside it")
        if src.is_relative_to(target):
            raise ConfigError(f"cannot write {out}: the input {item} is inside it and would be replaced; "
                              "choose another output path")
    return out


def atomic_write_bytes(path: str | Path, data: bytes, kind: str | None = None,
                       is_own: Callable[[Path], bool] | None = None) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename (``kind``, ``is_own``: see :func:`_replacing`)."""
    path = Path(path)
    with _replacing(path, kind=kind, is_own=is_own) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
    return path


def atomic_write_text(path: str | Path, text: str, kind: str | None = None,
                      is_own: Callable[[Path], bool] | None = None) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file and a rename."""
    return atomic_write_bytes(path, text.encode("utf-8"), kind, is_own)


def atomic_parquet(df: pd.DataFrame, path: str | Path) -> Path:
    """Write a DataFrame as parquet to ``path`` (a file of a result folder) through a temporary file and a rename."""
    path = Path(path)
    with _replacing(path, ".parquet") as tmp:
        # no dictionary encoding of float columns: it never pays for measurements and costs several times more
        df.to_parquet(tmp, use_dictionary=[str(c) for c in df.columns if df[c].dtype.kind != "f"])
    return path


@contextmanager
def atomic_target(path: str | Path, suffix: str = "", kind: str | None = None,
                  is_own: Callable[[Path], bool] | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` for a library that writes files itself; rename on success.

    For writers that take a file name (matplotlib's ``savefig``): if the block
    raises or is interrupted, the temporary file is removed and ``path``
    keeps its previous content. ``kind``/``is_own``: see :func:`_replacing`.
    """
    with _replacing(Path(path), suffix, kind, is_own) as tmp:
        yield tmp


@contextmanager
def staging_dir(target: str | Path) -> Iterator[Path]:
    """Yield an empty temporary folder beside ``target``, removed when the block ends, however it ends.

    For writers that stage their output and move it into place themselves
    (the bag writers): the folder is created and its cleanup registered with
    SIGINT/SIGTERM held back, so an interrupt never leaves it behind.
    """
    target = Path(target)
    parent = target.parent if str(target.parent) else Path(".")
    remove_stale_temporaries(target)
    work: Path | None = None
    try:
        with _signals_deferred():
            try:
                made = Path(tempfile.mkdtemp(prefix=tmp_prefix(target), dir=parent))
            except OSError as err:
                raise ConfigError(f"cannot write {target}: {err.strerror or err}") from None
            _failpoint("store.tmp_created")
            work = made
        yield work
    finally:
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)


@contextmanager
def replace_dir(path: str | Path, kind: str) -> Iterator[Path]:
    """Yield an empty temporary folder beside ``path``; on success it replaces ``path``.

    ``path`` must be new, empty, or an earlier folder of ``kind`` that
    fieldkit wrote (:func:`fieldkit.atomic.owner.check_folder`); the new folder
    gets its :data:`~fieldkit.atomic.owner.MARKER_FILE`, the mode the umask asks
    for, and is flushed to the disk before it is swapped in. An existing
    ``path`` is kept untouched until the new folder is complete; if the block
    raises (or is interrupted) the temporary folder is removed and ``path`` is
    as it was.
    """
    path = Path(path)
    parent = check_parent(path, writable=False)
    remove_stale_temporaries(path)  # puts back a previous result a killed swap left hidden
    check_folder(path, kind)
    tmp: Path | None = None
    try:
        with _signals_deferred():
            try:
                made = Path(tempfile.mkdtemp(prefix=tmp_prefix(path), dir=parent))
            except OSError as err:
                raise ConfigError(f"cannot write {path}: {err.strerror or err}") from None
            _failpoint("store.tmp_created")  # the folder exists, its cleanup is not registered yet
            tmp = made
        try:
            yield tmp
            (tmp / MARKER_FILE).write_text(marker_text(kind), encoding="utf-8")
            os.chmod(tmp, fsops.umask_mode(folder=True))
            fsops.fsync_tree(tmp)
        except OSError as err:  # a full disk (ENOSPC, EFBIG) while the folder is written: the old one stays
            raise ConfigError(f"cannot write {path}: {err.strerror or err}") from None
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    _swap_in(tmp, path, parent)


def mark_folder(path: str | Path, kind: str) -> Path:
    """Write the :data:`~fieldkit.atomic.owner.MARKER_FILE` of a result folder built in place (sweep, reproduce)."""
    return atomic_write_text(Path(path) / MARKER_FILE, marker_text(kind))


def _swap_in(tmp: Path, path: Path, parent: Path) -> None:
    """Put the complete folder ``tmp`` at ``path``: the old or the new result is there at every instant.

    With an existing ``path`` the two are exchanged in one system call
    (:func:`fieldkit.atomic.fsops.exchange`) and the old one, now at ``tmp``, is
    removed. Where the platform cannot exchange, the old result is renamed to
    a hidden ``...-old-*`` name first; an interrupt between the two renames
    puts it back, and after a SIGKILL there the next write or read of
    ``path`` does (:func:`recover_hidden`).
    """
    old = None
    with _signals_deferred():  # no interrupt between the renames, nor while the previous folder is removed
        try:
            if os.path.lexists(path) and fsops.exchange(tmp, path):
                old, tmp = tmp, path
                _failpoint("store.between_renames")  # the new result is in, the old one not yet removed
            else:
                if os.path.lexists(path):
                    old = Path(tempfile.mkdtemp(prefix=f"{tmp_prefix(path)}old-", dir=parent))
                    os.rmdir(old)
                    os.replace(path, old)
                    _failpoint("store.between_renames")  # the previous result is hidden, the new one not yet in
                os.replace(tmp, path)
            fsops.fsync_dir(parent)
        except BaseException as err:
            if old is not None and old.exists() and not os.path.lexists(path):
                os.replace(old, path)  # the previous result goes back: nothing is lost
            if tmp != path:
                shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(err, OSError):
                raise ConfigError(f"cannot write {path}: {err.strerror or err}") from None
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
