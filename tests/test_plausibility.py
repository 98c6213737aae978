"""Plausibility of state sources (issue 11): the traps of other labs' bags, in all four formats."""

from __future__ import annotations

import numpy as np
import pytest
from bags import FORMATS, GEO_ORIGIN, _header, boat_truth, odom_of_truth, rosout_events, tf_bursts, write_any

from fieldkit.io import open_recording
from fieldkit.io.audit import inspect_recording
from fieldkit.io.geodesy import local_to_geodetic

T0 = 1_781_510_400 * 10**9


def kinds(rec) -> dict[str, object]:
    return {f.kind: f for f in rec.findings}


@pytest.mark.parametrize("fmt", FORMATS)
def test_metric_odometry_beats_geodetic_one_and_bursts_events_get_no_dropout(tmp_path, fmt):
    truth = boat_truth()
    path = write_any(tmp_path / "a", fmt, lambda s: [
        odom_of_truth(s, "/odometry/gps", T0, truth, geodetic=True, zero_twist=True),  # the name is the better one
        odom_of_truth(s, "/boat/nav", T0, truth), tf_bursts(s, T0),
        rosout_events(s, T0, [0.1, 0.3, 5.0, 5.01, 12.0, 29.0])])
    rec = open_recording(path)
    assert rec.meta["mapping"]["odom"]["topic"] == "/boat/nav"
    assert rec.meta["assessed"]["/odometry/gps"]["geodetic"] and not rec.meta["assessed"]["/boat/nav"]["geodetic"]
    np.testing.assert_allclose(rec.state[["x", "y", "psi", "u", "r"]].to_numpy(),
                               np.column_stack([truth[1], truth[2], truth[3], truth[4], truth[5]]), atol=1e-6)
    assert rec.meta["state_sources"]["u"] == "/boat/nav (twist)"
    rep = inspect_recording(path)
    irregular = {f["topic"]: f["detail"] for f in rep["findings"] if f["kind"] == "rate-irregular"}
    assert "several frames per message" in irregular["/tf"] and "event topic" in irregular["/rosout"]
    assert not [f for f in rep["findings"] if f["kind"] == "dropout" and f["topic"] in ("/tf", "/rosout")]
    for f in rep["findings"]:
        if f["kind"] == "dropout":
            assert float(f["detail"].split("(")[1].split(" %")[0]) <= 100.0


@pytest.mark.parametrize("fmt", FORMATS)
def test_geodetic_pose_with_zero_twist_alone_is_converted_and_differentiated(tmp_path, fmt):
    truth = boat_truth()
    path = write_any(tmp_path / "b", fmt, lambda s: [
        odom_of_truth(s, "/mavros/global_position/local", T0, truth, geodetic=True, zero_twist=True)])
    rec = open_recording(path)
    k = kinds(rec)
    assert rec.meta["mapping"]["odom"]["position"] == "geodetic"
    assert k["geodetic-position"].severity == "warning" and "latitude/longitude" in k["geodetic-position"].detail
    assert "exactly zero" in k["twist-implausible"].detail and "velocity = \"twist\"" in k["twist-implausible"].detail
    st = rec.state
    np.testing.assert_allclose(st.x, truth[1] - truth[1][0], atol=1e-3)  # local plane at the first fix, 1 mm
    np.testing.assert_allclose(st.y, truth[2] - truth[2][0], atol=1e-3)
    inner = slice(1, -1)  # central differences of the exact track
    np.testing.assert_allclose(st.u.to_numpy()[inner], 1.0, atol=2e-3)
    np.testing.assert_allclose(st.r.to_numpy()[inner], 0.05, atol=1e-6)
    assert rec.meta["state_sources"]["u"] == "/mavros/global_position/local (pose derivative)"


@pytest.mark.parametrize("fmt", FORMATS)
def test_zero_twist_kept_when_the_mapping_says_so(tmp_path, fmt):
    truth = boat_truth(n=100)
    path = write_any(tmp_path / "c", fmt, lambda s: [odom_of_truth(s, "/nav", T0, truth, zero_twist=True)])
    rec = open_recording(path)
    assert "twist-implausible" in kinds(rec) and np.allclose(rec.state.u.to_numpy()[1:-1], 1.0, atol=2e-3)
    kept = open_recording(path, {"odom": {"topic": "/nav", "velocity": "twist"}})
    assert "twist-implausible" not in kinds(kept) and np.all(kept.state.u == 0.0)
    assert kept.meta["state_sources"]["u"] == "/nav (twist)"


@pytest.mark.parametrize("fmt", FORMATS)
def test_yaw_offset_of_90_degrees_is_named(tmp_path, fmt):
    truth = boat_truth()
    path = write_any(tmp_path / "d", fmt, lambda s: [
        odom_of_truth(s, "/nav", T0, truth, yaw_offset=-np.pi / 2)])  # yaw measured from north (CCW)
    rec = open_recording(path)
    f = kinds(rec)["heading-offset"]
    assert f.severity == "warning" and "90°" in f.detail and "measured from north" in f.detail
    assert "likely fix: yaw_offset_deg = -90 in [odom]" in f.detail
    fixed = open_recording(path, {"odom": {"topic": "/nav", "yaw_offset_deg": -90}})
    assert "heading-offset" not in kinds(fixed)
    np.testing.assert_allclose(fixed.state.psi, np.angle(np.exp(1j * truth[3])), atol=1e-9)


