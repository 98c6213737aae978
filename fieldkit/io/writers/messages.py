"""Turn a :class:`Recording` into serialized ROS messages (DESIGN §8 layout).

One builder serves every format: it creates rosbags message objects from
the recording's tables (converted from the internal frame to ENU/FLU) and
serializes them as CDR (ROS 2) or ROS 1 bytes. The back ends in
:mod:`fieldkit.io.writers.bags` only store the bytes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fieldkit.errors import RecordingError
from fieldkit.io import layout
from fieldkit.io.writers.noise import OdomNoise, noisy_states, pose_variance
from fieldkit.model.frames import internal_to_enu, quaternion_from_yaw
from fieldkit.recording.recording import STATE_COLUMNS, THRUST_COLUMNS, Recording

__all__ = ["TopicData", "build_topics", "stamps_ns"]

_OK_STATUS = {"ok", "success", "solved", "optimal", "held", ""}
_ERROR_STATUS = {"failed", "error", "infeasible", "nan"}


@dataclass(frozen=True)
class TopicData:
    """Serialized messages of one topic: stamps (ns, header = log time) and payloads."""

    topic: str
    msgtype: str
    stamps_ns: tuple[int, ...]
    payloads: tuple[bytes, ...]


def stamps_ns(t_s: np.ndarray, t0_ns: int) -> np.ndarray:
    """Absolute integer-nanosecond stamps of relative times ``t_s`` (rounded to the ns)."""
    return int(t0_ns) + np.rint(np.asarray(t_s, float) * 1e9).astype(np.int64)


class _Builder:
    """Creates message objects of one typestore (ROS 1 or ROS 2 flavour)."""

    def __init__(self, typestore: Any, ros1: bool) -> None:
        self.ts = typestore
        self.ros1 = ros1
        self.T = typestore.types
        self._serialize = typestore.serialize_ros1 if ros1 else typestore.serialize_cdr

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        return bytes(self._serialize(msg, msgtype))

    def header(self, t_ns: int, frame: str, seq: int) -> Any:
        stamp = self.T["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        if self.ros1:
            return self.T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vector3(self, x: float, y: float, z: float) -> Any:
        return self.T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def quaternion(self, yaw: float) -> Any:
        qx, qy, qz, qw = (float(q) for q in quaternion_from_yaw(yaw))
        return self.T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)

    def odometry(self, header: Any, enu: tuple[float, ...], pose_cov: np.ndarray, twist_cov: np.ndarray) -> Any:
        T = self.T
        x, y, yaw, u, v, r = enu
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                           orientation=self.quaternion(yaw))
        twist = T["geometry_msgs/msg/Twist"](linear=self.vector3(u, v, 0.0), angular=self.vector3(0.0, 0.0, r))
        return T["nav_msgs/msg/Odometry"](
            header=header, child_frame_id=layout.BASE_FRAME,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=pose_cov),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=twist_cov))


def _diag6(values: tuple[float, ...]) -> np.ndarray:
    return np.diag(np.asarray(values, dtype=np.float64)).ravel()


def _odometry_topic(b: _Builder, topic: str, table: pd.DataFrame, t0_ns: int,
                    noise: OdomNoise | None) -> TopicData:
    t = table.index.to_numpy(dtype=float)
    enu = np.column_stack(internal_to_enu(*(table[c].to_numpy(dtype=float) for c in STATE_COLUMNS)))
    stamps = stamps_ns(t, t0_ns)
    if noise is not None:
        var_p, var_h = pose_variance(t, noise)
        var_v, var_r = noise.velocity_std_mps ** 2, noise.yaw_rate_std_rads ** 2
    else:
        var_p = var_h = np.zeros(len(t))
        var_v = var_r = 0.0
    twist_cov = _diag6((var_v, var_v, 0.0, 0.0, 0.0, var_r))
    mtype = layout.TOPICS[layout.ODOM_TOPIC]
    payloads = []
    for k, (t_ns, row) in enumerate(zip(stamps.tolist(), enu.tolist())):
        pose_cov = _diag6((var_p[k], var_p[k], 0.0, 0.0, 0.0, var_h[k]))
        msg = b.odometry(b.header(t_ns, layout.MAP_FRAME, k), tuple(row), pose_cov, twist_cov)
        payloads.append(b.serialize(msg, mtype))
    return TopicData(topic, mtype, tuple(stamps.tolist()), tuple(payloads))


def _require(table: pd.DataFrame, columns: tuple[str, ...], role: str) -> None:
    missing = [c for c in columns if c not in table]
    if missing:
        raise RecordingError(f"{role} table lacks column(s) {', '.join(missing)}")


def _thrust_topic(b: _Builder, table: pd.DataFrame, t0_ns: int) -> TopicData:
    _require(table, THRUST_COLUMNS, "thrust")
    T = b.T
    mtype = layout.TOPICS[layout.THRUST_TOPIC]
    stamps = stamps_ns(table.index.to_numpy(dtype=float), t0_ns)
    values = table[list(THRUST_COLUMNS)].to_numpy(dtype=np.float32)
    layout_msg = T["std_msgs/msg/MultiArrayLayout"](
        dim=[T["std_msgs/msg/MultiArrayDimension"](label="thrusters f1 f2 f3 f4 [N]", size=4, stride=4)],
        data_offset=0)
    payloads = tuple(b.serialize(T[mtype](layout=layout_msg, data=row.copy()), mtype) for row in values)
    return TopicData(layout.THRUST_TOPIC, mtype, tuple(stamps.tolist()), payloads)


def _imu_topic(b: _Builder, imu: pd.DataFrame, state: pd.DataFrame, t0_ns: int) -> TopicData:
    T = b.T
    mtype = layout.TOPICS[layout.IMU_TOPIC]
    t = imu.index.to_numpy(dtype=float)
    stamps = stamps_ns(t, t0_ns)
    # orientation: the true heading interpolated onto the IMU clock (a fused AHRS output)
    psi = np.interp(t, state.index.to_numpy(dtype=float), np.unwrap(state["psi"].to_numpy(dtype=float)))
    yaw_enu = np.pi / 2 - psi
    wz = imu["wz"].to_numpy(dtype=float) if "wz" in imu else np.zeros(len(t))
    ax = imu["ax"].to_numpy(dtype=float) if "ax" in imu else np.zeros(len(t))
    ay = imu["ay"].to_numpy(dtype=float) if "ay" in imu else np.zeros(len(t))
    zero9 = np.zeros(9)
    payloads = []
    for k, t_ns in enumerate(stamps.tolist()):
        msg = T[mtype](header=b.header(t_ns, layout.BASE_FRAME, k), orientation=b.quaternion(float(yaw_enu[k])),
                       orientation_covariance=zero9,
                       angular_velocity=b.vector3(0.0, 0.0, -float(wz[k])), angular_velocity_covariance=zero9,
                       linear_acceleration=b.vector3(float(ax[k]), -float(ay[k]), layout.GRAVITY),
                       linear_acceleration_covariance=zero9)
        payloads.append(b.serialize(msg, mtype))
    return TopicData(layout.IMU_TOPIC, mtype, tuple(stamps.tolist()), tuple(payloads))


def _disturbance_topics(b: _Builder, table: pd.DataFrame, t0_ns: int) -> list[TopicData]:
    T = b.T
    stamps = stamps_ns(table.index.to_numpy(dtype=float), t0_ns).tolist()
    col = {c: (table[c].to_numpy(dtype=float) if c in table else np.zeros(len(table)))
           for c in ("X", "Y", "N", "uc", "vc")}
    out = []
    wtype = layout.TOPICS[layout.DISTURBANCE_TOPIC]
    # body frame FRD -> FLU: X stays, Y and N change sign
    out.append(TopicData(layout.DISTURBANCE_TOPIC, wtype, tuple(stamps), tuple(
        b.serialize(T[wtype](header=b.header(t_ns, layout.BASE_FRAME, k), wrench=T["geometry_msgs/msg/Wrench"](
            force=b.vector3(float(col["X"][k]), -float(col["Y"][k]), 0.0),
            torque=b.vector3(0.0, 0.0, -float(col["N"][k])))), wtype)
        for k, t_ns in enumerate(stamps))))
    ctype = layout.TOPICS[layout.CURRENT_TOPIC]
    # inertial (north, east) -> map ENU (east, north)
    out.append(TopicData(layout.CURRENT_TOPIC, ctype, tuple(stamps), tuple(
        b.serialize(T[ctype](header=b.header(t_ns, layout.MAP_FRAME, k), twist=T["geometry_msgs/msg/Twist"](
            linear=b.vector3(float(col["vc"][k]), float(col["uc"][k]), 0.0), angular=b.vector3(0.0, 0.0, 0.0))),
            ctype)
        for k, t_ns in enumerate(stamps))))
    return out


def _status_level(status: str) -> int:
    s = status.strip().lower()
    if s in _OK_STATUS:
        return 0
    return 2 if s in _ERROR_STATUS else 1


def _controller_topic(b: _Builder, table: pd.DataFrame, t0_ns: int, name: str,
                      settings: str = "") -> TopicData:
    """The controller info; the first message also carries the controller's settings (JSON, ``settings``)."""
    T = b.T
    mtype = layout.TOPICS[layout.CONTROLLER_TOPIC]
    stamps = stamps_ns(table.index.to_numpy(dtype=float), t0_ns).tolist()
    solve = table["solve_ms"].to_numpy(dtype=float) if "solve_ms" in table else np.full(len(table), np.nan)
    status = table["status"].astype(str).tolist() if "status" in table else ["ok"] * len(table)
    kv = T["diagnostic_msgs/msg/KeyValue"]
    payloads = []
    for k, t_ns in enumerate(stamps):
        st = T["diagnostic_msgs/msg/DiagnosticStatus"](
            level=_status_level(status[k]), name="controller", message=status[k], hardware_id=name,
            values=[kv(key="controller", value=name), kv(key="solve_ms", value=repr(float(solve[k]))),
                    kv(key="status", value=status[k]), *([kv(key="settings", value=settings)] if settings and not k
                                                          else [])])
        payloads.append(b.serialize(T[mtype](header=b.header(t_ns, "", k), status=[st]), mtype))
    return TopicData(layout.CONTROLLER_TOPIC, mtype, tuple(stamps), tuple(payloads))


