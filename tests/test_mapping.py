"""Topic mapping: TOML parsing, role guessing, NED / PWM / GPS / pose+twist mappings on bags written here."""

from __future__ import annotations

import math

import numpy as np
import pytest
from bagkit import RCOUT_MSG, Msgs, store, write_bag

from fieldkit.errors import ConfigError, RecordingError
from fieldkit.io import open_recording
from fieldkit.io.geodesy import geodetic_to_local
from fieldkit.io.guess import guess_mapping
from fieldkit.io.mapping import RoleSpec, TopicMapping, load_mapping
from fieldkit.io.readers.raw import Channel
from fieldkit.model.frames import wrap_angle

T0 = 1_781_510_400 * 10**9


def chan(topic: str, msgtype: str, count: int = 10) -> Channel:
    return Channel(topic, msgtype, "cdr", "", count)


# -- TOML ------------------------------------------------------------------------------------------
def test_toml_full_example(tmp_path):
    f = tmp_path / "boat.toml"
    f.write_text("""
frame = "ned"
time = "log"

[pose]
topic = "/mavros/local_position/pose"
frame = "enu"

[twist]
topic = "/mavros/local_position/velocity_local"
velocity_frame = "world"
frame = "enu"

[thrust]
topic = "/mavros/rc/out"
channels = [2, 3, 0, 1]
pwm = [[1100, -6.0], [1500, 0.0], [1900, 6.0]]

[imu]
topic = "/imu"
time = "header"
fields = { wz = "angular_velocity.z" }
""")
    m = load_mapping(f)
    assert (m.frame, m.time) == ("ned", "log")
    assert set(m.roles) == {"pose", "twist", "thrust", "imu"}
    assert m.get("pose").frame == "enu" and m.get("pose").time == "log"
    assert m.get("imu").frame == "ned" and m.get("imu").time == "header"
    assert m.get("twist").velocity_frame == "world"
    th = m.get("thrust")
    assert th.channels == (2, 3, 0, 1) and th.pwm == (((1100.0, -6.0), (1500.0, 0.0), (1900.0, 6.0)),) * 4
    assert m.get("imu").fields == {"wz": "angular_velocity.z"}


def test_toml_per_channel_pwm_and_scale():
    m = TopicMapping.from_dict({"thrust": {"topic": "/t", "pwm": [[[1000, -5], [2000, 5]], [[1000, 5], [2000, -5]],
                                                                   [[1000, -1], [2000, 1]], [[1000, 0], [2000, 2]]]}})
    assert m.get("thrust").pwm[1] == ((1000.0, 5.0), (2000.0, -5.0))
    m = TopicMapping.from_dict({"thrust": {"topic": "/t", "scale": [1, -1, 2, 2], "offset": 0.5, "field": "values"}})
    spec = m.get("thrust")
    assert spec.scale == (1.0, -1.0, 2.0, 2.0) and spec.offset == (0.5,) * 4 and spec.fields["array"] == "values"


