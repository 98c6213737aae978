"""The values a format reader hands out: channels, serialized topics and the opened source.

Every back end (:mod:`.ros1file`, :mod:`.mcapfile`, :mod:`.rosbag2dir`,
:mod:`.rosbag2_sqlite`) builds these types and :mod:`.raw` dispatches to the
back ends; this module imports neither, so imports run one way: value types
at the bottom, back ends above them, the dispatcher on top.
"""

from __future__ import annotations

import gc
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np

from fieldkit.errors import RecordingError
from fieldkit.io.layout import FORMATS
from fieldkit.recording.findings import Finding

__all__ = [
    "Channel",
    "RawTopic",
    "RawSource",
    "TopicData",
    "shown",
    "Backend",
    "normalize_msgtype",
    "describe_paths",
    "no_gc",
    "FORMATS",
    "EXPECTED",
]

EXPECTED = ("fieldkit expected a ROS1 .bag file (or several split ones), a rosbag2 directory "
            "with metadata.yaml, a .db3 file, or an .mcap file")


def normalize_msgtype(msgtype: str) -> str:
    """ROS2-style type name: ``nav_msgs/Odometry`` -> ``nav_msgs/msg/Odometry``."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return msgtype.strip()


def describe_paths(paths: Sequence[Path]) -> str:
    """The first path, and how many more there are, for one-line messages."""
    return str(paths[0]) if len(paths) == 1 else f"{paths[0]} (+{len(paths) - 1} more)"


@contextmanager
def no_gc() -> Iterator[None]:
    """Pause the cyclic garbage collector while creating many small acyclic objects (payload views).

    Hundreds of thousands of memoryviews trigger repeated collections that scan
    every live object; they form no cycles, so pausing is safe. The previous
    state is restored on exit.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()



def shown(text: str, limit: int = 200) -> str:
    """``text`` (a topic, type or frame name from a recording) safe inside a one-line message.

    Control characters (newlines, ANSI escapes) are written as Python escapes, so a name
    cannot forge a line or move a terminal's cursor; overlong names are cut at ``limit``.
    """
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[:limit])
    return out + ("…" if len(text) > limit else "")

@dataclass(frozen=True)
class Channel:
    """One topic of a recording.

    ``msgdef_format`` tells how ``msgdef`` is written: ``"msg"`` (ROS .msg
    text, dependencies separated by ``====`` lines), ``"idl"``,
    ``"jsonschema"`` or ``""`` when the recording carries no definition.
    """

    topic: str
    msgtype: str
    encoding: str
    msgdef: str
    count: int
    msgdef_format: str = "msg"


class TopicData(NamedTuple):
    """What a back end read of one topic: log times (int64 ns, any order), payloads, read findings."""

    times: np.ndarray
    payloads: Sequence[bytes | memoryview]
    findings: Sequence[Finding] = ()

    @classmethod
    def empty(cls) -> TopicData:
        return cls(np.zeros(0, np.int64), [])


@dataclass(frozen=True)
class RawTopic:
    """The serialized messages of one topic, sorted by log time.

    ``payloads`` is a sequence of ``bytes``/``memoryview`` objects: a list, or (for
    memory-mapped and chunked files) a :class:`~fieldkit.io.readers.payloads.Payloads` that
    stores them as spans of a few buffers and makes each memoryview on access.

    ``findings`` holds what went wrong while reading this topic's bytes (a
    chunk skipped because its CRC or compression is bad): problems that are
    only seen when the bytes are read, unlike ``RawSource.findings``.
    """

    channel: Channel
    log_time_ns: np.ndarray
    payloads: Sequence[bytes | memoryview]
    findings: tuple[Finding, ...] = ()

    def __len__(self) -> int:
        return len(self.payloads)


class Backend(Protocol):
    """What a format reader provides to :class:`RawSource`."""

    def read(self, topics: Sequence[str]) -> dict[str, TopicData]:
        """Per wanted topic, the :class:`TopicData` read (topics without messages may be left out)."""


@dataclass(frozen=True)
class RawSource:
    """An opened recording: its channels and a way to read their bytes.

    ``start_ns``/``end_ns`` are the log times of the first and last message (0
    for a recording without messages). ``findings`` are what opening found:
    salvage (``truncated``, ``corrupt_chunk``, ``corrupt_record``,
    ``missing_metadata``, ``missing_file``; info: ``unindexed`` for an MCAP file
    without a usable summary, ``unmerged_wal`` for a sqlite write-ahead log that
    was read), definitions (``missing_definition``, ``definition_fallback``,
    ``unsupported_encoding``) and ``type_conflict``. Damage only seen while
    reading bytes is in :attr:`RawTopic.findings` (``corrupt_chunk``,
    ``corrupt_record``, ``corrupt_message``).
    """

    format: str
    paths: tuple[Path, ...]
    channels: tuple[Channel, ...]
    start_ns: int
    end_ns: int
    findings: tuple[Finding, ...] = ()
    _backend: Backend | None = field(default=None, repr=False, compare=False)

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(c.topic for c in self.channels)

    @property
    def message_count(self) -> int:
        return sum(c.count for c in self.channels)

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9

    def channel(self, topic: str) -> Channel:
        """The channel of ``topic``; a clear error if the recording has none."""
        for chan in self.channels:
            if chan.topic == topic:
                return chan
        have = ", ".join(shown(t) for t in self.topics) or "none"
        raise RecordingError(f"{describe_paths(self.paths)} has no topic {topic!r} (it has: {have})")

    def read(self, topics: Iterable[str]) -> dict[str, RawTopic]:
        """Serialized messages of ``topics`` only, each sorted by log time."""
        wanted = list(dict.fromkeys(topics))
        chans = {t: self.channel(t) for t in wanted}
        if not wanted:
            return {}
        if self._backend is None:
            raise RecordingError(f"{describe_paths(self.paths)} was not opened with open_raw()")
        with no_gc():
            got = self._backend.read(wanted)
        out: dict[str, RawTopic] = {}
        for topic in wanted:
            data = got.get(topic) or TopicData.empty()
            times = np.asarray(data.times, dtype=np.int64)
            payloads: Sequence[bytes | memoryview] = data.payloads
            if len(times) > 1 and np.any(np.diff(times) < 0):
                order = np.argsort(times, kind="stable")
                times = times[order]
                take = getattr(payloads, "take", None)
                payloads = take(order) if take is not None else [payloads[i] for i in order]
            out[topic] = RawTopic(chans[topic], times, payloads, tuple(data.findings))
        return out
