"""rosbag2 recordings (MCAP or sqlite3 storage) for :mod:`fieldkit.io.readers.raw`.

``metadata.yaml`` names the storage plugin and files; the storage files
themselves are read directly (MCAP through :mod:`fieldkit.io.readers.mcapfile`,
sqlite3 through :mod:`fieldkit.io.readers.rosbag2_sqlite`, which also salvages
truncated and damaged ``.db3`` files), because the definitions and QoS stored
in them do not always agree with the metadata (real bags made by
``ros2 bag record`` differ in QoS defaults). A directory whose
``metadata.yaml`` is missing — a recorder that never closed cleanly — is read
from its storage files with a finding.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io.readers._common import ConnInfo, make_source
from fieldkit.io.readers.inflate import InflateError, inflate
from fieldkit.io.readers.source import EXPECTED, Backend, RawSource, TopicData
from fieldkit.recording.findings import Finding

__all__ = ["open_rosbag2", "storage_of", "read_metadata"]


def _load_yaml(text: str) -> Any:
    """Parse YAML with PyYAML's C loader (much faster than ruamel's pure-Python one), else ruamel."""
    try:
        import yaml

        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    except ImportError:  # pragma: no cover - PyYAML comes with mcap-ros1-support
        from ruamel.yaml import YAML

        return YAML(typ="safe").load(text)
    return yaml.load(text, Loader=loader)


def read_metadata(directory: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of ``metadata.yaml``."""
    path = directory / "metadata.yaml"
    try:
        info = _load_yaml(path.read_text())["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("not a mapping")
    except Exception as err:
        why = " ".join(str(err).split())[:200]
        raise RecordingError(f"{path} is not rosbag2 metadata ({type(err).__name__}: {why}); {EXPECTED}") from None
    return info


def storage_of(directory: Path) -> str:
    """Storage plugin named in ``metadata.yaml`` ("mcap" or "sqlite3").

    A cheap text search first (the YAML is parsed once, when the recording is opened).
    """
    import re

    try:
        found = re.search(r"^\s*storage_identifier:\s*['\"]?(\w+)", (directory / "metadata.yaml").read_text(), re.M)
    except (OSError, UnicodeDecodeError):
        found = None
    storage = found.group(1) if found else str(read_metadata(directory).get("storage_identifier", "")).strip()
    if storage not in ("mcap", "sqlite3"):
        raise RecordingError(f"{directory}: rosbag2 storage {storage!r} is not supported (fieldkit reads mcap and sqlite3)")
    return storage


def _storage_files(directory: Path, storage: str, info: dict[str, Any] | None) -> tuple[list[Path], list[Finding]]:
    suffix = ".mcap" if storage == "mcap" else ".db3"
    if info is None:
        files = sorted(p for p in directory.glob(f"*{suffix}") if p.is_file())
        return files, [Finding("warning", "missing_metadata", None,
                               f"{directory} has no metadata.yaml (the recorder probably did not close cleanly); "
                               f"read {len(files)} {suffix} file(s) directly")]
    listed = info.get("relative_file_paths", [])
    if not isinstance(listed, list) or not all(isinstance(x, str) and x for x in listed):
        raise RecordingError(f"{directory / 'metadata.yaml'}: relative_file_paths must be a list of file names, "
                             f"got {str(listed)[:80]!r}; {EXPECTED}")
    files = [directory / PurePath(x).name for x in listed]
    findings = []
    if missing := [f for f in files if not f.exists()]:
        findings.append(Finding("warning", "missing_file", None,
                                "storage files listed in metadata.yaml are missing: " + ", ".join(f.name for f in missing)))
        files = [f for f in files if f.exists()]
    if odd := [f for f in files if not f.is_file()]:
        findings.append(Finding("warning", "missing_file", None, "storage files listed in metadata.yaml are not "
                                "regular files (a directory, pipe or device): " + ", ".join(f.name for f in odd)))
        files = [f for f in files if f.is_file()]
    mode = str(info.get("compression_mode", "") or "").lower()
    if mode not in ("", "none", "message") or mode == "message" and info.get("compression_format") != "zstd":
        raise RecordingError(f"{directory}: compressed rosbag2 recordings "
                             f"({info.get('compression_mode')}/{info.get('compression_format')}) are not supported "
                             "(fieldkit reads uncompressed and zstd message-compressed ones); "
                             "decompress with `ros2 bag convert` first")
    if not files:
        raise RecordingError(f"{directory}: rosbag2 recording without any {suffix} storage file")
    return files, findings


class _Unzstd:
    """Backend wrapper for zstd message compression (``compression_mode: message``)."""

    def __init__(self, inner: Backend) -> None:
        self.inner = inner

    def read(self, topics: Sequence[str]) -> dict[str, TopicData]:
        out = {}
        for topic, (times, payloads, found) in self.inner.read(topics).items():
            findings = list(found)
            plain, keep = [], []
            for i, p in enumerate(payloads):
                try:
                    plain.append(inflate("zstd", p, None))
                    keep.append(i)
                except InflateError as err:
                    findings.append(Finding("warning", "corrupt_message", topic,
                                            f"message at log time {times[i]} ns does not decompress ({err}); skipped"))
            out[topic] = TopicData(np.asarray(times)[keep], plain, findings)
        return out


def open_rosbag2(paths: Sequence[Path], fmt: str, verify_crc: bool = False) -> RawSource:
    """Open a rosbag2 directory (or bare ``.db3`` files when ``paths`` are files)."""
    from dataclasses import replace

    directory = paths[0] if len(paths) == 1 and paths[0].is_dir() else None
    info = read_metadata(directory) if directory and (directory / "metadata.yaml").is_file() else None
    src = _open_storage(paths, fmt, verify_crc, info)
    if info and str(info.get("compression_mode", "") or "").lower() == "message" and src._backend is not None:
        src = replace(src, _backend=_Unzstd(src._backend))
    return src


def _open_storage(paths: Sequence[Path], fmt: str, verify_crc: bool, info: dict[str, Any] | None) -> RawSource:
    storage = fmt.removeprefix("rosbag2-")
    if len(paths) == 1 and paths[0].is_dir():
        directory = paths[0]
        files, findings = _storage_files(directory, storage, info)
        shown: tuple[Path, ...] = (directory,)
    else:
        files, findings, shown = list(paths), [], tuple(paths)
    if storage == "mcap":
        from fieldkit.io.readers.mcapfile import open_mcap

        src = open_mcap(files, fmt=fmt, verify_crc=verify_crc)
        return RawSource(format=fmt, paths=shown, channels=src.channels, start_ns=src.start_ns, end_ns=src.end_ns,
                         findings=tuple(findings) + src.findings, _backend=src._backend)
    from fieldkit.io.readers.rosbag2_sqlite import SqliteBackend, open_db

    conns: list[ConnInfo] = []
    dbs = []
    spans: list[tuple[int, int]] = []
    for i, path in enumerate(files):
        db, c, lo, hi, more = open_db(path, i)
        dbs.append(db)
        conns.extend(c)
        findings.extend(more)
        if any(x.count for x in c):
            spans.append((lo, hi))
    return make_source(fmt, shown, conns, spans, findings, lambda keys: SqliteBackend(dbs, keys))
