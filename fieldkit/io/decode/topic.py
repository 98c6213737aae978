"""Decode a topic's serialized messages into columns.

:func:`decode_topic` turns a :class:`~fieldkit.io.readers.raw.RawTopic` into a dict
of numpy columns named by ROS field path with dots (``header.stamp``,
``pose.pose.position.x``, ``pose.covariance`` ...). The column rules are in
:mod:`fieldkit.io.decode.generic`; in short: times are int64 nanoseconds,
strings are numpy str arrays, fixed arrays and equal-length sequences are
``(n, k)`` arrays.

Types in :data:`BULK_TYPES` are decoded in bulk from the raw bytes with numpy
(:mod:`fieldkit.io.decode.bulk`), every other type message by message through
rosbags' deserializer; JSON-encoded MCAP channels are parsed with ``json`` (:mod:`fieldkit.io.decode.jsontopic`).

Damaged payloads: :func:`decode_valid` keeps every message that decodes and
skips the others, with a ``corrupt_message`` finding (how many, the first one's
log time and why); a damaged message is isolated by bisecting the bulk decoder's
input, so a few bad messages cost about one more pass. :func:`decode_topic` is
the strict form: it raises :class:`DecodeError` naming the first damaged message.

Missing definitions: :func:`fieldkit.io.readers.raw.open_raw` reports a channel whose
type cannot be resolved as a ``missing_definition`` finding (no error), and
decoding it raises :class:`DecodeError` (a ``RecordingError``) — callers turn
that into a finding for the topic.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fieldkit.io.decode.bulk import BulkMismatch, bulk_supported, decode_bulk
from fieldkit.io.decode.emptyseq import empty_sequence
from fieldkit.io.decode.generic import flatten_messages, merge_parts
from fieldkit.io.decode.jsontopic import decode_json, json_columns, json_rows
from fieldkit.io.readers.payloads import Payloads, payload_lengths
from fieldkit.io.readers.source import RawTopic
from fieldkit.io.readers.typestores import DecodeError, candidate_stores
from fieldkit.recording.arrays import distinct
from fieldkit.recording.findings import Finding

__all__ = ["BULK_TYPES", "DecodedTopic", "decode_valid", "decode_topic", "decode_generic", "DecodeError"]

#: Analysis types whose bulk decoding is validated field by field against rosbags in the tests.
#: (The bulk decoder reads any type built from primitives, strings, arrays and nested messages;
#: these are the ones fieldkit relies on.)
BULK_TYPES: frozenset[str] = frozenset({
    "nav_msgs/msg/Odometry",
    "sensor_msgs/msg/Imu",
    "sensor_msgs/msg/NavSatFix",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/TwistWithCovarianceStamped",
    "geometry_msgs/msg/WrenchStamped",
    "geometry_msgs/msg/AccelStamped",
    "geometry_msgs/msg/PointStamped",
    "geometry_msgs/msg/Vector3Stamped",
    "geometry_msgs/msg/QuaternionStamped",
    "std_msgs/msg/Float32MultiArray",
    "std_msgs/msg/Float64MultiArray",
    "std_msgs/msg/Float32",
    "std_msgs/msg/Float64",
    "diagnostic_msgs/msg/DiagnosticArray",
})


_LEAF = 32  # bisection stops at this many messages; rosbags then checks them one by one
_MAX_GROUPS = 64  # damaged topics with at most this many payload lengths are first checked length by length
_PROBES = 5  # messages tried on each candidate definition before a topic is decoded


@dataclass(frozen=True)
class DecodedTopic:
    """The messages of one topic that could be decoded.

    Attributes:
        raw: The input topic restricted to those messages (``raw.log_time_ns``
            is aligned with the columns).
        columns: The columns (see the module docstring).
        skipped: Indices, into the input topic, of the messages that could not be
            decoded (damaged payloads).
        findings: A ``corrupt_message`` finding when messages were skipped.
        first_error: Why the first skipped message could not be decoded.
    """

    raw: RawTopic
    columns: dict[str, np.ndarray]
    skipped: np.ndarray
    findings: tuple[Finding, ...] = ()
    first_error: str = ""


def _deserializer(store: Any, encoding: str) -> Callable[[bytes | memoryview, str], Any]:
    # a message is an instance of a class rosbags generates for its type: dynamic, hence Any
    return store.deserialize_ros1 if encoding == "ros1" else store.deserialize_cdr


def _why(err: Exception) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def _choose_store(raw: RawTopic) -> Any:
    """The candidate typestore that deserializes most of a few probe messages (first, last, a few between).

    The first candidate that deserializes every probe wins at once; a damaged
    probe message therefore does not rule out the right definition.
    """
    ch = raw.channel
    stores = candidate_stores(ch)
    if not stores:
        why = "no usable definition in the recording" if ch.msgdef.strip() else "no definition in the recording"
        raise DecodeError(f"topic {ch.topic!r}: cannot decode {ch.msgtype} ({why}, and rosbags does not bundle it)")
    unsafe = [(store, label, path) for store, label in stores
              if ch.encoding == "ros1" and (path := empty_sequence(store, ch.msgtype))]
    if len(unsafe) == len(stores):
        raise DecodeError(f"topic {ch.topic!r}: {ch.msgtype} has a sequence of empty messages ({unsafe[0][2]}): its "
                          "length cannot be checked against the message size, so it is not decoded")
    stores = tuple((store, label) for store, label in stores if not any(store is u[0] for u in unsafe))
    n = len(raw.payloads)
    if not n:
        return stores[0][0]
    probe = sorted({0, n - 1, *np.linspace(0, n - 1, _PROBES).astype(int).tolist()})
    errors = [f"{label}: a sequence of empty messages ({path}) whose length cannot be checked; not decoded"
              for _store, label, path in unsafe]
    best, best_ok = None, 0
    for store, label in stores:
        des = _deserializer(store, ch.encoding)
        ok, first = 0, ""
        for i in probe:
            try:
                des(raw.payloads[i], ch.msgtype)
                ok += 1
            except Exception as err:  # rosbags raises SerdeError, struct.error, ...
                first = first or _why(err)
        if ok == len(probe):
            return store
        if ok > best_ok:
            best, best_ok = store, ok
        errors.append(f"{label}: {first}")
    if best is not None:
        return best
    raise DecodeError(f"topic {ch.topic!r}: {ch.msgtype} messages do not match any known definition ("
                      + "; ".join(errors) + ")")


def _subset(payloads: Sequence, idx: np.ndarray) -> Sequence:
    return payloads.take(idx) if isinstance(payloads, Payloads) else [payloads[i] for i in idx.tolist()]


def _generic_rows(store: Any, raw: RawTopic, idx: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray],
                                                                        np.ndarray, str]:
    """rosbags over messages ``idx``: (kept indices, their columns, skipped indices, first error)."""
    ch = raw.channel
    des = _deserializer(store, ch.encoding)
    msgs, kept, bad, first = [], [], [], ""
    for i in idx.tolist():
        try:
            msgs.append(des(raw.payloads[i], ch.msgtype))
            kept.append(i)
        except Exception as err:
            bad.append(i)
            first = first or _why(err)
    return (np.asarray(kept, np.int64), flatten_messages(store, ch.msgtype, msgs), np.asarray(bad, np.int64), first)


def _bulk_rows(store: Any, raw: RawTopic) -> tuple[list[tuple[np.ndarray, dict]], np.ndarray, str]:
    """Bulk decoding that isolates damaged messages by bisection: (parts, skipped indices, first error).

    A damaged message makes the bulk decoder reject the whole set it is in, so
    sets are tried per payload length first (a message cut short has a length of
    its own), and rejected sets are halved until they are small; rosbags then
    decodes those messages one by one and names the damage. Costs about two bulk
    passes for a few damaged messages.
    """
    ch = raw.channel
    n = len(raw.payloads)
    try:
        return [(np.arange(n), decode_bulk(store, ch.msgtype, ch.encoding, raw.payloads))], np.zeros(0, np.int64), ""
    except BulkMismatch:
        pass
    head = np.arange(min(n, 16))
    try:
        decode_bulk(store, ch.msgtype, ch.encoding, _subset(raw.payloads, head))
    except BulkMismatch:
        kept, _cols, bad, _ = _generic_rows(store, raw, head)
        if not len(bad):  # rosbags reads what the bulk layout rejects: not damage, a layout bulk does not cover
            kept, cols, bad, first = _generic_rows(store, raw, np.arange(n))
            return [(kept, cols)], bad, first
    parts: list[tuple[np.ndarray, dict]] = []
    skipped: list[np.ndarray] = []
    first = ""
    first_at = n
    lengths = payload_lengths(raw.payloads)
    sizes = distinct(lengths)
    if 1 < len(sizes) <= _MAX_GROUPS:  # a payload cut short has a length of its own: try length groups first
        stack = [np.flatnonzero(lengths == size) for size in sizes[::-1]]
    else:
        stack = [np.arange(n)]
    while stack:
        idx = stack.pop()
        if len(idx) <= _LEAF:
            kept, cols, bad, why = _generic_rows(store, raw, idx)
            if len(kept):
                parts.append((kept, cols))
            if len(bad):
                skipped.append(bad)
                if bad[0] < first_at:  # the reason given is the earliest damaged message's
                    first_at, first = int(bad[0]), why
            continue
        try:
            parts.append((idx, decode_bulk(store, ch.msgtype, ch.encoding, _subset(raw.payloads, idx))))
        except BulkMismatch:
            half = len(idx) // 2
            stack.extend([idx[half:], idx[:half]])
    bad = np.sort(np.concatenate(skipped)) if skipped else np.zeros(0, np.int64)
    return parts, bad, first


def _assemble(raw: RawTopic, parts: list[tuple[np.ndarray, dict]], skipped: np.ndarray, first: str) -> DecodedTopic:
    n = len(raw.payloads)
    ch = raw.channel
    if not len(skipped):
        cols = parts[0][1] if len(parts) == 1 else merge_parts(parts, n)
        return DecodedTopic(raw, cols, skipped)
    keep = np.ones(n, bool)
    keep[skipped] = False
    kept = np.flatnonzero(keep)
    if not len(kept):
        raise DecodeError(f"topic {ch.topic!r}: none of its {n} messages can be decoded as {ch.msgtype} "
                          f"(message 0: {first})")
    parts = [(np.searchsorted(kept, idx), cols) for idx, cols in parts if len(idx)]
    cols = parts[0][1] if len(parts) == 1 else merge_parts(parts, len(kept))
    sub = RawTopic(ch, raw.log_time_ns[kept], _subset(raw.payloads, kept), raw.findings)
    i = int(skipped[0])
    k = len(skipped)
    finding = Finding("error" if 2 * k > n else "warning", "corrupt_message", ch.topic,
                      f"{k} of {n} messages cannot be decoded as {ch.msgtype} and were skipped (first: message {i} "
                      f"at log time {int(raw.log_time_ns[i])} ns: {first}); the other {n - k} are kept")
    return DecodedTopic(sub, cols, skipped, (finding,), first)


def _own_bulk(raw: RawTopic, views: bool = False) -> DecodedTopic | None:
    """The clean fast path: the recording's own complete definition, every message bulk-decoded at once.

    Skips probing candidate definitions with rosbags (which generates and
    compiles a deserializer per type: most of a first import's decoding cost).
    Any mismatch returns ``None`` and the topic takes the careful path (probes,
    the bundled definitions, damaged-message isolation).
    """
    ch = raw.channel
    stores = candidate_stores(ch)
    if not stores or stores[0][1] != "recording" or not bulk_supported(stores[0][0], ch.msgtype):
        return None
    try:
        cols = decode_bulk(stores[0][0], ch.msgtype, ch.encoding, raw.payloads, views=views)
    except BulkMismatch:
        return None
    return DecodedTopic(raw, cols, np.zeros(0, np.int64))


def decode_valid(raw: RawTopic, views: bool = False) -> DecodedTopic:
    """Decode every message of ``raw`` that can be decoded; skip and count the damaged ones.

    With ``views``, the numeric columns of a topic bulk-decoded with its own definition may be read-only
    views of its payloads' bytes (see :func:`~fieldkit.io.decode.bulk.decode_bulk`): for a caller that
    reads a few of the columns and writes none (``fieldkit import``).

    Raises:
        DecodeError: the type has no usable definition, the encoding is not
            cdr/ros1/json, or not a single message can be decoded.
    """
    ch = raw.channel
    if ch.encoding not in ("cdr", "ros1", "json"):
        raise DecodeError(f"topic {ch.topic!r}: message encoding {ch.encoding!r} is not supported "
                          "(fieldkit decodes cdr, ros1 and json)")
    n = len(raw.payloads)
    if ch.encoding == "json":
        rows, bad, first = json_rows(raw)
        kept = np.setdiff1d(np.arange(n), bad)
        return _assemble(raw, [(kept, json_columns(rows))], bad, first)
    if not n:
        return DecodedTopic(raw, decode_generic(raw), np.zeros(0, np.int64))
    fast = _own_bulk(raw, views)
    if fast is not None:
        return fast
    store = _choose_store(raw)
    if bulk_supported(store, ch.msgtype):
        parts, bad, first = _bulk_rows(store, raw)
    else:
        kept, cols, bad, first = _generic_rows(store, raw, np.arange(n))
        parts = [(kept, cols)]
    return _assemble(raw, parts, bad, first)


def decode_generic(raw: RawTopic) -> dict[str, np.ndarray]:
    """Decode message by message with rosbags (the reference for the bulk decoders); strict."""
    ch = raw.channel
    if ch.encoding == "json":
        return decode_json(raw)
    store = _choose_store(raw)
    des = _deserializer(store, ch.encoding)
    msgs = []
    for i, p in enumerate(raw.payloads):
        try:
            msgs.append(des(p, ch.msgtype))
        except Exception as err:
            raise DecodeError(f"topic {ch.topic!r}: message {i} of {len(raw.payloads)} cannot be decoded "
                              f"as {ch.msgtype}: {_why(err)}") from None
    return flatten_messages(store, ch.msgtype, msgs)


def decode_topic(raw: RawTopic) -> dict[str, np.ndarray]:
    """Columns of every message of one topic (see the module docstring for names and dtypes); strict.

    Use :func:`decode_valid` to keep the valid messages of a topic with damaged ones.

    Raises:
        DecodeError: the type has no usable definition, the encoding is not
            cdr/ros1/json, or a payload is damaged (the first one is named).
    """
    got = decode_valid(raw)
    if len(got.skipped):
        i = int(got.skipped[0])
        raise DecodeError(f"topic {raw.channel.topic!r}: message {i} of {len(raw.payloads)} cannot be decoded as "
                          f"{raw.channel.msgtype}: {got.first_error}")
    return got.columns
