"""Write small real recordings in tests: ROS1 bags and rosbag2 directories (rosbags), bare MCAP (mcap).

``Stream`` = (topic, msgtype, [(log_time_ns, message), ...]) with rosbags message objects of the
matching typestore (ROS1 Noetic for ROS1 payloads, ROS 2 Humble for CDR).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fieldkit.io.readers.typestores import default_store

Stream = tuple[str, str, list[tuple[int, Any]]]


def odometry(store: Any, t_ns: int, x: float, frame: str = "map", child: str = "base_link") -> Any:
    """A nav_msgs/Odometry with position x, stamp t_ns and recognisable values elsewhere."""
    T = store.types
    stamp = T["builtin_interfaces/msg/Time"](t_ns // 10**9, t_ns % 10**9)
    header = (T["std_msgs/msg/Header"](0, stamp, frame) if "seq" in dict(store.fielddefs["std_msgs/msg/Header"][1])
              else T["std_msgs/msg/Header"](stamp, frame))
    vec = T["geometry_msgs/msg/Vector3"]
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](x, 2 * x, -x),
                                    T["geometry_msgs/msg/Quaternion"](0.0, 0.0, np.sin(x), np.cos(x))),
        np.arange(36, dtype=np.float64) + x)
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        T["geometry_msgs/msg/Twist"](vec(x + 1, x + 2, x + 3), vec(0.1, 0.2, x / 10)), np.full(36, x))
    return T["nav_msgs/msg/Odometry"](header, child, pose, twist)


def float32_array(store: Any, values: Sequence[float]) -> Any:
    T = store.types
    return T["std_msgs/msg/Float32MultiArray"](T["std_msgs/msg/MultiArrayLayout"]([], 0),
                                               np.asarray(values, dtype=np.float32))


def odom_stream(store: Any, topic: str = "/vessel/odom", n: int = 50, t0: int = 10**18, dt: int = 10**8,
                frames: Sequence[str] = ("map",)) -> Stream:
    return (topic, "nav_msgs/msg/Odometry",
            [(t0 + i * dt, odometry(store, t0 + i * dt + 7, 0.5 * i, frames[i % len(frames)])) for i in range(n)])


def write_ros1(path: Path, streams: Sequence[Stream], compression: str | None = None,
               chunk_threshold: int | None = None) -> Path:
    from rosbags.rosbag1 import Writer

    store = default_store("ros1")
    writer = Writer(path)
    if compression:
        writer.set_compression(getattr(Writer.CompressionFormat, compression.upper()))
    if chunk_threshold:
        writer.chunk_threshold = chunk_threshold
    with writer:
        conns = {topic: writer.add_connection(topic, msgtype, typestore=store) for topic, msgtype, _ in streams}
        for t, topic, msgtype, msg in _merged(streams):
            writer.write(conns[topic], t, store.serialize_ros1(msg, msgtype))
    return path


def write_rosbag2(path: Path, streams: Sequence[Stream], storage: str = "mcap") -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = default_store("cdr")
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {topic: writer.add_connection(topic, msgtype, typestore=store) for topic, msgtype, _ in streams}
        for t, topic, msgtype, msg in _merged(streams):
            writer.write(conns[topic], t, store.serialize_cdr(msg, msgtype))
    return path


def write_mcap(path: Path, streams: Sequence[Stream], profile: str = "ros2", compression: str = "zstd",
               chunk_size: int = 4096, summary: bool = True, chunked: bool = True) -> Path:
    """Bare MCAP with the mcap library. profile "ros2" (cdr), "ros1" (ros1) or "json" (messages are dicts)."""
    from mcap.writer import CompressionType, IndexType, Writer

    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}[compression]
    with path.open("wb") as fh:
        writer = Writer(fh, chunk_size=chunk_size, compression=comp, use_chunking=chunked,
                        index_types=IndexType.ALL if summary else IndexType.NONE,
                        use_summary_offsets=summary, use_statistics=summary, repeat_channels=summary,
                        repeat_schemas=summary)
        writer.start(profile=profile if profile != "json" else "", library="fieldkit-tests")
        chans = {}
        for topic, msgtype, _ in streams:
            if profile == "json":
                sid = writer.register_schema(msgtype, "jsonschema", b'{"type": "object"}')
                chans[topic] = writer.register_channel(topic, "json", sid)
            else:
                store = default_store("ros1" if profile == "ros1" else "cdr")
                text = store.generate_msgdef(msgtype, ros_version=1 if profile == "ros1" else 2)[0]
                name = msgtype if profile == "ros2" else msgtype.replace("/msg/", "/")
                sid = writer.register_schema(name, "ros1msg" if profile == "ros1" else "ros2msg", text.encode())
                chans[topic] = writer.register_channel(topic, "ros1" if profile == "ros1" else "cdr", sid)
        for t, topic, msgtype, msg in _merged(streams):
            if profile == "json":
                data = json.dumps(msg).encode()
            elif profile == "ros1":
                data = bytes(default_store("ros1").serialize_ros1(msg, msgtype))
            else:
                data = bytes(default_store("cdr").serialize_cdr(msg, msgtype))
            writer.add_message(chans[topic], log_time=t, data=data, publish_time=t)
        if summary:
            writer.finish()
        else:
            _finish_without_summary(writer)
    return path


def _finish_without_summary(writer: Any) -> None:
    """Close the last chunk and write DataEnd + an empty footer (a streaming writer without summary)."""
    writer.finish()


def _merged(streams: Sequence[Stream]) -> list[tuple[int, str, str, Any]]:
    rows = [(t, topic, msgtype, msg) for topic, msgtype, msgs in streams for t, msg in msgs]
    rows.sort(key=lambda r: r[0])
    return rows
