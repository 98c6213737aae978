"""The role mapping's rules (``io.roles.extract_signal``) on decoded columns written here (no bag: milliseconds).

ENU/FLU → internal (x north, y east, z down; heading clockwise from north): x ↔ y swap, ψ = π/2 − yaw,
sway, yaw rate and lateral acceleration change sign; NED is taken as it is. Every expected column is
written out by hand.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fieldkit.errors import RecordingError
from fieldkit.io.mapping import RoleSpec
from fieldkit.io.roles import extract_signal, topic_times

LOG = np.array([100, 200, 300], dtype=np.int64)
ODOM = "nav_msgs/msg/Odometry"


def _quat(yaw: np.ndarray) -> dict[str, np.ndarray]:
    yaw = np.asarray(yaw, float)
    return {"x": np.zeros_like(yaw), "y": np.zeros_like(yaw), "z": np.sin(yaw / 2), "w": np.cos(yaw / 2)}


def _odom(yaw: list[float], prefix: str = "pose.pose.orientation") -> dict[str, np.ndarray]:
    cols = {"pose.pose.position.x": np.array([1.0, 2.0, 3.0]), "pose.pose.position.y": np.array([10.0, 20.0, 30.0]),
            "twist.twist.linear.x": np.array([0.5, 0.6, 0.7]), "twist.twist.linear.y": np.array([0.1, 0.2, 0.3]),
            "twist.twist.angular.z": np.array([0.01, 0.02, 0.03])}
    cols.update({f"{prefix}.{k}": v for k, v in _quat(np.array(yaw)).items()})
    return cols


def test_the_sample_times_are_the_header_stamps_unless_told_or_missing():
    spec = RoleSpec("odom", "/odom")
    stamps = np.array([110, 210, 310])
    assert topic_times({"header.stamp": stamps}, LOG, spec)[:2][1] == "header"
    assert np.array_equal(topic_times({"header.stamp": stamps}, LOG, spec)[0], stamps)
    assert np.array_equal(topic_times({"timestamp": stamps}, LOG, spec)[0], stamps)  # a Foxglove schema's stamp
    t, source, findings = topic_times({"header.stamp": stamps}, LOG, RoleSpec("odom", "/odom", time="log"))
    assert np.array_equal(t, LOG) and source == "log" and findings == []
    t, source, findings = topic_times({}, LOG, spec)
    assert np.array_equal(t, LOG) and source == "log" and findings == []
    t, source, findings = topic_times({"header.stamp": np.zeros(3, np.int64)}, LOG, spec)
    assert np.array_equal(t, LOG) and source == "log"
    assert [(f.severity, f.kind, f.topic, f.detail) for f in findings] == [
        ("warning", "header-stamp-unset", "/odom", "every header stamp is 0; using the log time instead")]
    t, source, findings = topic_times({"header.stamp": np.array([110, 0, 310])}, LOG, spec)
    assert list(t) == [110, 200, 310] and source == "header" and t.dtype == np.int64
    assert [f.detail for f in findings] == ["1 of 3 header stamps are 0; those samples use the log time"]
    t, source, findings = topic_times({"header.stamp": np.array([], np.int64)}, LOG[:0], spec)
    assert len(t) == 0 and source == "header" and findings == []


def test_an_enu_odometry_becomes_north_east_and_a_clockwise_heading():
    yaw = [0.0, math.pi / 2, -3.0]  # ENU yaw: east, north, nearly west-south-west
    sig = extract_signal({**_odom(yaw), "header.stamp": np.array([1, 2, 3])}, LOG, RoleSpec("odom", "/o", msgtype=ODOM))
    c = sig.columns
    assert list(c["x"]) == [10.0, 20.0, 30.0] and list(c["y"]) == [1.0, 2.0, 3.0]
    assert c["psi"] == pytest.approx([math.pi / 2, 0.0, math.pi / 2 + 3.0 - 2 * math.pi])
    assert list(c["u"]) == [0.5, 0.6, 0.7]
    assert list(c["v"]) == [-0.1, -0.2, -0.3] and list(c["r"]) == [-0.01, -0.02, -0.03]  # FLU → FRD
    assert (sig.role, sig.topic, sig.time_source, list(sig.t_ns)) == ("odom", "/o", "header", [1, 2, 3])
    assert sig.t_ns.dtype == np.int64 and sig.findings == ()


def test_a_ned_odometry_is_taken_as_it_is_and_a_yaw_offset_is_added():
    yaw = [0.2, 1.0, 3.1]
    sig = extract_signal(_odom(yaw), LOG, RoleSpec("odom", "/o", frame="ned", msgtype=ODOM))
    c = sig.columns
    assert list(c["x"]) == [1.0, 2.0, 3.0] and list(c["y"]) == [10.0, 20.0, 30.0]
    assert c["psi"] == pytest.approx(yaw)
    assert list(c["v"]) == [0.1, 0.2, 0.3] and list(c["r"]) == [0.01, 0.02, 0.03]
    assert sig.time_source == "log"
    off = extract_signal(_odom(yaw), LOG, RoleSpec("odom", "/o", frame="ned", msgtype=ODOM, yaw_offset_deg=10.0))
    assert off.columns["psi"] == pytest.approx([0.2 + math.radians(10), 1.0 + math.radians(10),
                                                3.1 + math.radians(10) - 2 * math.pi])
    enu = extract_signal(_odom([0.0, 0.0, 0.0]), LOG, RoleSpec("odom", "/o", msgtype=ODOM, yaw_offset_deg=-90.0))
    assert enu.columns["psi"] == pytest.approx([0.0, 0.0, 0.0])  # east is 90° clockwise of north, less 90°


def test_a_pose_has_no_velocities_and_an_odometry_without_a_twist_neither():
    cols = {k: v for k, v in _odom([0.0, 0.0, 0.0]).items() if not k.startswith("twist")}
    odom = extract_signal(cols, LOG, RoleSpec("odom", "/o", msgtype=ODOM))
    assert set(odom.columns) == {"x", "y", "psi"}
    pose = extract_signal({"x": np.array([1.0, 2, 3]), "y": np.array([4.0, 5, 6]), "theta": np.array([0.0, 0.5, 1])},
                          LOG, RoleSpec("pose", "/p", frame="ned", msgtype="geometry_msgs/msg/Pose2D"))
    assert set(pose.columns) == {"x", "y", "psi"} and list(pose.columns["psi"]) == [0.0, 0.5, 1.0]


def test_a_body_and_a_world_twist():
    cols = {"twist.linear.x": np.array([1.0, 2, 3]), "twist.linear.y": np.array([0.5, 0, -0.5]),
            "twist.angular.z": np.array([0.1, 0.2, 0.3])}
    body = extract_signal(cols, LOG, RoleSpec("twist", "/t", msgtype="geometry_msgs/msg/TwistStamped"))
    assert {k: list(v) for k, v in body.columns.items()} == {"u": [1.0, 2.0, 3.0], "v": [-0.5, 0.0, 0.5],
                                                             "r": [-0.1, -0.2, -0.3]}
    world = extract_signal(cols, LOG, RoleSpec("twist", "/t", velocity_frame="world",
                                               msgtype="geometry_msgs/msg/TwistStamped"))
    assert {k: list(v) for k, v in world.columns.items()} == {"vn": [0.5, 0.0, -0.5], "ve": [1.0, 2.0, 3.0],
                                                              "r": [-0.1, -0.2, -0.3]}
    ned = extract_signal(cols, LOG, RoleSpec("twist", "/t", frame="ned", velocity_frame="world",
                                             msgtype="geometry_msgs/msg/TwistStamped"))
    assert {k: list(v) for k, v in ned.columns.items()} == {"vn": [1.0, 2.0, 3.0], "ve": [0.5, 0.0, -0.5],
                                                            "r": [0.1, 0.2, 0.3]}
    ned_body = extract_signal(cols, LOG, RoleSpec("twist", "/t", frame="ned", msgtype="geometry_msgs/msg/TwistStamped"))
    assert list(ned_body.columns["v"]) == [0.5, 0.0, -0.5] and list(ned_body.columns["r"]) == [0.1, 0.2, 0.3]


M_PER_DEG_LAT_59 = 111_397.0  # WGS-84 meridian arc per degree at 59° N: a (1 − e²) / (1 − e² sin²φ)^1.5 · π/180
M_PER_DEG_LON_59 = 57_470.0   # and along the parallel: a cos φ / (1 − e² sin²φ)^0.5 · π/180


def test_gps_fixes_go_to_the_plane_of_the_first_fix_and_no_fix_is_dropped():
    lat = np.array([np.nan, 59.0, 59.001, 59.002])
    lon = np.array([10.0, 10.0, 10.0, 10.002])
    status = np.array([0, 0, -1, 0])
    spec = RoleSpec("gps", "/fix", msgtype="sensor_msgs/msg/NavSatFix")
    sig = extract_signal({"latitude": lat, "longitude": lon, "status.status": status},
                         np.array([1, 2, 3, 4], np.int64), spec)
    c = sig.columns
    assert math.isnan(c["x"][0]) and math.isnan(c["x"][2]) and math.isnan(c["y"][2])  # NaN and NO_FIX
    assert c["x"][1] == pytest.approx(0.0, abs=1e-6) and c["y"][1] == pytest.approx(0.0, abs=1e-6)
    assert c["x"][3] == pytest.approx(0.002 * M_PER_DEG_LAT_59, rel=2e-3)
    assert c["y"][3] == pytest.approx(0.002 * M_PER_DEG_LON_59, rel=5e-3)
    assert list(c["lat"][1:]) == [59.0, 59.001, 59.002]
    assert [(f.severity, f.kind, f.detail) for f in sig.findings] == [
        ("warning", "gps-no-fix", "1 fixes have status NO_FIX; dropped"),
        ("info", "gps-origin", "local plane origin at lat 59.0000000, lon 10.0000000 (first fix)")]
    with pytest.raises(RecordingError, match=r"\[gps\] topic /fix has no valid fix"):
        extract_signal({"latitude": lat[:1], "longitude": lon[:1]}, LOG[:1], spec)
    with pytest.raises(RecordingError, match="no valid fix"):
        extract_signal({"latitude": lat[1:3], "longitude": lon[1:3], "status.status": np.array([-1, -1])},
                       LOG[:2], spec)
    plain = extract_signal({"latitude": lat[1:3], "longitude": lon[1:3]}, LOG[:2],
                           RoleSpec("gps", "/fix", msgtype="foxglove.LocationFix"))
    assert plain.columns["x"][1] == pytest.approx(0.001 * M_PER_DEG_LAT_59, rel=2e-3)
    assert [f.kind for f in plain.findings] == ["gps-origin"]


def test_a_geodetic_pose_is_placed_on_the_plane_and_the_larger_coordinate_is_the_longitude():
    fields = {"x": "px", "y": "py", "yaw": "yaw"}
    cols = {"px": np.array([10.0, 10.0]), "py": np.array([59.0, 59.001]), "yaw": np.array([0.0, math.pi / 2])}
    enu = extract_signal(cols, LOG[:2], RoleSpec("pose", "/p", position="geodetic", fields=fields))
    assert enu.columns["x"] == pytest.approx([0.0, 0.001 * M_PER_DEG_LAT_59], rel=2e-3, abs=1e-6)
    assert enu.columns["y"] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert enu.columns["psi"] == pytest.approx([math.pi / 2, 0.0])
    ned = extract_signal({"px": cols["py"], "py": cols["px"], "yaw": cols["yaw"]}, LOG[:2],
                         RoleSpec("pose", "/p", frame="ned", position="geodetic", fields=fields))
    assert ned.columns["x"] == pytest.approx(enu.columns["x"], abs=1e-6) and ned.columns["psi"] == pytest.approx(
        [0.0, math.pi / 2])
    swapped = {"px": np.array([100.0, 100.0]), "py": np.array([59.0, 59.001]), "yaw": np.zeros(2)}
    # NED says x = latitude, but 100 cannot be one: the two are taken the other way round
    sw = extract_signal(swapped, LOG[:2], RoleSpec("pose", "/p", frame="ned", position="geodetic", fields=fields))
    assert sw.columns["x"][1] == pytest.approx(0.001 * M_PER_DEG_LAT_59, rel=2e-3)
    with pytest.raises(RecordingError, match=r"\[pose\] /p \(position = 'geodetic'\): no valid geodetic fix"):
        extract_signal({"px": np.full(2, np.nan), "py": np.full(2, np.nan), "yaw": np.zeros(2)}, LOG[:2],
                       RoleSpec("pose", "/p", position="geodetic", fields=fields))


def test_a_heading_in_compass_degrees_radians_or_a_quaternion():
    deg = extract_signal({"data": np.array([0.0, 90.0, 270.0])}, LOG,
                         RoleSpec("heading", "/h", frame="ned", msgtype="std_msgs/msg/Float64"))
    assert deg.columns["psi"] == pytest.approx([0.0, math.pi / 2, -math.pi / 2])
    rad = extract_signal({"data": np.array([0.0, 1.0, 2.0])}, LOG,
                         RoleSpec("heading", "/h", frame="ned", unit="rad", msgtype="std_msgs/msg/Float64"))
    assert rad.columns["psi"] == pytest.approx([0.0, 1.0, 2.0])
    enu = extract_signal({"data": np.array([0.0, 90.0, 180.0])}, LOG,
                         RoleSpec("heading", "/h", msgtype="std_msgs/msg/Float64"))  # ENU: counter-clockwise from east
    assert enu.columns["psi"] == pytest.approx([math.pi / 2, 0.0, -math.pi / 2])
    quat = {f"q.{k}": v for k, v in _quat(np.array([0.0, 0.5, 1.0])).items()}
    q = extract_signal(quat, LOG, RoleSpec("heading", "/h", frame="ned", fields={"yaw": "q"}))
    assert q.columns["psi"] == pytest.approx([0.0, 0.5, 1.0])  # a quaternion is radians whatever the unit says
    off = extract_signal({"data": np.array([350.0, 0.0, 10.0])}, LOG,
                         RoleSpec("heading", "/h", frame="ned", yaw_offset_deg=20.0, msgtype="std_msgs/msg/Float64"))
    assert off.columns["psi"] == pytest.approx(np.radians([10.0, 20.0, 30.0]))


def test_thrust_channels_scale_offset_and_pwm_tables():
    arr = np.array([[1.0, 2.0, 3.0, 4.0, 5.0], [6.0, 7.0, 8.0, 9.0, 10.0], [0.0, 0.0, 0.0, 0.0, 0.0]])
    spec = RoleSpec("thrust", "/u", channels=(4, 0, 2, 1), scale=(2.0, 1.0, -1.0, 0.5), offset=(0.0, 1.0, 0.0, -1.0),
                    msgtype="std_msgs/msg/Float64MultiArray")
    sig = extract_signal({"data": arr}, LOG, spec)
    assert {k: list(v) for k, v in sig.columns.items()} == {"f1": [10.0, 20.0, 0.0], "f2": [2.0, 7.0, 1.0],
                                                            "f3": [-3.0, -8.0, -0.0], "f4": [0.0, 2.5, -1.0]}
    table = ((1100.0, -5.0), (1500.0, 0.0), (1900.0, 5.0))
    pwm = RoleSpec("thrust", "/rc", pwm=(table,) * 4, msgtype="mavros_msgs/msg/RCOut")
    rc = extract_signal({"channels": np.array([[1500, 1700, 1000, 2000], [1300, 1100, 1900, 1600], [1500] * 4])},
                        LOG, pwm)
    assert list(rc.columns["f1"]) == [0.0, -2.5, 0.0] and list(rc.columns["f2"]) == [2.5, -5.0, 0.0]
    assert list(rc.columns["f3"]) == [-5.0, 5.0, 0.0] and list(rc.columns["f4"]) == [5.0, 1.25, 0.0]
    assert [f.detail for f in rc.findings] == [
        "f3: 1 PWM values outside [1100, 1900]; clamped to the table ends",
        "f4: 1 PWM values outside [1100, 1900]; clamped to the table ends"]
    assert {f.kind for f in rc.findings} == {"pwm-out-of-table"} and all(f.topic == "/rc" for f in rc.findings)
    with pytest.raises(RecordingError, match=r"\[thrust\] /u has 3 values per message; channels \[0, 1, 2, 3\] need "
                                             r"more \(set channels"):
        extract_signal({"data": arr[:, :3]}, LOG, RoleSpec("thrust", "/u", msgtype="std_msgs/msg/Float64MultiArray"))
    assert extract_signal({"data": arr[:, :4]}, LOG, RoleSpec("thrust", "/u", msgtype="std_msgs/msg/Float64MultiArray")
                          ).columns["f4"][1] == 9.0


def test_ragged_thrust_rows_are_padded_with_nan():
    ragged = np.empty(3, dtype=object)
    ragged[0], ragged[1], ragged[2] = [1.0, 2.0, 3.0, 4.0], [5.0, 6.0], [7.0, 8.0, 9.0, 10.0, 11.0]
    sig = extract_signal({"data": ragged}, LOG, RoleSpec("thrust", "/u", msgtype="std_msgs/msg/Float32MultiArray"))
    assert list(sig.columns["f1"]) == [1.0, 5.0, 7.0]
    assert sig.columns["f3"][0] == 3.0 and math.isnan(sig.columns["f3"][1]) and sig.columns["f4"][2] == 10.0


def test_an_imu_in_flu_and_its_orientation_when_it_has_one():
    cols = {"angular_velocity.z": np.array([0.1, 0.2, 0.3]), "linear_acceleration.x": np.array([1.0, 2, 3]),
            "linear_acceleration.y": np.array([0.5, -0.5, 0.0])}
    yaw = np.array([0.0, math.pi / 2, 0.0])
    q = _quat(yaw)
    q = {k: np.where(np.arange(3) == 2, 0.0, v) for k, v in q.items()}  # the last message has no orientation
    spec = RoleSpec("imu", "/imu", msgtype="sensor_msgs/msg/Imu")
    sig = extract_signal({**cols, **{f"orientation.{k}": v for k, v in q.items()}}, LOG, spec)
    c = sig.columns
    assert list(c["wz"]) == [-0.1, -0.2, -0.3] and list(c["ax"]) == [1.0, 2.0, 3.0] and list(c["ay"]) == [-0.5, 0.5,
                                                                                                         -0.0]
    assert c["psi"][:2] == pytest.approx([math.pi / 2, 0.0]) and math.isnan(c["psi"][2])
    none = {f"orientation.{k}": np.zeros(3) for k in "xyzw"}
    assert "psi" not in extract_signal({**cols, **none}, LOG, spec).columns  # REP-145: all zero = no orientation
    assert "psi" not in extract_signal(cols, LOG, spec).columns
    ned = extract_signal({**cols, **{f"orientation.{k}": v for k, v in q.items()}}, LOG,
                         RoleSpec("imu", "/imu", frame="ned", msgtype="sensor_msgs/msg/Imu", yaw_offset_deg=90.0))
    assert list(ned.columns["wz"]) == [0.1, 0.2, 0.3] and list(ned.columns["ay"]) == [0.5, -0.5, 0.0]
    assert ned.columns["psi"][0] == pytest.approx(math.pi / 2) and abs(ned.columns["psi"][1]) == pytest.approx(math.pi)


def test_a_wrench_and_a_current():
    w = {"wrench.force.x": np.array([1.0, 2, 3]), "wrench.force.y": np.array([4.0, 5, 6]),
         "wrench.torque.z": np.array([0.1, 0.2, 0.3])}
    enu = extract_signal(w, LOG, RoleSpec("disturbance", "/w", msgtype="geometry_msgs/msg/WrenchStamped"))
    assert {k: list(v) for k, v in enu.columns.items()} == {"X": [1.0, 2.0, 3.0], "Y": [-4.0, -5.0, -6.0],
                                                            "N": [-0.1, -0.2, -0.3]}
    ned = extract_signal(w, LOG, RoleSpec("disturbance", "/w", frame="ned", msgtype="geometry_msgs/msg/WrenchStamped"))
    assert list(ned.columns["Y"]) == [4.0, 5.0, 6.0] and list(ned.columns["N"]) == [0.1, 0.2, 0.3]
    cur = {"linear.x": np.array([0.1, 0.2, 0.3]), "linear.y": np.array([-0.1, 0.0, 0.1])}
    enu_c = extract_signal(cur, LOG, RoleSpec("current", "/c", msgtype="geometry_msgs/msg/Twist"))
    assert {k: list(v) for k, v in enu_c.columns.items()} == {"uc": [-0.1, 0.0, 0.1], "vc": [0.1, 0.2, 0.3]}
    ned_c = extract_signal(cur, LOG, RoleSpec("current", "/c", frame="ned", msgtype="geometry_msgs/msg/Twist"))
    assert {k: list(v) for k, v in ned_c.columns.items()} == {"uc": [0.1, 0.2, 0.3], "vc": [-0.1, 0.0, 0.1]}


def test_the_controller_status_is_read_from_the_first_diagnostic_entry():
    status = np.empty(4, dtype=object)
    status[0] = [{"values": [{"key": "solve_ms", "value": "3.5"}, {"key": "status", "value": "ok"},
                             {"key": "controller", "value": "mpc-cbf"}, {"key": "settings", "value": "{\"a\": 1}"}]},
                 {"values": [{"key": "solve_ms", "value": "99"}]}]
    status[1] = [{"message": "fallback", "hardware_id": "nmpc", "values": [{"key": "solve_ms", "value": "slow"}]}]
    status[2] = []
    status[3] = [{"values": [{"key": "solve_ms", "value": None}, {"key": "settings", "value": None}]}]
    log = np.array([1, 2, 3, 4], np.int64)
    sig = extract_signal({"status": status}, log, RoleSpec("controller", "/diag",
                                                           msgtype="diagnostic_msgs/msg/DiagnosticArray"))
    c = sig.columns
    assert c["solve_ms"][0] == 3.5 and np.isnan(c["solve_ms"][1:]).all()
    assert list(c["status"]) == ["ok", "fallback", "", ""]
    assert list(c["controller"]) == ["mpc-cbf", "nmpc", "", ""]
    assert list(c["settings"]) == ["{\"a\": 1}", "", "", ""]
    assert c["status"].dtype == object and c["solve_ms"].dtype == float


def test_missing_or_non_numeric_fields_are_named_with_what_is_there():
    spec = RoleSpec("odom", "/o", msgtype=ODOM)
    cols = {k: v for k, v in _odom([0.0, 0.0, 0.0]).items() if k != "pose.pose.position.y"}
    with pytest.raises(RecordingError, match=r"\[odom\] topic /o \(nav_msgs/msg/Odometry\) has no field "
                                             r"'pose.pose.position.y'; fields there: pose.pose.orientation.w, "
                                             r"pose.pose.orientation.x, pose.pose.orientation.y, pose.pose.orientation.z, "
                                             r"pose.pose.position.x$"):
        extract_signal(cols, LOG, spec)
    many = {f"a.f{i}": np.zeros(3) for i in range(10)}
    with pytest.raises(RecordingError, match=r"fields there: a.f0, a.f1, a.f2, a.f3, a.f4, a.f5, a.f6, a.f7 \.\.\.$"):
        extract_signal(many, LOG, RoleSpec("heading", "/h", fields={"yaw": "a.yaw"}))
    with pytest.raises(RecordingError, match=r"has no field 'data'; fields there: other$"):
        extract_signal({"other": np.zeros(3)}, LOG, RoleSpec("heading", "/h", frame="ned",
                                                             msgtype="std_msgs/msg/Float64"))
    with pytest.raises(RecordingError, match=r"\(unknown type\) has no field 'data'; fields there: none"):
        extract_signal({}, LOG, RoleSpec("heading", "/h", fields={"yaw": "data"}))
    obj = np.empty(3, dtype=object)
    obj[:] = ["a", "b", "c"]
    with pytest.raises(RecordingError, match=r"\[heading\] field 'data' of /h is not a scalar number per message"):
        extract_signal({"data": obj}, LOG, RoleSpec("heading", "/h", msgtype="std_msgs/msg/Float64"))
    with pytest.raises(RecordingError, match=r"not a scalar number"):
        extract_signal({"data": np.zeros((3, 2))}, LOG, RoleSpec("heading", "/h", msgtype="std_msgs/msg/Float64"))
    with pytest.raises(RecordingError, match=r"\[imu\] no default fields for my/Type on /i; give fields = "
                                             r"\{wz = \.\.\., ax = \.\.\., ay = \.\.\.\} in the mapping"):
        extract_signal({}, LOG, RoleSpec("imu", "/i", msgtype="my/Type"))
    with pytest.raises(RecordingError, match=r"no default fields for this type on /i"):
        extract_signal({}, LOG, RoleSpec("imu", "/i"))
    with pytest.raises(RecordingError, match=r"\[heading\] /h: columns \['psi'\] do not match the 2 message times"):
        extract_signal({"data": np.zeros(3)}, LOG[:2], RoleSpec("heading", "/h", msgtype="std_msgs/msg/Float64"))


def test_a_field_of_the_first_element_of_an_array_of_messages():
    poses = np.empty(3, dtype=object)
    poses[0] = [{"position.x": 1.0, "position.y": 2.0, "orientation.x": 0.0, "orientation.y": 0.0,
                 "orientation.z": 0.0, "orientation.w": 1.0}, {"position.x": 99.0}]
    poses[1] = [{"position": {"x": 3.0, "y": 4.0}, "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(0.25),
                                                                   "w": math.cos(0.25)}}]
    poses[2] = []
    sig = extract_signal({"poses": poses}, LOG, RoleSpec("pose", "/pp", frame="ned", msgtype="foxglove.PosesInFrame"))
    c = sig.columns
    assert c["x"][:2] == pytest.approx([1.0, 3.0]) and c["y"][:2] == pytest.approx([2.0, 4.0])
    assert c["psi"][:2] == pytest.approx([0.0, 0.5])
    assert math.isnan(c["x"][2]) and math.isnan(c["psi"][2])
    bad = np.empty(2, dtype=object)
    bad[0], bad[1] = [{"position.x": "north"}], None
    out = extract_signal({"poses": bad, "poses.0.position.y": np.zeros(2), "poses.0.orientation": np.zeros(2)},
                         LOG[:2], RoleSpec("pose", "/pp", frame="ned", fields={"yaw": "poses.0.orientation"},
                                           msgtype="foxglove.PosesInFrame"))
    assert np.isnan(out.columns["x"]).all()


@pytest.mark.parametrize("empty", [np.zeros((0, 4)), np.zeros(0), np.array([], dtype=object)], ids=["2d", "1d", "object"])
def test_a_thrust_topic_without_messages_is_an_empty_table_not_a_numpy_error(empty):
    """Every shape an empty column can have gives four empty thrust columns (a reshape of nothing used to raise
    numpy's ValueError); the importer then says the run has no thrust, as for a missing topic."""
    sig = extract_signal({"data": empty}, np.zeros(0, np.int64), RoleSpec("thrust", "/u",
                                                                         msgtype="std_msgs/msg/Float64MultiArray"))
    assert {k: np.asarray(v).shape for k, v in sig.columns.items()} == {f"f{i}": (0,) for i in range(1, 5)}
