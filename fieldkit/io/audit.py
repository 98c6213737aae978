"""Data-quality audit of a recording's topics.

For every topic: message count and rate, holes (``dropout`` when a few
messages are missing, ``gap`` when the topic is silent for a long time),
duplicate and non-monotonic stamps, NaN/Inf values, clock jumps (header
stamps that leap while the log clock does not), the offset of header stamps
from log times, and empty topics. Every problem becomes a
:class:`~fieldkit.recording.recording.Finding` with a severity (``info``,
``warning``, ``error``); the numbers are kept in :class:`TopicStats`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.recording.arrays import median, side_by_side_runs
from fieldkit.recording.findings import Finding

__all__ = ["TopicStats", "AuditReport", "AuditLimits", "audit_topic", "audit_counts", "inspect_recording",
           "BULKY_TYPES", "rate_kind", "dominant_interval", "EVENT_TYPES", "MULTI_FRAME_TYPES"]

#: Types published on events (log lines, parameter changes, mission items, state changes), not at a rate.
EVENT_TYPES: frozenset[str] = frozenset({
    "rcl_interfaces/msg/Log", "rosgraph_msgs/msg/Log", "rcl_interfaces/msg/ParameterEvent",
    "mavros_msgs/msg/WaypointList", "mavros_msgs/msg/WaypointReached", "mavros_msgs/msg/StatusText",
    "mavros_msgs/msg/Waypoint", "mavros_msgs/msg/HomePosition", "mavros_msgs/msg/ExtendedState",
    "mavros_msgs/msg/State", "lifecycle_msgs/msg/TransitionEvent", "rosgraph_msgs/msg/TopicStatistics",
    "action_msgs/msg/GoalStatusArray", "actionlib_msgs/msg/GoalStatusArray",
})
#: Types that carry several frames per message, published by several nodes at their own rates.
MULTI_FRAME_TYPES: frozenset[str] = frozenset({"tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"})
_EVENT_WORDS = frozenset({"rosout", "rosout_agg", "parameter_events", "events", "event", "mission", "waypoints",
                          "statustext", "state", "status", "log", "transition_event"})
_LATCHED_WORDS = frozenset({"tf_static", "robot_description", "map_metadata", "static"})


@dataclass(frozen=True)
class AuditLimits:
    """Thresholds of the audit.

    Attributes:
        hole_factor: A sample interval longer than this many median intervals is a hole.
        gap_s: A hole at least this long is a ``gap`` (warning), shorter ones are ``dropout``.
        dropout_warn_fraction: Dropouts above this fraction of the expected messages warn.
        clock_jump_s: Header and log clocks disagreeing on one interval by more than this is a jump.
        offset_info_s, offset_warn_s: |median(log - header)| reported as info / warning above these.
    """

    hole_factor: float = 1.5
    gap_s: float = 1.0
    dropout_warn_fraction: float = 0.01
    clock_jump_s: float = 1.0
    offset_info_s: float = 0.05
    offset_warn_s: float = 1.0


@dataclass(frozen=True)
class TopicStats:
    """Numbers the audit measured on one topic (times in s, rates in Hz)."""

    topic: str
    msgtype: str
    count: int
    duration_s: float
    rate_hz: float
    nominal_rate_hz: float
    dropouts: int = 0
    gaps: int = 0
    longest_hole_s: float = 0.0
    duplicates: int = 0
    non_monotonic: int = 0
    nonfinite_rows: int = 0
    clock_jumps: int = 0
    header_offset_s: float | None = None
    time_source: str = "log"
    rate_kind: str = "periodic"

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class AuditReport:
    """Per-topic stats and all findings."""

    topics: tuple[TopicStats, ...]
    findings: tuple[Finding, ...]

    def to_dict(self) -> dict:
        return {"topics": [t.to_dict() for t in self.topics], "findings": [f.to_dict() for f in self.findings]}


def _words(topic: str) -> set[str]:
    name = topic.lower().strip("/")
    return set(name.replace("-", "_").split("/")) | set(name.replace("/", "_").replace("-", "_").split("_"))


def rate_kind(topic: str, msgtype: str, stamps_ns: np.ndarray) -> tuple[str, str]:
    """How a topic is published: ``periodic`` or one without a dropout figure (and why).

    ``multi-frame`` (tf: several transforms per message from several nodes),
    ``latched`` (sent once or on connection: tf_static, descriptions, or at
    most 3 messages), ``event`` (log output, parameter events, mission items,
    state changes). ``bursty`` and ``irregular`` (intervals that are not
    multiples of one period) are decided from the arrivals by :func:`audit_topic`.
    """
    words = _words(topic)
    n = len(stamps_ns)
    if words & _LATCHED_WORDS or n <= 3:
        return "latched", (f"latched/static topic ({n} message{'s' if n != 1 else ''})" if n > 3 or words &
                           _LATCHED_WORDS else f"only {n} message{'s' if n != 1 else ''}")
    if msgtype in MULTI_FRAME_TYPES:
        return "multi-frame", "several frames per message from several publishers"
    if msgtype in EVENT_TYPES or words & _EVENT_WORDS and not msgtype.startswith(("nav_msgs/", "sensor_msgs/",
                                                                                 "geometry_msgs/")):
        return "event", f"event topic ({msgtype or 'unknown type'}): published when something happens"
    return "periodic", ""


def dominant_interval(dt_s: np.ndarray, by_time: bool = True) -> float:
    """The most common interval [s]: of the time (robust to bursts of back-to-back messages) or of the count.

    Intervals are binned on a log scale (10 bins per decade). ``by_time``
    weights them by their length, so a thousand 10-µs intervals inside bursts
    do not outweigh the 0.1 s between the bursts; by count (for intervals
    between bursts) heavy dropouts do not pass for a lower rate. The result is
    the median interval of the heaviest bin; 0 when there is no positive interval.
    """
    pos = np.asarray(dt_s, float)
    pos = pos[pos > 0]
    if not len(pos):
        return 0.0
    logs = np.floor(np.log10(pos) * 10).astype(np.int64)
    bins, inverse = np.unique(logs, return_inverse=True)
    weight = np.bincount(inverse, weights=pos if by_time else None)
    best = int(np.argmax(weight))
    return float(median(pos[inverse == best]))


def _burst_starts(ordered_ns: np.ndarray, period_s: float) -> np.ndarray:
    """First stamp of each burst: messages closer than a quarter period to the previous one join its burst."""
    if len(ordered_ns) < 2:
        return ordered_ns
    gap = np.diff(ordered_ns) * 1e-9 >= 0.25 * period_s
    return ordered_ns[np.concatenate(([True], gap))]


def _nonfinite(columns: Mapping[str, np.ndarray], n: int) -> tuple[int, list[str]]:
    bad_rows = np.zeros(n, dtype=bool)
    names = []
    suspect: set[str] = set()
    with np.errstate(over="ignore", invalid="ignore"):  # a sum that overflows is only checked value by value
        for run, in_run in side_by_side_runs(columns, n):  # NaN and +-Inf carry into a sum: a finite one
            if not np.isfinite(np.add.reduce(run, axis=None)):  # clears every column of the run at once
                suspect.update(in_run)
    for name, col in columns.items():
        arr = np.asarray(col)
        if name not in suspect:
            continue
        with np.errstate(over="ignore", invalid="ignore"):
            if np.isfinite(np.add.reduce(arr, axis=None)):
                continue
        bad = ~np.isfinite(arr.reshape(n, -1)).all(axis=1)
        if bad.any():
            bad_rows |= bad
            names.append(name)
    return int(bad_rows.sum()), names


def _order_findings(topic: str, source: str, non_mono: int, n: int) -> list[Finding]:
    """Stamps that go backwards in log-time order: a few (``non-monotonic``) or most (``time-reversed``)."""
    if non_mono and n > 2 and non_mono > (n - 1) // 2:
        return [Finding("error", "time-reversed", topic,
                        f"{non_mono} of {n - 1} {source} stamps go backwards in log-time order: the "
                        f"{source} clock runs backwards against the recorder's, so its tables and any "
                        f"identification from them run in reverse (check the clock, or map time = \"log\")")]
    if non_mono:
        return [Finding("warning", "non-monotonic", topic, f"{non_mono} {source} stamps go backwards in log-time order")]
    return []


def _arrival_kind(dt: np.ndarray, period: float, n: int, bursts: int, kind: str, why: str) -> tuple[str, str]:
    """A periodic-looking topic seen from its arrivals ``dt`` [s]: still periodic, bursty or irregular (and why)."""
    ratio = dt / period
    on_grid = float(np.mean(np.abs(ratio - np.maximum(np.rint(ratio), 1)) <= 0.25)) if len(dt) else 1.0
    if bursts < 0.7 * n:
        return "bursty", f"messages arrive in bursts ({n} messages in {bursts} bursts {period:.3g} s apart)"
    if on_grid < 0.7:
        return "irregular", (f"irregular intervals (only {100 * on_grid:.0f} % are multiples of the "
                             f"dominant {period:.3g} s)")
    return kind, why


def _hole_findings(topic: str, dt: np.ndarray, period: float, nominal: float, limits: AuditLimits,
                   stats: dict[str, Any]) -> list[Finding]:
    """Dropouts (a few messages missing) and gaps (silent for long) of a periodic topic; adds their counts to
    ``stats`` (the caller's dictionary being built)."""
    findings: list[Finding] = []
    hole = dt > limits.hole_factor * period
    if not hole.any():
        return findings
    lengths = dt[hole]
    missing = np.maximum(np.rint(lengths / period).astype(int) - 1, 1)
    is_gap = lengths >= limits.gap_s
    stats.update(dropouts=int(missing[~is_gap].sum()), gaps=int(is_gap.sum()), longest_hole_s=float(lengths.max()))
    if (~is_gap).any():
        lost = int(missing[~is_gap].sum())
        frac = lost / (len(dt) + 1 + lost)  # of the messages expected: never above 100 %
        sev = "warning" if frac > limits.dropout_warn_fraction else "info"
        findings.append(Finding(sev, "dropout", topic,
                                f"about {lost} messages missing in "
                                f"{int((~is_gap).sum())} holes ({100 * frac:.1f} %) at nominal "
                                f"{nominal:.3g} Hz; longest {lengths[~is_gap].max():.3f} s"))
    if is_gap.any():
        k = int(np.argmax(np.where(is_gap, lengths, 0)))
        first = np.flatnonzero(hole)[k]
        at = float(np.sum(dt[:first]))
        findings.append(Finding("warning", "gap", topic,
                                f"{int(is_gap.sum())} gap(s) of at least {limits.gap_s:g} s; "
                                f"longest {lengths[k]:.2f} s from t = {at:.2f} s"))
    return findings


def _header_findings(topic: str, stamps: np.ndarray, log_ns: np.ndarray, limits: AuditLimits,
                     stats: dict[str, Any]) -> list[Finding]:
    """Clock jumps of the header stamps and their offset from the log times; adds both to ``stats``."""
    findings: list[Finding] = []
    jumps = np.abs(np.diff(stamps) - np.diff(log_ns)) * 1e-9 > limits.clock_jump_s
    if jumps.any():
        big = float(np.max(np.abs(np.diff(stamps) - np.diff(log_ns)))) * 1e-9
        stats["clock_jumps"] = int(jumps.sum())
        findings.append(Finding("error", "clock-jump", topic,
                                f"{int(jumps.sum())} header-stamp jumps not seen by the log clock "
                                f"(largest {big:.3g} s)"))
    offset = float(median((log_ns - stamps) * 1e-9))
    stats["header_offset_s"] = offset
    if abs(offset) > limits.offset_info_s:
        sev = "warning" if abs(offset) > limits.offset_warn_s else "info"
        findings.append(Finding(sev, "header-offset", topic,
                                f"log time is {offset:+.3f} s after the header stamp (median)"))
    return findings


def audit_topic(topic: str, msgtype: str, log_ns: np.ndarray, header_ns: np.ndarray | None = None,
                columns: Mapping[str, np.ndarray] | None = None,
                limits: AuditLimits = AuditLimits()) -> tuple[TopicStats, list[Finding]]:
    """Audit one topic from its log times, header stamps (if any) and decoded numeric columns."""
    log_ns = np.asarray(log_ns, dtype=np.int64)
    n = len(log_ns)
    findings: list[Finding] = []
    if n == 0:
        findings.append(Finding("warning", "empty-topic", topic, f"{msgtype} topic has no messages"))
        return TopicStats(topic, msgtype, 0, 0.0, 0.0, 0.0), findings
    has_header = header_ns is not None and len(header_ns) == n and bool(np.any(np.asarray(header_ns) != 0))
    stamps = np.asarray(header_ns, dtype=np.int64) if has_header else log_ns
    source = "header" if has_header else "log"

    non_mono = int((np.diff(stamps) < 0).sum())
    findings += _order_findings(topic, source, non_mono, n)
    ordered = np.sort(stamps)
    dt = np.diff(ordered) * 1e-9
    dups = int((dt == 0).sum())
    kind, why = rate_kind(topic, msgtype, ordered)
    if dups and kind == "periodic":  # a multi-frame or bursty topic repeats stamps by design
        findings.append(Finding("warning", "duplicate-stamps", topic, f"{dups} messages repeat the previous "
                                f"{source} stamp"))
    span = (ordered[-1] - ordered[0]) * 1e-9
    period = dominant_interval(dt)
    arrivals = _burst_starts(ordered, period) if period > 0 else ordered
    if kind == "periodic" and len(arrivals) > 2:
        period = dominant_interval(np.diff(arrivals) * 1e-9, by_time=False)
    rate = (n - 1) / span if span > 0 else 0.0
    nominal = 1.0 / period if period > 0 else 0.0
    stats: dict[str, Any] = dict(topic=topic, msgtype=msgtype, count=n, duration_s=float(span), rate_hz=float(rate),
                 nominal_rate_hz=float(nominal), duplicates=dups, non_monotonic=non_mono, time_source=source,
                 rate_kind=kind)
    if kind == "periodic" and period > 0:
        dt = np.diff(arrivals) * 1e-9
        kind, why = _arrival_kind(dt, period, n, len(arrivals), kind, why)
        stats["rate_kind"] = kind
    if kind != "periodic":
        findings.append(Finding("info", "rate-irregular", topic, f"{why}; no dropout figure"))
    elif period > 0:
        findings += _hole_findings(topic, dt, period, nominal, limits, stats)
    if has_header:
        findings += _header_findings(topic, stamps, log_ns, limits, stats)

    if columns:
        bad, names = _nonfinite(columns, n)
        stats["nonfinite_rows"] = bad
        if bad:
            shown = ", ".join(names[:5]) + (" ..." if len(names) > 5 else "")
            findings.append(Finding("warning", "nonfinite", topic, f"{bad} of {n} messages hold NaN/Inf ({shown})"))
    findings.insert(0, Finding("info", "rate", topic, f"{rate:.3f} Hz ({n} messages over {span:.3f} s; "
                                                       f"nominal {nominal:.3g} Hz, {source} time)"))
    return TopicStats(**stats), findings


def audit_counts(channels: Iterable, start_ns: int, end_ns: int) -> tuple[list[TopicStats], list[Finding]]:
    """Cheap audit of unread topics: counts and mean rates over the recording, empty topics."""
    span = max(0, end_ns - start_ns) * 1e-9
    stats, findings = [], []
    for ch in channels:
        rate = (ch.count - 1) / span if ch.count > 1 and span > 0 else 0.0
        stats.append(TopicStats(ch.topic, ch.msgtype, int(ch.count), span if ch.count else 0.0, rate, rate))
        if ch.count == 0:
            findings.append(Finding("warning", "empty-topic", ch.topic, f"{ch.msgtype} topic has no messages"))
    return stats, findings


# -- whole-recording inspection ----------------------------------------------------------------------
#: Types never read by ``inspect`` (their counts come from the index): big sensor payloads.
BULKY_TYPES: frozenset[str] = frozenset({
    "sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/PointCloud", "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/LaserScan", "velodyne_msgs/msg/VelodyneScan",
    "ouster_msgs/msg/PacketMsg", "theora_image_transport/msg/Packet", "audio_common_msgs/msg/AudioData",
})
_DECODE_LIMIT = 200_000  # messages; longer generic topics are audited on log times only


def inspect_recording(paths: str | Path | Sequence[str | Path], limits: AuditLimits = AuditLimits()) -> dict[str, Any]:
    """Summary and audit of every topic of a recording (the ``fieldkit inspect`` JSON).

    Topics of :data:`BULKY_TYPES` are not read (counts and mean rates come
    from the index); other topics are read and, when decodable, their header
    stamps and values audited too.

    Returns:
        ``{"format", "paths", "duration_s", "message_count", "topics": [{"name",
        "type", "count", "rate_hz"}], "findings": [...]}``.
    """
    from fieldkit.errors import RecordingError
    from fieldkit.io.decode.topic import BULK_TYPES, decode_valid
    from fieldkit.io.readers.raw import open_raw

    source = open_raw(paths)
    findings: list[Finding] = list(source.findings)
    stats: dict[str, TopicStats] = {}
    skipped = [c for c in source.channels if c.msgtype in BULKY_TYPES or c.count == 0]
    counted, empty = audit_counts(skipped, source.start_ns, source.end_ns)
    stats.update((st.topic, st) for st in counted)
    findings.extend(empty)
    wanted = [c.topic for c in source.channels if c not in skipped]
    raw = source.read(wanted) if wanted else {}
    for topic, rt in raw.items():
        findings.extend(getattr(rt, "findings", ()))
        cols: Mapping[str, np.ndarray] = {}
        if rt.channel.msgtype in BULK_TYPES or len(rt) <= _DECODE_LIMIT:
            try:
                got = decode_valid(rt)  # damaged messages are skipped, with a corrupt_message finding
                cols, rt = got.columns, got.raw
                findings.extend(got.findings)
            except RecordingError as err:
                findings.append(Finding("warning", "undecodable", topic, f"{err}; audited on log times only"))
        st, fs = audit_topic(topic, rt.channel.msgtype, rt.log_time_ns, cols.get("header.stamp"), cols, limits)
        stats[topic] = st
        findings.extend(fs)
    order = {c.topic: i for i, c in enumerate(source.channels)}
    topics = sorted(stats.values(), key=lambda s: order.get(s.topic, len(order)))
    count, duration = _summary(source, skipped, raw, findings)
    return {"format": source.format, "paths": [str(p) for p in source.paths], "duration_s": duration,
            "message_count": count,
            "topics": [{"name": s.topic, "type": s.msgtype, "count": s.count, "rate_hz": round(s.rate_hz, 6)}
                       for s in topics],
            "findings": [f.to_dict() for f in dict.fromkeys(findings)]}


def _summary(source: Any, skipped: list, raw: Mapping, findings: list[Finding]) -> tuple[int, float]:
    """Message count and duration that agree with the per-topic rows: read topics count what was read.

    The index of a damaged (or forged) file can claim more messages or a longer span than its
    topics hold; the difference becomes an ``index_mismatch`` finding instead of the summary.
    """
    count = sum(int(c.count) for c in skipped) + sum(len(rt) for rt in raw.values())
    times = [np.asarray(rt.log_time_ns, np.int64) for rt in raw.values() if len(rt)]
    lo = [int(t.min()) for t in times] + ([source.start_ns] if any(c.count for c in skipped) else [])
    hi = [int(t.max()) for t in times] + ([source.end_ns] if any(c.count for c in skipped) else [])
    duration = max(0, max(hi) - min(lo)) * 1e-9 if lo else 0.0
    if count != source.message_count:
        findings.append(Finding("warning", "index_mismatch", None,
                                f"the recording's index lists {source.message_count} messages but {count} were "
                                "found; the counts shown are the messages found"))
    if abs(duration - source.duration_s) > 1.0:
        findings.append(Finding("warning", "index_mismatch", None,
                                f"the recording's index spans {source.duration_s:.3f} s but its messages span "
                                f"{duration:.3f} s; the duration shown is the messages'"))
    return count, duration
