"""Decode a topic's serialized messages into columns.

:func:`decode_topic` turns a :class:`~fieldkit.io.raw.RawTopic` into a dict
of numpy columns named by ROS field path with dots (``header.stamp``,
``pose.pose.position.x``, ``pose.covariance`` ...). The column rules are in
:mod:`fieldkit.io.decode_generic`; in short: times are int64 nanoseconds,
strings are numpy str arrays, fixed arrays and equal-length sequences are
``(n, k)`` arrays.

Types in :data:`BULK_TYPES` are decoded in bulk from the raw bytes with numpy
(:mod:`fieldkit.io.decode_bulk`), every other type message by message through
rosbags' deserializer; JSON-encoded MCAP channels are parsed with ``json``.

Missing definitions: :func:`fieldkit.io.raw.open_raw` reports a channel whose
type cannot be resolved as a ``missing_definition`` finding (no error), and
:func:`decode_topic` raises :class:`DecodeError` (a ``RecordingError``) when
asked to decode it — callers turn that into a finding for the topic.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from fieldkit.io.decode_bulk import BulkMismatch, bulk_supported, decode_bulk
from fieldkit.io.decode_generic import flatten_messages, stack_arrays
from fieldkit.io.raw import RawTopic
from fieldkit.io.typestores import DecodeError, candidate_stores

__all__ = ["BULK_TYPES", "decode_topic", "decode_generic", "DecodeError"]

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


def _deserializer(store: Any, encoding: str):
    return store.deserialize_ros1 if encoding == "ros1" else store.deserialize_cdr


def _choose_store(raw: RawTopic) -> Any:
    """The first candidate typestore that deserializes the first and last message."""
    ch = raw.channel
    stores = candidate_stores(ch)
    if not stores:
        why = "no usable definition in the recording" if ch.msgdef.strip() else "no definition in the recording"
        raise DecodeError(f"topic {ch.topic!r}: cannot decode {ch.msgtype} ({why}, and rosbags does not bundle it)")
    if not raw.payloads:
        return stores[0][0]
    probe = [raw.payloads[0], raw.payloads[-1]]
    errors = []
    for store, label in stores:
        des = _deserializer(store, ch.encoding)
        try:
            for p in probe:
                des(p, ch.msgtype)
            return store
        except Exception as err:  # rosbags raises SerdeError, struct.error, ...
            errors.append(f"{label}: {' '.join(str(err).split())}")
    raise DecodeError(f"topic {ch.topic!r}: {ch.msgtype} messages do not match any known definition ("
                      + "; ".join(errors) + ")")


def decode_generic(raw: RawTopic) -> dict[str, np.ndarray]:
    """Decode message by message with rosbags (the reference for the bulk decoders)."""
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
                              f"as {ch.msgtype}: {' '.join(str(err).split())}") from None
    return flatten_messages(store, ch.msgtype, msgs)


def decode_topic(raw: RawTopic) -> dict[str, np.ndarray]:
    """Columns of one topic (see the module docstring for names and dtypes).

    Raises:
        DecodeError: the type has no usable definition, the encoding is not
            cdr/ros1/json, or a payload is damaged.
    """
    ch = raw.channel
    if ch.encoding not in ("cdr", "ros1", "json"):
        raise DecodeError(f"topic {ch.topic!r}: message encoding {ch.encoding!r} is not supported "
                          "(fieldkit decodes cdr, ros1 and json)")
    if ch.encoding == "json":
        return decode_json(raw)
    if not raw.payloads:
        return decode_generic(raw)
    store = _choose_store(raw)
    if bulk_supported(store, ch.msgtype):
        try:
            return decode_bulk(store, ch.msgtype, ch.encoding, raw.payloads)
        except BulkMismatch:
            pass  # rosbags names the damaged message (or decodes what the layout missed)
    return decode_generic(raw)


# -- JSON ---------------------------------------------------------------------

def _flatten_json(obj: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(obj, dict):
        keys = set(obj)
        if keys in ({"sec", "nanosec"}, {"sec", "nsec"}) and all(isinstance(v, int) for v in obj.values()):
            out[prefix] = int(obj["sec"]) * 1_000_000_000 + int(obj.get("nanosec", obj.get("nsec", 0)))
            return
        for k, v in obj.items():
            _flatten_json(v, f"{prefix}.{k}" if prefix else str(k), out)
    else:
        out[prefix] = obj


def _json_column(values: list[Any]) -> np.ndarray:
    present = [v for v in values if v is not None]
    n = len(values)
    if present and all(isinstance(v, bool) for v in present):
        if len(present) == n:
            return np.asarray(values, dtype=bool)
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        if len(present) == n and all(isinstance(v, int) for v in present):
            return np.asarray(values, dtype=np.int64)
        return np.asarray([np.nan if v is None else v for v in values], dtype=np.float64)
    if present and all(isinstance(v, str) for v in present):
        return np.asarray(["" if v is None else v for v in values], dtype=str)
    if present and all(isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
                       for v in present) and len(present) == n:
        return stack_arrays([np.asarray(v, dtype=np.float64) for v in values], "float64")
    out = np.empty(n, dtype=object)
    for i, v in enumerate(values):
        out[i] = tuple(v) if isinstance(v, list) else v
    return out


def decode_json(raw: RawTopic) -> dict[str, np.ndarray]:
    """Columns of a JSON-encoded topic: objects flattened with dotted keys, ``{sec, nanosec}`` as int64 ns."""
    rows: list[dict[str, Any]] = []
    for i, p in enumerate(raw.payloads):
        try:
            obj = json.loads(bytes(p))
        except (ValueError, UnicodeDecodeError) as err:
            raise DecodeError(f"topic {raw.channel.topic!r}: message {i} is not valid JSON: {err}") from None
        flat: dict[str, Any] = {}
        _flatten_json(obj, "", flat) if isinstance(obj, dict) else flat.update({"data": obj})
        rows.append(flat)
    names: dict[str, None] = {}
    for row in rows:
        names.update(dict.fromkeys(row))
    return {name: _json_column([row.get(name) for row in rows]) for name in names}
