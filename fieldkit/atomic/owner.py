"""What an output may replace: only an earlier output of the same kind that fieldkit wrote.

One rule for every output path (a result folder, a TOML, an ``.rrd``):

- a missing path, or an empty folder for a folder output, is written;
- a symbolic link, a device node, a FIFO or a socket is never written
  (nor replaced): an output path must name the file or folder itself;
- an existing folder is replaced only if fieldkit wrote it as that kind —
  its :data:`MARKER_FILE` says so (results written before the marker
  existed are recognised by their ``result.json`` / ``report.json`` /
  ``meta.json``) — and it holds nothing but what that kind writes (a
  ``thesis.tex`` put beside a report keeps the report folder from being
  replaced);
- an existing file is replaced only if it carries the kind's own mark: the
  first line ``# <kind> written by fieldkit`` of a TOML (:func:`toml_header`),
  the recording property of an ``.rrd`` (:mod:`fieldkit.viz.rrdfile`).

Anything else is a :class:`~fieldkit.errors.ConfigError`, raised before any
work: "``PATH`` exists and is not a KIND written by fieldkit; choose another
path or remove it".
"""

from __future__ import annotations

import fnmatch
import json
import os
import stat
from collections.abc import Callable
from pathlib import Path

from fieldkit.atomic.temporaries import TMP_MARK as _TMP_MARK
from fieldkit.errors import ConfigError

__all__ = ["MARKER_FILE", "FOLDER_KINDS", "check_folder", "check_file", "check_plain", "read_head", "marker_text", "toml_header",
           "is_own_toml", "refuse"]

#: The file fieldkit writes into every result folder it makes: which command (kind) wrote the folder.
MARKER_FILE = ".fieldkit"

#: Per folder kind, the names (fnmatch patterns) of what it writes at its top level, and the entries whose
#: presence identifies a folder written before the marker (a ``result.json`` must name the kind too).
FOLDER_KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "import": (("aligned.parquet", "audit.json", "state.parquet", "thrust.parquet", "reference.parquet",
                "imu.parquet", "disturbance.parquet", "controller.parquet", "gps.parquet"),
               ("audit.json", "aligned.parquet")),
    "replay": (("result.json", "runs", "bags", "disturbance.parquet", "ensemble.parquet"), ("result.json",)),
    "report": (("report.html", "report.md", "report.json", "figures", "campaign.rrd"), ("report.json",)),
    "demo": (("result.json", "paper_run", "identified.toml", "replay", "report", "demo.rrd"), ("result.json",)),
    "sweep": (("result.json", "tasks"), ("result.json", "tasks")),
    "reproduce": (("result.json", "single", "sweep"), ("result.json", "single")),
    "recording": (("meta.json", "*.parquet"), ("meta.json",)),
}

_HEAD_BYTES = 4096


#: How messages name an output of each kind.
_LABELS = {"import": "import folder", "replay": "replay result", "report": "report folder", "demo": "demo folder",
           "sweep": "sweep folder", "reproduce": "reproduction folder", "recording": "stored recording",
           "rrd": "Rerun recording (.rrd)"}


def cannot_write(path: str | Path, why: str) -> ConfigError:
    """The one message of an output that cannot be written: ``cannot write <path>: <why>``."""
    return ConfigError(f"cannot write {path}: {why}")


def check_parent(path: str | Path, writable: bool = True) -> Path:
    """The folder ``path`` would be created in, which must exist (and, with ``writable``, be writable).

    The one output-target check every writer makes before any work.

    Raises:
        ConfigError: ``cannot write <path>: directory <parent> does not exist`` (or ``is not writable``).
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise cannot_write(path, f"directory {parent} does not exist")
    if writable and not os.access(parent, os.W_OK | os.X_OK):
        raise cannot_write(path, f"directory {parent} is not writable")
    return parent


def refuse(path: Path, kind: str, why: str = "") -> ConfigError:
    """The one error of this module: ``path`` exists and is not an earlier output of ``kind``."""
    detail = f" ({why})" if why else ""
    label = _LABELS.get(kind, kind)
    article = "an" if label[0] in "aeiou" else "a"
    return cannot_write(path, f"it exists and is not {article} {label} written by fieldkit{detail}; "
                              "choose another path or remove it")


def _lstat(path: Path) -> os.stat_result | None:
    try:
        return path.lstat()
    except (FileNotFoundError, NotADirectoryError):  # nothing there (the caller says why it cannot be made)
        return None
    except OSError as err:
        raise ConfigError(f"cannot write {path}: {err.strerror or err}") from None


def _not_a_plain_path(path: Path, st: os.stat_result) -> ConfigError | None:
    if stat.S_ISLNK(st.st_mode):
        try:
            to = os.readlink(path)
        except OSError:
            to = "?"
        return ConfigError(f"cannot write {path}: it is a symbolic link (to {to}); fieldkit never writes through "
                           "or replaces a link: give the real path or remove the link")
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        return ConfigError(f"cannot write {path}: it is a device, FIFO or socket, not a file or folder; "
                           "choose another path")
    return None


def _plain_stat(path: Path) -> os.stat_result | None:
    """``lstat`` of an output path, None when nothing is there; a link, device, FIFO or socket is refused."""
    st = _lstat(path)
    bad = None if st is None else _not_a_plain_path(path, st)
    if bad is not None:
        raise bad
    return st


def check_plain(path: str | Path) -> Path:
    """Refuse an output path that is a symbolic link (even a dangling one), a device, a FIFO or a socket.

    Raises:
        ConfigError: ``path`` is one of those.
    """
    path = Path(path)
    _plain_stat(path)
    return path


def marker_text(kind: str) -> str:
    """The content of :data:`MARKER_FILE` for a folder of ``kind``."""
    from fieldkit import __version__

    return json.dumps({"written_by": "fieldkit", "kind": kind, "fieldkit_version": __version__}) + "\n"


def read_head(path: Path, size: int = _HEAD_BYTES) -> bytes | None:
    """The first ``size`` bytes of the regular file ``path`` (not following a link, never blocking), or None."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        return os.read(fd, size)
    except OSError:
        return None
    finally:
        os.close(fd)


