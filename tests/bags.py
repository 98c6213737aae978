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


# -- plausibility traps (issue 11): one boat, written the ways other labs' nodes get it wrong -------------
FORMATS = ("ros1", "rosbag2-mcap", "rosbag2-sqlite3", "mcap")
GEO_ORIGIN = (48.1994, -3.0157)  # lat, lon [deg]


def boat_truth(n: int = 300, rate: float = 10.0, u: float = 1.0, psi0: float = 0.3, omega: float = 0.05):
    """A boat turning slowly at constant surge, internal frame: (t_s, x, y, psi, u, r)."""
    t = np.arange(n) / rate
    psi = psi0 + omega * t
    x = u / omega * (np.sin(psi) - np.sin(psi0))
    y = u / omega * (np.cos(psi0) - np.cos(psi))
    return t, x, y, psi, np.full(n, u), np.full(n, omega)


def _header(store: Any, t_ns: int, frame: str) -> Any:
    T = store.types
    stamp = T["builtin_interfaces/msg/Time"](t_ns // 10**9, t_ns % 10**9)
    ros1 = "seq" in dict(store.fielddefs["std_msgs/msg/Header"][1])
    return T["std_msgs/msg/Header"](0, stamp, frame) if ros1 else T["std_msgs/msg/Header"](stamp, frame)


def enu_odometry(store: Any, t_ns: int, x_enu: float, y_enu: float, yaw_enu: float, u: float, v_flu: float,
                 r_flu: float, frame: str = "map") -> Any:
    """A nav_msgs/Odometry as a ROS node writes it (position ENU, twist FLU)."""
    T = store.types
    vec = T["geometry_msgs/msg/Vector3"]
    pose = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](float(x_enu), float(y_enu), 0.0),
                                       T["geometry_msgs/msg/Quaternion"](0.0, 0.0, float(np.sin(yaw_enu / 2)),
                                                                         float(np.cos(yaw_enu / 2))))
    twist = T["geometry_msgs/msg/Twist"](vec(float(u), float(v_flu), 0.0), vec(0.0, 0.0, float(r_flu)))
    return T["nav_msgs/msg/Odometry"](_header(store, t_ns, frame), "base_link",
                                      T["geometry_msgs/msg/PoseWithCovariance"](pose, np.zeros(36)),
                                      T["geometry_msgs/msg/TwistWithCovariance"](twist, np.zeros(36)))


def odom_of_truth(store: Any, topic: str, t0: int, truth, *, geodetic: bool = False, zero_twist: bool = False,
                  yaw_offset: float = 0.0, frame: str = "map") -> Stream:
    """The truth as an Odometry topic: metric ENU, or lon/lat degrees in position (``geodetic``)."""
    t, x, y, psi, u, r = truth
    if geodetic:
        from fieldkit.io.geodesy import local_to_geodetic

        lat, lon = local_to_geodetic(x, y, *GEO_ORIGIN)
        px, py = lon, lat
    else:
        px, py = y, x
    yaw = np.pi / 2 - psi + yaw_offset
    k = 0.0 if zero_twist else 1.0
    msgs = [(t0 + int(round(ti * 1e9)), enu_odometry(store, t0 + int(round(ti * 1e9)), px[i], py[i], yaw[i],
                                                     k * u[i], 0.0, -k * r[i], frame)) for i, ti in enumerate(t)]
    return topic, "nav_msgs/msg/Odometry", msgs


def tf_bursts(store: Any, t0: int, n: int = 100, per_burst: int = 3, period_ns: int = 10**8) -> Stream:
    """A /tf topic: bursts of ``per_burst`` TFMessages 50 µs apart, each with 2 transforms, every period."""
    T = store.types
    msgs = []
    for i in range(n):
        for j in range(per_burst):
            t = t0 + i * period_ns + j * 50_000
            tfs = [T["geometry_msgs/msg/TransformStamped"](
                _header(store, t, "map"), f"link{j}_{k}",
                T["geometry_msgs/msg/Transform"](T["geometry_msgs/msg/Vector3"](1.0, 0.0, 0.0),
                                                 T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)))
                for k in range(2)]
            msgs.append((t, T["tf2_msgs/msg/TFMessage"](tfs)))
    return "/tf", "tf2_msgs/msg/TFMessage", msgs


def rosout_events(store: Any, t0: int, offsets_s: Sequence[float]) -> Stream:
    """A /rosout log topic with one line at each offset (irregular, as log output is)."""
    T = store.types
    ros1 = "rosgraph_msgs/msg/Log" in store.types
    out = []
    for i, off in enumerate(offsets_s):
        t = t0 + int(off * 1e9)
        if ros1:
            msg = T["rosgraph_msgs/msg/Log"](_header(store, t, ""), 2, "/node", f"line {i}", "f.py", "fn", 1, [])
        else:
            stamp = T["builtin_interfaces/msg/Time"](t // 10**9, t % 10**9)
            msg = T["rcl_interfaces/msg/Log"](stamp, 20, "node", f"line {i}", "f.py", "fn", 1)
        out.append((t, msg))
    return "/rosout", "rosgraph_msgs/msg/Log" if ros1 else "rcl_interfaces/msg/Log", out


def write_any(path: Path, fmt: str, make_streams) -> Path:
    """Write ``make_streams(store)`` as ``fmt`` (one of :data:`FORMATS`); returns the recording's path."""
    if fmt == "ros1":  # Noetic's store has no tf2_msgs: register it, as a recording's definitions would
        from bagkit import store as fresh_store
        from bagkit import write_bag

        store = fresh_store(True, {"tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms"})
        return write_bag(path.with_suffix(".bag"), store, make_streams(store), True)
    store = default_store("cdr")
    streams = make_streams(store)
    if fmt == "mcap":
        return write_mcap(path.with_suffix(".mcap"), streams)
    return write_rosbag2(path, streams, storage=fmt.split("-")[1])