@pytest.mark.parametrize("data, message", [
    ({"odometry": {"topic": "/o"}}, "unknown table(s) or key(s) odometry"),
    ({"odom": {"topic": "/o", "frame": "nwu"}}, "frame must be one of enu, ned"),
    ({"odom": {"topic": "/o", "colour": 1}}, "unknown key(s) colour"),
    ({"odom": {"frame": "ned"}}, "needs a 'topic'"),
    ({"odom": {"topic": "/o", "pwm": [[1, 2], [3, 4]]}}, "only apply to [thrust]"),
    ({"thrust": {"topic": "/t", "pwm": [[1500, 0], [1100, 1]]}}, "pwm values must increase"),
    ({"thrust": {"topic": "/t", "pwm": [[1500, 0]]}}, "at least 2 [pwm, force] pairs"),
    ({"thrust": {"topic": "/t", "channels": [0, 1, 2]}}, "channels must be 4 array indices"),
    ({"thrust": {"topic": "/t", "scale": [1, 2]}}, "scale must be a number or a list of 4"),
    ({"imu": {"topic": "/i", "fields": {"q": "x"}}}, "unknown field name(s) q"),
    ({"time": "gps"}, "mapping time must be one of header, log"),
])
def test_toml_errors_are_one_line(data, message):
    with pytest.raises(ConfigError) as err:
        TopicMapping.from_dict(data)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_bad_toml_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[odom\ntopic = ")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_mapping(f)
    with pytest.raises(ConfigError, match="does not exist"):
        load_mapping(tmp_path / "none.toml")


# -- guessing -------------------------------------------------------------------------------------
def test_guess_design_layout():
    chans = [chan("/vessel/odom", "nav_msgs/msg/Odometry"), chan("/vessel/reference", "nav_msgs/msg/Odometry"),
             chan("/vessel/thrusters", "std_msgs/msg/Float32MultiArray"), chan("/imu/data", "sensor_msgs/msg/Imu"),
             chan("/sim/disturbance", "geometry_msgs/msg/WrenchStamped"),
             chan("/sim/current", "geometry_msgs/msg/TwistStamped"),
             chan("/controller/info", "diagnostic_msgs/msg/DiagnosticArray"),
             chan("/velodyne_points", "sensor_msgs/msg/PointCloud2")]
    m = guess_mapping(chans)
    assert {r: s.topic for r, s in m.roles.items()} == {
        "odom": "/vessel/odom", "reference": "/vessel/reference", "thrust": "/vessel/thrusters", "imu": "/imu/data",
        "disturbance": "/sim/disturbance", "current": "/sim/current", "controller": "/controller/info"}
    assert all(s.guessed for s in m.roles.values())
    assert any("odom" in line and "guessed" in line for line in m.describe())


def test_guess_mavros_like_boat():
    chans = [chan("/mavros/local_position/pose", "geometry_msgs/msg/PoseStamped"),
             chan("/mavros/local_position/velocity_local", "geometry_msgs/msg/TwistStamped"),
             chan("/mavros/global_position/global", "sensor_msgs/msg/NavSatFix"),
             chan("/mavros/imu/data", "sensor_msgs/msg/Imu"), chan("/mavros/rc/out", "mavros_msgs/msg/RCOut"),
             chan("/mavros/setpoint_position/local", "geometry_msgs/msg/PoseStamped")]
    m = guess_mapping(chans)
    assert m.get("pose").topic == "/mavros/local_position/pose"
    assert m.get("reference").topic == "/mavros/setpoint_position/local"
    assert m.get("twist").velocity_frame == "world"  # velocity_local is in the world frame
    assert m.get("gps") is None and m.get("thrust") is None
    assert any("/mavros/rc/out" in n and "pwm" in n for n in m.notes)


def test_guess_keeps_given_roles_and_overrides():
    chans = [chan("/a/odom", "nav_msgs/msg/Odometry"), chan("/b/odom", "nav_msgs/msg/Odometry", 500),
             chan("/fix", "sensor_msgs/msg/NavSatFix")]
    assert guess_mapping(chans).get("odom").topic == "/b/odom"  # the busier topic
    m = guess_mapping(chans, TopicMapping().with_overrides(odom="/a/odom"))
    assert m.get("odom").topic == "/a/odom" and not m.get("odom").guessed
    m = TopicMapping.from_dict({"odom": {"topic": "/a/odom"}}).with_overrides(pose="/p")
    assert m.get("odom") is None and m.get("pose").topic == "/p"
    assert guess_mapping([chan("/fix", "sensor_msgs/msg/NavSatFix")]).get("gps").topic == "/fix"
    assert any("no nav_msgs/Odometry" in n for n in guess_mapping([chan("/x", "std_msgs/msg/String")]).notes)


# -- conversions through real bags -----------------------------------------------------------------
def _truth(n: int = 50):
    t = np.arange(n) * 0.1
    x, y = 2.0 * t, 0.5 * np.sin(t)
    psi = wrap_angle(0.3 + 0.8 * t)  # crosses ±π
    u, v, r = 0.2 + 0.01 * t, -0.05 * np.cos(t), 0.8 + 0 * t
    return t, np.column_stack([x, y, psi, u, v, r])


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "rosbag2"])
def test_ned_mapping(tmp_path, ros1):
    ts = store(ros1)
    mk = Msgs(ts, ros1)
    t, s = _truth()
    stamps = T0 + np.rint(t * 1e9).astype(np.int64)
    odom = [(int(k), mk.odometry(int(k), *row)) for k, row in zip(stamps, s)]  # written directly in NED/FRD
    path = write_bag(tmp_path / ("ned.bag" if ros1 else "ned"), ts, [("/boat/odom", "nav_msgs/msg/Odometry", odom)],
                     ros1)
    rec = open_recording(path, {"frame": "ned", "odom": {"topic": "/boat/odom"}})
    got = rec.states()
    err = got - s
    err[:, 2] = wrap_angle(err[:, 2])
    assert np.max(np.abs(err)) < 1e-9
    np.testing.assert_allclose(rec.t_s, t, atol=1e-9)
    # the same bag read as ENU is a different boat: swapped axes, mirrored heading
    enu = open_recording(path, {"odom": {"topic": "/boat/odom"}}).states()
    np.testing.assert_allclose(enu[:, 0], s[:, 1], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(enu[:, 2] - (np.pi / 2 - s[:, 2])), 0, atol=1e-9)
    np.testing.assert_allclose(enu[:, 4:], -s[:, 4:], atol=1e-9)


