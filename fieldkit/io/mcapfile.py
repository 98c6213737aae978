"""Bare MCAP reader for :mod:`fieldkit.io.raw` (profiles ros2, ros1, json)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io._common import ConnInfo, collect, merge_channels
from fieldkit.io.raw import RawSource

__all__ = ["open_mcap", "mcap_conns"]

_SCHEMA_FORMATS = {"ros2msg": "msg", "ros1msg": "msg", "ros2idl": "idl", "jsonschema": "jsonschema"}


def _encoding(enc: str) -> str:
    return {"cdr": "cdr", "ros1": "ros1", "json": "json"}.get(enc.lower(), enc.lower())


def mcap_conns(path: Path, index: int) -> tuple[list[ConnInfo], int, int]:
    """Connections and time span of one MCAP file."""
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        try:
            reader = make_reader(fh)
            summary = reader.get_summary()
        except Exception as err:  # mcap raises many types for bad files
            raise RecordingError(f"{path}: cannot read MCAP: {err}") from None
        if summary is None:
            raise RecordingError(f"{path}: MCAP file has no summary section")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        conns = []
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            text = schema.data.decode("utf-8", "replace") if schema else ""
            fmt = _SCHEMA_FORMATS.get(schema.encoding, schema.encoding) if schema else ""
            conns.append(ConnInfo((index, cid), ch.topic, schema.name if schema else "", _encoding(ch.message_encoding),
                                  text, fmt, int(counts.get(cid, 0))))
        stats = summary.statistics
        start = stats.message_start_time if stats and stats.message_count else 0
        end = stats.message_end_time if stats and stats.message_count else 0
    return conns, start, end


class _McapBackend:
    def __init__(self, paths: Sequence[Path], keys: dict[str, list[object]]) -> None:
        self.paths = list(paths)
        self.keys = keys

    def read(self, topics: Sequence[str]) -> dict[str, tuple[np.ndarray, list]]:
        from mcap.reader import make_reader

        parts: dict[str, list[tuple[np.ndarray, list]]] = {t: [] for t in topics}
        wanted = {k: t for t in topics for k in self.keys[t]}
        for i, path in enumerate(self.paths):
            ids = {cid for (fi, cid) in wanted if fi == i}
            if not ids:
                continue
            acc: dict[str, tuple[list[int], list[bytes]]] = {}
            with path.open("rb") as fh:
                reader = make_reader(fh)
                for _schema, channel, message in reader.iter_messages(
                        topics=[t for (fi, cid), t in wanted.items() if fi == i], log_time_order=False):
                    ts, ps = acc.setdefault(wanted[(i, channel.id)], ([], []))
                    ts.append(message.log_time)
                    ps.append(message.data)
            for topic, (ts, ps) in acc.items():
                parts[topic].append((np.asarray(ts, np.int64), ps))
        return collect(parts)


def open_mcap(paths: Sequence[Path], fmt: str = "mcap") -> RawSource:
    """Open one or several bare MCAP files as one recording."""
    conns: list[ConnInfo] = []
    starts, ends = [], []
    for i, path in enumerate(paths):
        c, s, e = mcap_conns(path, i)
        conns.extend(c)
        if s or e:
            starts.append(s)
            ends.append(e)
    channels, keys, findings = merge_channels(conns)
    return RawSource(format=fmt, paths=tuple(paths), channels=channels,
                     start_ns=min(starts, default=0), end_ns=max(ends, default=0),
                     findings=tuple(findings), _backend=_McapBackend(paths, keys))