def _marked_kind(folder: Path) -> str | None:
    head = read_head(folder / MARKER_FILE)
    if head is None:
        return None
    try:
        data = json.loads(head.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    if isinstance(data, dict) and data.get("written_by") == "fieldkit" and isinstance(data.get("kind"), str):
        return str(data["kind"])
    return None


def _legacy(folder: Path, kind: str, evidence: tuple[str, ...]) -> bool:
    """A folder written before the marker: an identifying entry is there, and a result.json names ``kind``."""
    if "result.json" in evidence and os.path.lexists(folder / "result.json"):
        head = read_head(folder / "result.json", 1 << 22)
        try:
            data = json.loads((head or b"").decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError):
            return False
        return isinstance(data, dict) and data.get("kind") == kind and "fieldkit_version" in data
    return any(os.path.lexists(folder / name) for name in evidence if name != "result.json")


def check_folder(path: str | Path, kind: str) -> Path:
    """Check that a result folder of ``kind`` may be written at ``path`` (see the module docstring).

    Raises:
        ConfigError: ``path`` is a link, a file, a device, or a folder fieldkit did not write as ``kind``.
    """
    path = Path(path)
    if kind not in FOLDER_KINDS:
        raise ValueError(f"unknown folder kind {kind!r}")
    st = _plain_stat(path)
    if st is None:
        return path
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"cannot write {path}: it is a file, not a directory; choose another path")
    try:
        names = sorted(p.name for p in path.iterdir())
    except OSError as err:
        raise ConfigError(f"cannot read {path}: {err.strerror or err}") from None
    if not names:
        return path
    patterns, evidence = FOLDER_KINDS[kind]
    foreign = [n for n in names if n != MARKER_FILE and _TMP_MARK not in n
               and not any(fnmatch.fnmatchcase(n, p) for p in patterns)]
    marked = _marked_kind(path)
    if marked is not None and marked != kind:
        raise refuse(path, kind, f"it is a fieldkit {marked} result")
    if marked is None and not _legacy(path, kind, evidence):
        raise refuse(path, kind, f"no {MARKER_FILE} marker; it holds {_listing(names)}")
    if foreign:
        raise ConfigError(f"cannot write {path}: it holds files fieldkit {kind} did not write ({_listing(foreign)}), "
                          "which replacing it would delete; move them out or choose another path")
    return path


def _listing(names: list[str]) -> str:
    return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")


def check_file(path: str | Path, kind: str, is_own: Callable[[Path], bool] | None = None) -> Path:
    """Check that a file output of ``kind`` may be written at ``path``: new, or an earlier one ``is_own`` accepts.

    With ``is_own`` None only a new path passes (an existing regular file is
    accepted only inside a result folder being written, where callers pass
    no kind at all and this check is not made).

    Raises:
        ConfigError: ``path`` is a link, a folder, a device, or a file that is not fieldkit's ``kind``.
    """
    path = Path(path)
    st = _plain_stat(path)
    if st is None:
        return path
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"cannot write {path}: it is a directory")
    if is_own is None or not is_own(path):
        raise refuse(path, kind)
    return path


def toml_header(kind: str) -> str:
    """The first line of every TOML of ``kind`` fieldkit writes (``# mapping file written by fieldkit``)."""
    return f"# {kind} written by fieldkit"


#: First lines of TOML files written before the header existed, by kind.
_LEGACY_TOML = {"mapping file": ("# fieldkit topic mapping proposed for",),
                "parameter file": ("# identified by fieldkit sysid",)}


def is_own_toml(kind: str) -> Callable[[Path], bool]:
    """A recogniser of the TOML files of ``kind`` fieldkit wrote: by their first line."""
    starts = (toml_header(kind),) + _LEGACY_TOML.get(kind, ())

    def recognise(path: Path) -> bool:
        head = read_head(path, 512)
        if head is None:
            return False
        first = head.split(b"\n", 1)[0].decode("utf-8", "replace").rstrip("\r")
        return any(first == s or first.startswith(s + " ") for s in starts)

    return recognise
