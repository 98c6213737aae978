"""Raw access to recordings: channels, log times and serialized payloads.

:func:`open_raw` detects the format of one recording (a ROS1 ``.bag`` or
several split ones, a rosbag2 directory with MCAP or sqlite3 storage, a bare
``.mcap`` file) and returns a :class:`RawSource`. ``RawSource.read(topics)``
returns the serialized messages of just those topics as :class:`RawTopic`
objects, which :func:`fieldkit.io.decode.decode_topic` turns into columns.

Nothing here deserializes a message: this layer only finds bytes, so a large
LiDAR topic that nobody asked for costs little more than skipping it.

Damaged files are read as far as they are intact (see
:mod:`fieldkit.io.readers.salvage`); what was lost is reported in
``RawSource.findings``. Paths that are not recordings raise
:class:`~fieldkit.errors.RecordingError` with a one-line message.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from fieldkit.errors import RecordingError
from fieldkit.io.readers.rosbag2dir import storage_of
from fieldkit.io.readers.source import (
    EXPECTED,
    FORMATS,
    Channel,
    RawSource,
    RawTopic,
    TopicData,
    describe_paths,
    normalize_msgtype,
)
from fieldkit.io.readers.typestores import definition_findings

__all__ = [
    "Channel",
    "RawTopic",
    "RawSource",
    "TopicData",
    "open_raw",
    "normalize_msgtype",
    "FORMATS",
    "EXPECTED",
    "OPENERS",
]

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"

# The openers import their reader when a recording of its format is opened: an MCAP import loads none of the
# ROS1 reader, nor the salvage that only a damaged file needs.

def _open_ros1(paths: Sequence[Path], fmt: str, verify_crc: bool) -> RawSource:
    from fieldkit.io.readers.ros1file import open_ros1

    return open_ros1(paths, fmt, verify_crc)


def _open_rosbag2(paths: Sequence[Path], fmt: str, verify_crc: bool) -> RawSource:
    from fieldkit.io.readers.rosbag2dir import open_rosbag2

    return open_rosbag2(paths, fmt, verify_crc)


def _open_mcap(paths: Sequence[Path], fmt: str, verify_crc: bool) -> RawSource:
    from fieldkit.io.readers.mcapfile import open_mcap

    return open_mcap(paths, fmt, verify_crc)


#: format -> opener ``(paths, format, verify_crc) -> RawSource``; one entry per name in ``FORMATS``.
OPENERS: dict[str, Callable[[Sequence[Path], str, bool], RawSource]] = {
    "ros1": _open_ros1,
    "rosbag2-mcap": _open_rosbag2,
    "rosbag2-sqlite3": _open_rosbag2,
    "mcap": _open_mcap,
}


def _head(path: Path, n: int = 16) -> bytes:
    try:
        with path.open("rb") as fh:
            return fh.read(n)
    except OSError as err:
        raise RecordingError(f"{path}: cannot be read ({err.strerror}); {EXPECTED}") from err


def _check_file(path: Path, magic: bytes, what: str) -> None:
    if path.stat().st_size == 0:
        raise RecordingError(f"{path} is empty (0 bytes); {EXPECTED}")
    head = _head(path, len(magic))
    if len(head) < len(magic) and magic.startswith(head):
        raise RecordingError(f"{path} is cut short ({len(head)} bytes, inside the {what} file magic); "
                             "no message can be recovered")
    if head != magic:
        raise RecordingError(f"{path} is not {what} (it does not start with the {what} magic bytes); {EXPECTED}")


def _suffix(path: Path) -> str:
    """Lower-case suffix; ``x.bag.active`` (a ROS1 recorder that never closed the bag) counts as ``.bag``."""
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes[-2:] == [".bag", ".active"]:
        return ".bag"
    return path.suffix.lower()


def _detect(paths: list[Path]) -> tuple[str, list[Path]]:
    """Format name and the normalised list of paths."""
    for p in paths:
        if not p.exists():
            raise RecordingError(f"{p} does not exist; {EXPECTED}")
        if not (p.is_dir() or p.is_file()):  # a FIFO, a device (/dev/zero), a socket: would block or never end
            raise RecordingError(f"{p} is not a regular file or a directory (a pipe, device or socket); {EXPECTED}")
    if len(paths) == 1 and paths[0].is_dir():
        d = paths[0]
        meta = d / "metadata.yaml"
        if meta.is_file():
            return f"rosbag2-{storage_of(d)}", [d]
        mcaps = sorted(d.glob("*.mcap"))
        dbs = sorted(d.glob("*.db3"))
        bags = sorted(p for p in d.iterdir() if p.is_file() and _suffix(p) == ".bag")
        if mcaps and not dbs and not bags:
            return "rosbag2-mcap", [d]
        if dbs and not mcaps and not bags:
            return "rosbag2-sqlite3", [d]
        if bags and not mcaps and not dbs:
            return _detect(bags)  # a directory of split ROS1 bags
        raise RecordingError(f"{d} is a directory but not a recording (no metadata.yaml, and not one kind of "
                             f".mcap/.db3/.bag files in it); {EXPECTED}")
    if any(p.is_dir() for p in paths):
        raise RecordingError(f"{describe_paths(paths)}: give one rosbag2 directory, or one or more files, not both; {EXPECTED}")
    if len(paths) == 1 and paths[0].name == "metadata.yaml":
        return _detect([paths[0].parent])
    suffixes = {_suffix(p) for p in paths}
    if len(suffixes) > 1:
        kinds = ", ".join(sorted(s or "(none)" for s in suffixes))
        raise RecordingError(f"{describe_paths(paths)}: mixed formats ({kinds}); one recording is either ROS1 .bag "
                             f"files, one rosbag2 directory or .mcap files")
    suffix = suffixes.pop()
    if suffix == ".bag":
        for p in paths:
            _check_file(p, _ROS1_MAGIC, "a ROS1 bag (format 2.0)")
        return "ros1", paths
    if suffix == ".mcap":
        for p in paths:
            _check_file(p, _MCAP_MAGIC, "an MCAP file")
        if len(paths) == 1 and (paths[0].parent / "metadata.yaml").is_file():
            return _detect([paths[0].parent])
        return "mcap", paths
    if suffix == ".db3":
        for p in paths:
            _check_file(p, _SQLITE_MAGIC, "a rosbag2 sqlite3 database")
        if len(paths) == 1 and (paths[0].parent / "metadata.yaml").is_file():
            return _detect([paths[0].parent])
        return "rosbag2-sqlite3", paths
    # Unknown suffix (a renamed or suffix-less file): sniff the content.
    sniffed: set[str] = set()
    for p in paths:
        head = _head(p)
        if not head:
            raise RecordingError(f"{p} is empty (0 bytes); {EXPECTED}")
        kind = next((k for k, magic in ((".bag", _ROS1_MAGIC), (".mcap", _MCAP_MAGIC), (".db3", _SQLITE_MAGIC))
                     if head.startswith(magic[:16])), None)
        if kind is None:
            raise RecordingError(f"{p}: unknown recording suffix {suffix or '(none)'!r} and its content is not a "
                                 f"ROS1 bag, MCAP or sqlite3 file; {EXPECTED}")
        sniffed.add(kind)
    if len(sniffed) > 1:
        raise RecordingError(f"{describe_paths(paths)}: mixed formats ({', '.join(sorted(sniffed))} content)")
    return {".bag": "ros1", ".mcap": "mcap", ".db3": "rosbag2-sqlite3"}[sniffed.pop()], paths


def open_raw(paths: str | Path | Sequence[str | Path], *, verify_crc: bool = False) -> RawSource:
    """Open one recording for raw reading; the format is detected from the path(s).

    ``paths`` is a ROS1 ``.bag`` (or several, read as one split recording
    merged in time order), a rosbag2 directory (MCAP or sqlite3 storage), a
    ``.db3`` file or one or more bare ``.mcap`` files.

    MCAP chunk CRCs are checked whenever a chunk's bytes are read anyway
    (compressed chunks, files walked because their summary is missing).
    Uncompressed chunks of an indexed file are only checked for structure
    (every indexed message record has the right opcode, channel and length)
    unless ``verify_crc`` is true: a CRC reads every byte of the chunk, which
    would make an unwanted LiDAR topic cost a full read.

    Raises:
        RecordingError: the path does not exist, is empty, is not a recording
            or mixes formats (one-line message naming the path).
    """
    if isinstance(paths, (str, Path)):
        plist = [Path(paths)]
    else:
        plist = [Path(p) for p in paths]
    if not plist:
        raise RecordingError(f"no recording path given; {EXPECTED}")
    fmt, plist = _detect(plist)
    src = OPENERS[fmt](plist, fmt, verify_crc)
    return replace(src, findings=src.findings + tuple(definition_findings(src.channels)))