def test_pwm_mapping_rcout(tmp_path):
    ts = store(True, {"mavros_msgs/msg/RCOut": RCOUT_MSG})
    mk = Msgs(ts, True)
    t, s = _truth(30)
    stamps = T0 + np.rint(t * 1e9).astype(np.int64)
    pwm = np.column_stack([1500 + 400 * np.sin(t + k) for k in range(8)]).round().astype(np.uint16)
    pwm[3, 5] = 2100  # outside the table: clamped, reported
    topics = [("/odom", "nav_msgs/msg/Odometry", [(int(k), mk.odometry(int(k), *row)) for k, row in zip(stamps, s)]),
              ("/mavros/rc/out", "mavros_msgs/msg/RCOut",
               [(int(k) + 5_000_000, mk.rcout(int(k), row)) for k, row in zip(stamps, pwm)])]
    path = write_bag(tmp_path / "pwm.bag", ts, topics, True)
    table = [[1100, -6.0], [1450, 0.0], [1550, 0.0], [1900, 6.0]]  # with a dead band
    rec = open_recording(path, {"thrust": {"topic": "/mavros/rc/out", "channels": [4, 5, 6, 7], "pwm": table,
                                           "scale": [1, 1, -1, 1]}})
    th = rec.thrust
    assert len(th) == 30
    np.testing.assert_allclose(th.index, t, atol=1e-9)  # header stamps, not the 5 ms later log times
    tab = np.asarray(table, float)
    for j, col in enumerate(("f1", "f2", "f3", "f4")):
        want = np.interp(pwm[:, 4 + j].astype(float), tab[:, 0], tab[:, 1]) * (-1 if j == 2 else 1)
        np.testing.assert_allclose(th[col], want, atol=1e-12)
    assert th["f2"].iloc[3] == 6.0
    assert any(f.kind == "pwm-out-of-table" and "f2: 1 PWM" in f.detail for f in rec.findings)
    with pytest.raises(RecordingError, match="channels"):
        open_recording(path, {"thrust": {"topic": "/mavros/rc/out", "channels": [0, 1, 2, 9]}})


def test_float64_multiarray_scale_offset_on_log_time(tmp_path):
    ts = store(False)
    mk = Msgs(ts, False)
    t, s = _truth(20)
    stamps = T0 + np.rint(t * 1e9).astype(np.int64)
    cmd = np.column_stack([np.full(20, 0.1 * k) + t for k in range(6)])
    topics = [("/odom", "nav_msgs/msg/Odometry", [(int(k), mk.odometry(int(k), *row)) for k, row in zip(stamps, s)]),
              ("/motors", "std_msgs/msg/Float64MultiArray", [(int(k), mk.float64_array(c)) for k, c in zip(stamps, cmd)])]
    path = write_bag(tmp_path / "f64", ts, topics, False, storage="sqlite3")
    rec = open_recording(path, {"thrust": {"topic": "/motors", "channels": [5, 4, 3, 2], "scale": 6.0,
                                           "offset": [0, 0, -1, 1]}})
    th = rec.thrust.to_numpy()
    np.testing.assert_allclose(th, 6.0 * cmd[:, [5, 4, 3, 2]] + [0, 0, -1, 1], atol=1e-12)
    assert rec.meta["time_sources"]["thrust"] == "log"
    aligned = rec.aligned(10.0)
    assert aligned["valid"].all() and len(aligned) == 20