def build_topics(rec: Recording, t0_ns: int, typestore: Any, *, ros1: bool, noise: OdomNoise | None,
                 seed: int) -> list[TopicData]:
    """Serialize every role of ``rec`` present to its DESIGN §8 topic.

    ``noise`` (``None`` = off) is added to ``/vessel/odom`` only; the
    reference, thrust, IMU and ground-truth topics are written exactly.
    """
    if not rec.has("state"):
        raise RecordingError("cannot write a recording without a 'state' table (x, y, psi, u, v, r)")
    state = rec.table("state")
    _require(state, STATE_COLUMNS, "state")
    b = _Builder(typestore, ros1)
    odom = noisy_states(state, noise, seed) if noise is not None else state
    topics = [_odometry_topic(b, layout.ODOM_TOPIC, odom, t0_ns, noise)]
    if rec.has("thrust"):
        topics.append(_thrust_topic(b, rec.table("thrust"), t0_ns))
    if rec.has("reference"):
        _require(rec.table("reference"), STATE_COLUMNS, "reference")
        topics.append(_odometry_topic(b, layout.REFERENCE_TOPIC, rec.table("reference"), t0_ns, None))
    if rec.has("imu"):
        topics.append(_imu_topic(b, rec.table("imu"), state, t0_ns))
    if rec.has("disturbance"):
        topics.extend(_disturbance_topics(b, rec.table("disturbance"), t0_ns))
    if rec.has("controller"):
        settings = rec.meta.get("controller_settings")
        topics.append(_controller_topic(b, rec.table("controller"), t0_ns, str(rec.meta.get("controller", "")),
                                        json.dumps(settings, sort_keys=True) if isinstance(settings, dict) else ""))
    return topics
