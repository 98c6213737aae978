"""ROS1 bag (format 2.0) reader for :mod:`fieldkit.io.raw`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io._common import ConnInfo, collect, merge_channels
from fieldkit.io.raw import RawSource

__all__ = ["open_ros1"]


class _Ros1Backend:
    def __init__(self, paths: Sequence[Path], keys: dict[str, list[object]]) -> None:
        self.paths = list(paths)
        self.keys = keys

    def read(self, topics: Sequence[str]) -> dict[str, tuple[np.ndarray, list]]:
        from rosbags.rosbag1 import Reader

        parts: dict[str, list[tuple[np.ndarray, list]]] = {t: [] for t in topics}
        wanted = {k: t for t in topics for k in self.keys[t]}
        for i, path in enumerate(self.paths):
            with Reader(path) as reader:
                conns = [c for c in reader.connections if (i, c.id) in wanted]
                if not conns:
                    continue
                acc: dict[str, tuple[list[int], list[bytes]]] = {}
                for conn, t, data in reader.messages(connections=conns):
                    ts, ps = acc.setdefault(wanted[(i, conn.id)], ([], []))
                    ts.append(t)
                    ps.append(data)
                for topic, (ts, ps) in acc.items():
                    parts[topic].append((np.asarray(ts, np.int64), ps))
        return collect(parts)


def open_ros1(paths: Sequence[Path]) -> RawSource:
    """Open one or several (split) ROS1 bags as one recording."""
    from rosbags.rosbag1 import Reader, ReaderError

    conns: list[ConnInfo] = []
    starts, ends = [], []
    for i, path in enumerate(paths):
        try:
            with Reader(path) as reader:
                for c in reader.connections:
                    conns.append(ConnInfo((i, c.id), c.topic, c.msgtype, "ros1", c.msgdef.data, "msg", c.msgcount))
                if reader.message_count:
                    starts.append(reader.start_time)
                    ends.append(reader.end_time)
        except ReaderError as err:
            raise RecordingError(f"{path}: cannot read ROS1 bag: {err}") from None
    channels, keys, findings = merge_channels(conns)
    return RawSource(format="ros1", paths=tuple(paths), channels=channels,
                     start_ns=min(starts, default=0), end_ns=max(ends, default=0),
                     findings=tuple(findings), _backend=_Ros1Backend(paths, keys))