def test_heading_offset_of_180_and_implausible_speed():
    from fieldkit.io.plausibility import Track, heading_offset, implausible_motion

    t, x, y, psi, u, r = boat_truth()
    track = Track.of(t, x, y)
    off = heading_offset(track, psi + np.pi)
    assert off is not None and abs(abs(off[0]) - np.pi) < 1e-3 and "opposite" in off[1]
    assert heading_offset(track, psi) is None
    assert heading_offset(track, np.pi / 2 - psi)[1].startswith("the heading turns the other way")
    assert implausible_motion(track, u, r) == []
    why = implausible_motion(Track.of(t, 1000 * x, 1000 * y), 1000 * u, r)  # millimetres written as metres
    assert len(why) == 2 and "speed over ground 1e+03 m/s" in why[0] and "surge u" in why[1]
    assert "degrees read as radians" in implausible_motion(track, u, np.degrees(r) * 10)[0]
    swinging = x + 10.0 * np.sin(2 * np.pi * 0.2 * t)  # ±10 m every 5 s: 12 m/s, but 16 m/s² sustained
    why = implausible_motion(Track.of(t, swinging, y))
    assert len(why) == 1 and why[0].startswith("acceleration") and "jumping positions" in why[0]


def _gps_streams(store, truth, heading: str):
    T = store.types
    t, x, y, psi, _u, _r = truth
    lat, lon = local_to_geodetic(x, y, *GEO_ORIGIN)
    fixes, heads = [], []
    for i, ti in enumerate(t):
        ns = T0 + int(round(ti * 1e9))
        fixes.append((ns, T["sensor_msgs/msg/NavSatFix"](
            _header(store, ns, "gps"), T["sensor_msgs/msg/NavSatStatus"](0, 1), float(lat[i]), float(lon[i]), 30.0,
            np.zeros(9), 0)))
        heads.append((ns + 1000, T["std_msgs/msg/Float64"](float(np.degrees(psi[i]) % 360.0))))
    out = [("/mavros/global_position/global", "sensor_msgs/msg/NavSatFix", fixes)]
    if heading == "compass":
        out.append(("/mavros/global_position/compass_hdg", "std_msgs/msg/Float64", heads))
    return out


@pytest.mark.parametrize("fmt", ["ros1", "rosbag2-mcap"])
def test_gps_only_boat_with_compass_heading(tmp_path, fmt):
    truth = boat_truth()
    path = write_any(tmp_path / "g", fmt, lambda s: _gps_streams(s, truth, "compass"))
    rec = open_recording(path)
    assert rec.meta["mapping"]["heading"]["topic"] == "/mavros/global_position/compass_hdg"
    st = rec.state
    np.testing.assert_allclose(st.x, truth[1] - truth[1][0], atol=1e-3)
    np.testing.assert_allclose(st.y, truth[2] - truth[2][0], atol=1e-3)
    np.testing.assert_allclose(np.angle(np.exp(1j * (st.psi.to_numpy()[1:] - truth[3][1:]))), 0.0, atol=1e-4)
    np.testing.assert_allclose(st.u.to_numpy()[1:-1], 1.0, atol=2e-3)
    assert rec.meta["state_sources"]["psi"] == "/mavros/global_position/compass_hdg"
    assert "heading-offset" not in kinds(rec)


def test_gps_only_boat_without_heading_uses_the_course(tmp_path):
    truth = boat_truth()
    rec = open_recording(write_any(tmp_path / "h", "rosbag2-mcap", lambda s: _gps_streams(s, truth, "none")))
    f = kinds(rec)["state-from-gps"]
    assert f.severity == "warning" and "course over ground" in f.detail
    err = np.angle(np.exp(1j * (rec.state.psi.to_numpy() - truth[3])))
    assert np.abs(err[15:-15]).max() < 0.01  # the course of a boat without sideslip is its heading


def _fox_pose(x: float, y: float, psi: float) -> dict:
    yaw = np.pi / 2 - psi  # ENU yaw of the internal heading
    return {"position": {"x": float(y), "y": float(x), "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": float(np.sin(yaw / 2)), "w": float(np.cos(yaw / 2))}}