def test_gps_and_imu_to_local_plane(tmp_path):
    ts = store(False)
    mk = Msgs(ts, False)
    n = 40
    t = np.arange(n) * 0.5
    lat0, lon0 = 47.3769, 8.5417
    north, east = 1.5 * t, 0.5 * t  # boat moving north-north-east
    dlat = np.degrees(north / 6_371_000.0)
    dlon = np.degrees(east / (6_371_000.0 * math.cos(math.radians(lat0))))
    psi = np.full(n, math.atan2(0.5, 1.5))
    stamps = T0 + np.rint(t * 1e9).astype(np.int64)
    topics = [("/fix", "sensor_msgs/msg/NavSatFix",
               [(int(k), mk.navsatfix(int(k), lat0 + a, lon0 + b)) for k, a, b in zip(stamps, dlat, dlon)]),
              ("/imu", "sensor_msgs/msg/Imu", [(int(k), mk.imu(int(k), np.pi / 2 - p)) for k, p in zip(stamps, psi)])]
    rec = open_recording(write_bag(tmp_path / "gps", ts, topics, False))
    assert rec.meta["mapping"]["gps"]["topic"] == "/fix" and rec.meta["mapping"]["gps"]["guessed"]
    st = rec.state
    # spherical-earth truth vs the WGS-84 tangent plane: within 0.5 % over 30 m
    np.testing.assert_allclose(st["x"], north, rtol=5e-3, atol=1e-6)
    np.testing.assert_allclose(st["y"], east, rtol=5e-3, atol=1e-6)
    np.testing.assert_allclose(st["psi"], psi, atol=1e-9)
    speed = math.hypot(1.5, 0.5)
    np.testing.assert_allclose(st["u"], speed, rtol=1e-2)  # derived from the fixes, rotated into the body
    np.testing.assert_allclose(st["v"], 0.0, atol=1e-2)
    assert {"gps-origin", "state-from-gps", "derived-velocity"} <= {f.kind for f in rec.findings}
    n1, e1 = geodetic_to_local(np.array([lat0 + 0.001]), np.array([lon0]), lat0, lon0)
    assert n1[0] == pytest.approx(111.19, rel=2e-3) and abs(e1[0]) < 1e-9


def test_pose_and_world_twist(tmp_path):
    ts = store(False)
    mk = Msgs(ts, False)
    t, s = _truth(30)
    stamps = T0 + np.rint(t * 1e9).astype(np.int64)
    yaw_enu = np.pi / 2 - s[:, 2]
    # world ENU velocity of a body velocity (u, v) at heading psi (internal): vn, ve -> ENU (ve, vn)
    c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
    vn, ve = c * s[:, 3] - sn * s[:, 4], sn * s[:, 3] + c * s[:, 4]
    topics = [("/pose", "geometry_msgs/msg/PoseStamped",
               [(int(k), mk.pose_stamped(int(k), row[1], row[0], yw)) for k, row, yw in zip(stamps, s, yaw_enu)]),
              ("/vel_local", "geometry_msgs/msg/TwistStamped",
               [(int(k), mk.twist_stamped(int(k), e, nn, -row[5], "map")) for k, e, nn, row in zip(stamps, ve, vn, s)])]
    rec = open_recording(write_bag(tmp_path / "pt", ts, topics, False))
    assert rec.meta["mapping"]["twist"]["topic"] == "/vel_local"
    err = rec.states() - s
    err[:, 2] = wrap_angle(err[:, 2])
    assert np.max(np.abs(err)) < 1e-9
    with pytest.raises(RecordingError, match="has no field 'pose.nope'"):
        open_recording(tmp_path / "pt", {"pose": {"topic": "/pose", "fields": {"x": "pose.nope"}}})
    with pytest.raises(RecordingError, match="not in the recording"):
        open_recording(tmp_path / "pt", {"odom": {"topic": "/missing"}})


def test_rolespec_describe():
    spec = RoleSpec("thrust", "/t", msgtype="std_msgs/msg/Float32MultiArray", pwm=(((0.0, 0.0), (1.0, 1.0)),) * 4)
    assert "pwm table" in spec.describe() and "mapped" in spec.describe()
