"""Test helpers: write small real bags with rosbags (ROS1 or rosbag2) from message objects."""

from __future__ import annotations

from pathlib import Path

import numpy as np

RCOUT_MSG = "std_msgs/Header header\nuint16[] channels\n"


def store(ros1: bool, custom: dict[str, str] | None = None):
    """A fresh rosbags typestore (Noetic or Jazzy), with custom ``{msgtype: msgdef}`` types registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_JAZZY)
    for name, text in (custom or {}).items():
        ts.register(get_types_from_msg(text, name))
    return ts


def write_bag(path: Path, ts, topics, ros1: bool, storage: str = "mcap") -> Path:
    """``topics``: list of (topic, msgtype, [(log_ns, msg)]); returns the path written."""
    if ros1:
        from rosbags.rosbag1 import Writer

        with Writer(path) as w:
            for topic, mtype, msgs in topics:
                conn = w.add_connection(topic, mtype, typestore=ts)
                for t, m in msgs:
                    w.write(conn, t, ts.serialize_ros1(m, mtype))
        return path
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        for topic, mtype, msgs in topics:
            conn = w.add_connection(topic, mtype, typestore=ts)
            for t, m in msgs:
                w.write(conn, t, ts.serialize_cdr(m, mtype))
    return path


class Msgs:
    """Message constructors for one typestore."""

    def __init__(self, ts, ros1: bool) -> None:
        self.ts, self.T, self.ros1 = ts, ts.types, ros1

    def header(self, t_ns: int, frame: str = "map", seq: int = 0):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(self, x=0.0, y=0.0, z=0.0):
        return self.T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    def quat(self, yaw: float):
        return self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))

    def pose(self, x, y, yaw):
        return self.T["geometry_msgs/msg/Pose"](position=self.T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                                                orientation=self.quat(yaw))

    def twist(self, u, v, r):
        return self.T["geometry_msgs/msg/Twist"](linear=self.vec(u, v), angular=self.vec(0, 0, r))

    def odometry(self, t_ns, x, y, yaw, u, v, r, seq=0):
        T = self.T
        return T["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, "map", seq), child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(x, y, yaw), covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=self.twist(u, v, r), covariance=np.zeros(36)))

    def pose_stamped(self, t_ns, x, y, yaw):
        return self.T["geometry_msgs/msg/PoseStamped"](header=self.header(t_ns), pose=self.pose(x, y, yaw))

    def twist_stamped(self, t_ns, u, v, r, frame="base_link"):
        return self.T["geometry_msgs/msg/TwistStamped"](header=self.header(t_ns, frame), twist=self.twist(u, v, r))

    def float64_array(self, values):
        T = self.T
        layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
        return T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.asarray(values, np.float64))

    def rcout(self, t_ns, channels):
        return self.T["mavros_msgs/msg/RCOut"](header=self.header(t_ns, ""), channels=np.asarray(channels, np.uint16))

    def navsatfix(self, t_ns, lat, lon, status=0):
        T = self.T
        return T["sensor_msgs/msg/NavSatFix"](
            header=self.header(t_ns, "gps"), status=T["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
            latitude=float(lat), longitude=float(lon), altitude=0.0, position_covariance=np.zeros(9),
            position_covariance_type=0)

    def imu(self, t_ns, yaw, wz=0.0, ax=0.0, ay=0.0):
        T = self.T
        return T["sensor_msgs/msg/Imu"](header=self.header(t_ns, "base_link"), orientation=self.quat(yaw),
                                        orientation_covariance=np.zeros(9), angular_velocity=self.vec(0, 0, wz),
                                        angular_velocity_covariance=np.zeros(9),
                                        linear_acceleration=self.vec(ax, ay, 9.81),
                                        linear_acceleration_covariance=np.zeros(9))