def test_foxglove_json_schemas_get_default_fields(tmp_path):
    from bags import write_mcap

    t, x, y, psi, _u, _r = truth = boat_truth(n=120)
    ns = [T0 + int(round(ti * 1e9)) for ti in t]
    stamp = [{"sec": n // 10**9, "nsec": n % 10**9} for n in ns]
    lat, lon = local_to_geodetic(x, y, *GEO_ORIGIN)
    path = write_mcap(tmp_path / "fox.mcap", [
        ("/boat/pose", "foxglove.PoseInFrame",
         [(n + 3000, {"timestamp": stamp[i], "frame_id": "map", "pose": _fox_pose(x[i], y[i], psi[i])})
          for i, n in enumerate(ns)]),
        ("/boat/poses", "foxglove.PosesInFrame",
         [(n + 5000, {"timestamp": stamp[i], "frame_id": "map",
                      "poses": [_fox_pose(x[i], y[i], psi[i]), _fox_pose(0, 0, 0)]}) for i, n in enumerate(ns)]),
        ("/boat/fix", "foxglove.LocationFix",
         [(n + 7000, {"timestamp": stamp[i], "frame_id": "gps", "latitude": float(lat[i]),
                      "longitude": float(lon[i]), "altitude": 0.0}) for i, n in enumerate(ns)])], profile="json")
    rec = open_recording(path)
    assert rec.meta["mapping"]["pose"]["topic"] == "/boat/pose" and rec.meta["time_sources"]["pose"] == "header"
    np.testing.assert_allclose(rec.state.index.to_numpy(), t, atol=1e-9)  # the schema's timestamp, not log time
    for mapping in ({"pose": "/boat/pose"}, {"pose": "/boat/poses"}):  # PosesInFrame: the first pose
        st = open_recording(path, mapping).state
        np.testing.assert_allclose(st[["x", "y"]].to_numpy(), np.column_stack([x, y]), atol=1e-12)
        np.testing.assert_allclose(np.angle(np.exp(1j * (st.psi.to_numpy() - truth[3]))), 0.0, atol=1e-12)
    gps = open_recording(path, {"gps": "/boat/fix"}).state
    np.testing.assert_allclose(gps.x, x - x[0], atol=1e-3)
    np.testing.assert_allclose(gps.y, y - y[0], atol=1e-3)


def test_pose2d_is_a_pose_with_default_fields(tmp_path):
    from bags import write_rosbag2

    def streams(s):
        t, x, y, psi, _u, _r = boat_truth(n=80)
        yaw = np.pi / 2 - psi
        return [("/boat/pose2d", "geometry_msgs/msg/Pose2D",
                 [(T0 + int(round(ti * 1e9)), s.types["geometry_msgs/msg/Pose2D"](float(y[i]), float(x[i]),
                                                                                  float(yaw[i])))
                  for i, ti in enumerate(t)])]

    from fieldkit.io.readers.typestores import default_store

    rec = open_recording(write_rosbag2(tmp_path / "p2d", streams(default_store("cdr"))))
    t, x, y, psi, _u, _r = boat_truth(n=80)
    assert rec.meta["mapping"]["pose"]["topic"] == "/boat/pose2d" and rec.meta["time_sources"]["pose"] == "log"
    np.testing.assert_allclose(rec.state[["x", "y"]].to_numpy(), np.column_stack([x, y]), atol=1e-12)
    np.testing.assert_allclose(rec.state.u.to_numpy()[1:-1], 1.0, atol=2e-3)


def test_metric_poses_that_could_pass_for_degrees_stay_metric():
    from fieldkit.io.plausibility import looks_geodetic

    rng = np.random.default_rng(2)
    t = np.arange(600) * 0.1
    at_dock = (12.3 + rng.normal(0, 2e-4, 600), 45.6 + rng.normal(0, 2e-4, 600))  # 0.2 mm noise, 46 m out
    assert looks_geodetic(*at_dock, "map", t) is None  # as degrees that noise would be ~200 m/s
    assert looks_geodetic(np.full(600, 12.3), np.full(600, 45.6), "map", t) is None  # never moves: cannot tell
    lat, lon = local_to_geodetic(*boat_truth(n=600)[1:3], *GEO_ORIGIN)
    why = looks_geodetic(lon, lat, "map", t)  # the same boat moving 1 m/s, written in degrees
    assert why is not None and "as degrees that is" in why
    assert looks_geodetic(np.full(3, 7.0), np.full(3, 50.0), "wgs84") == "frame id 'wgs84' names geographic coordinates"
    assert looks_geodetic(np.array([500.0, 501.0]), np.array([3.0, 3.1]), "wgs84") is None  # out of range


def test_twist_unusable_reasons():
    from fieldkit.io.plausibility import twist_unusable

    n = 50
    ramp = np.linspace(0.5, 1.5, n)
    assert twist_unusable(ramp, 0 * ramp, 0 * ramp) is None
    assert twist_unusable(np.full(n, np.nan), ramp, ramp) == "is NaN/Inf in 100 % of the messages"
    assert twist_unusable(np.zeros(n), np.zeros(n), np.zeros(n)) == "is exactly zero in every message"
    assert twist_unusable(np.full(n, 0.3), np.zeros(n), np.zeros(n), pose_speed=1.0).startswith("is constant")
    assert twist_unusable(np.full(n, 1.0), np.zeros(n), np.zeros(n), pose_speed=1.02) is None  # a steady run
