"""The recording layout fieldkit writes and expects by default (DESIGN §8).

ROS conventions on disk (REP-103/105): poses in ``map`` (ENU), twists,
forces and IMU data in ``base_link`` (FLU). The writers convert from the
internal frame, the importer converts back.

========================  ===============================  ===========================================
topic                     type                             content
========================  ===============================  ===========================================
``/vessel/odom``          nav_msgs/msg/Odometry            pose in map ENU, twist in base_link FLU
``/vessel/thrusters``     std_msgs/msg/Float32MultiArray   [f1, f2, f3, f4] in N as commanded
``/vessel/reference``     nav_msgs/msg/Odometry            reference state, same frames as odometry
``/imu/data``             sensor_msgs/msg/Imu              base_link FLU, gravity included (+z up)
``/sim/disturbance``      geometry_msgs/msg/WrenchStamped  ground-truth τ_env in base_link FLU
``/sim/current``          geometry_msgs/msg/TwistStamped   ground-truth current velocity in map ENU
``/controller/info``      diagnostic_msgs/msg/DiagnosticArray  controller name, solve time, status
========================  ===============================  ===========================================
"""

from __future__ import annotations

from fieldkit.constants import GRAVITY  # a resting IMU reads +GRAVITY on its z axis (REP-145)

__all__ = [
    "FORMATS",
    "TOPICS",
    "ODOM_TOPIC",
    "THRUST_TOPIC",
    "REFERENCE_TOPIC",
    "IMU_TOPIC",
    "DISTURBANCE_TOPIC",
    "CURRENT_TOPIC",
    "CONTROLLER_TOPIC",
    "MAP_FRAME",
    "BASE_FRAME",
    "DEFAULT_T0_NS",
    "GRAVITY",
]

#: The recording formats fieldkit writes (:func:`fieldkit.io.write_recording`) and reads
#: (:func:`fieldkit.io.readers.open_raw`), in the writers' order; the first is the default.
FORMATS: tuple[str, ...] = ("rosbag2-mcap", "rosbag2-sqlite3", "ros1", "mcap")

ODOM_TOPIC = "/vessel/odom"
THRUST_TOPIC = "/vessel/thrusters"
REFERENCE_TOPIC = "/vessel/reference"
IMU_TOPIC = "/imu/data"
DISTURBANCE_TOPIC = "/sim/disturbance"
CURRENT_TOPIC = "/sim/current"
CONTROLLER_TOPIC = "/controller/info"

#: topic -> ROS 2 style message type, in the order the writers register them.
TOPICS: dict[str, str] = {
    ODOM_TOPIC: "nav_msgs/msg/Odometry",
    THRUST_TOPIC: "std_msgs/msg/Float32MultiArray",
    REFERENCE_TOPIC: "nav_msgs/msg/Odometry",
    IMU_TOPIC: "sensor_msgs/msg/Imu",
    DISTURBANCE_TOPIC: "geometry_msgs/msg/WrenchStamped",
    CURRENT_TOPIC: "geometry_msgs/msg/TwistStamped",
    CONTROLLER_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
}

MAP_FRAME = "map"
BASE_FRAME = "base_link"

#: Start time used when a recording has no absolute time (meta["t0_ns"] == 0):
#: 2026-06-15T08:00:00Z, a morning on the river.
DEFAULT_T0_NS = 1_781_510_400 * 1_000_000_000

