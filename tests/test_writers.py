"""Writers: simulate -> write each format -> read back with rosbags / mcap directly -> internal frame."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fieldkit.control.registry import make_controller
from fieldkit.errors import ConfigError, RecordingError
from fieldkit.io import layout
from fieldkit.io.writers.bags import FORMATS, write_recording
from fieldkit.io.writers.noise import OdomNoise
from fieldkit.model.frames import enu_to_internal, wrap_angle, yaw_from_quaternion
from fieldkit.recording.recording import Recording
from fieldkit.sim import get_scenario, simulate

EXPECTED_TYPES = {
    "/vessel/odom": "nav_msgs/msg/Odometry",
    "/vessel/thrusters": "std_msgs/msg/Float32MultiArray",
    "/vessel/reference": "nav_msgs/msg/Odometry",
    "/imu/data": "sensor_msgs/msg/Imu",
    "/sim/disturbance": "geometry_msgs/msg/WrenchStamped",
    "/sim/current": "geometry_msgs/msg/TwistStamped",
    "/controller/info": "diagnostic_msgs/msg/DiagnosticArray",
}


@pytest.fixture(scope="module")
def runs() -> dict[str, Recording]:
    return {
        "calm": simulate(make_controller("baseline"), get_scenario("calm"), duration_s=6.0, seed=0),
        "paper": simulate(make_controller("baseline"), get_scenario("paper"), duration_s=6.0, seed=3),
    }


# -- reading back without fieldkit ----------------------------------------------------------------
def read_back(path: Path, fmt: str) -> dict[str, tuple[str, list[tuple[int, object]]]]:
    """{topic: (ROS 2 style msgtype, [(log_time_ns, message), ...])} read by rosbags or mcap itself."""
    out: dict[str, tuple[str, list]] = {}
    if fmt == "mcap":
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with path.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == "ros2"
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
                out.setdefault(channel.topic, (schema.name, []))[1].append((message.log_time, decoded))
        return out
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        for conn in reader.connections:
            out.setdefault(conn.topic, (conn.msgtype, []))
        for conn, stamp, raw in reader.messages():
            out[conn.topic][1].append((stamp, reader.deserialize(raw, conn.msgtype)))
    return out


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def odom_internal(msgs) -> np.ndarray:
    cols = [[], [], [], [], [], []]
    for _, m in msgs:
        p, q, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        for c, v in zip(cols, (p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w), tw.linear.x, tw.linear.y,
                               tw.angular.z)):
            c.append(float(v))
    return np.column_stack(enu_to_internal(*cols))


def assert_states_close(got: np.ndarray, want: np.ndarray, tol: float = 1e-6) -> None:
    assert got.shape == want.shape
    err = got - want
    err[:, 2] = wrap_angle(err[:, 2])
    assert np.max(np.abs(err)) < tol


def tree_digest(path: Path) -> str:
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for p in files:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


# -- round trip ---------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("scenario", ["calm", "paper"])
def test_round_trip_every_topic(runs, tmp_path, fmt, scenario):
    rec = runs[scenario]
    path = write_recording(rec, tmp_path / "run", format=fmt, odom_noise=False)
    assert path == tmp_path / ({"ros1": "run.bag", "mcap": "run.mcap"}.get(fmt, "run"))
    got = read_back(path, fmt)
    assert {t: m for t, (m, _) in got.items()} == EXPECTED_TYPES
    counts = {t: len(ms) for t, (_, ms) in got.items()}
    n = len(rec.state)
    assert counts == {"/vessel/odom": n, "/vessel/thrusters": n, "/vessel/reference": n,
                      "/imu/data": len(rec.table("imu")), "/sim/disturbance": n, "/sim/current": n,
                      "/controller/info": n}
    t0 = layout.DEFAULT_T0_NS
    want_stamps = t0 + np.rint(rec.t_s * 1e9).astype(np.int64)

    odom = got["/vessel/odom"][1]
    assert [m.header.frame_id for _, m in odom[:1]] == ["map"] and odom[0][1].child_frame_id == "base_link"
    assert np.array_equal([stamp_ns(m.header) for _, m in odom], want_stamps)
    assert np.array_equal([s for s, _ in odom], want_stamps)  # log time = header stamp
    assert_states_close(odom_internal(odom), rec.states())
    assert_states_close(odom_internal(got["/vessel/reference"][1]), rec.reference.to_numpy())

    thrust = np.array([np.asarray(m.data, float) for _, m in got["/vessel/thrusters"][1]])
    assert np.max(np.abs(thrust - rec.thrust.to_numpy())) < 1e-6  # float32 on disk
    assert np.array_equal([s for s, _ in got["/vessel/thrusters"][1]], want_stamps)

    imu_tab = rec.table("imu")
    imu = got["/imu/data"][1]
    assert imu[0][1].header.frame_id == "base_link"
    np.testing.assert_allclose([m.angular_velocity.z for _, m in imu], -imu_tab["wz"], atol=1e-12)
    np.testing.assert_allclose([m.linear_acceleration.x for _, m in imu], imu_tab["ax"], atol=1e-12)
    np.testing.assert_allclose([m.linear_acceleration.y for _, m in imu], -imu_tab["ay"], atol=1e-12)
    np.testing.assert_allclose([m.linear_acceleration.z for _, m in imu], layout.GRAVITY)

    dist_tab = rec.table("disturbance")
    wrench = got["/sim/disturbance"][1]
    assert wrench[0][1].header.frame_id == "base_link"
    np.testing.assert_allclose([m.wrench.force.x for _, m in wrench], dist_tab["X"], atol=1e-12)
    np.testing.assert_allclose([-m.wrench.force.y for _, m in wrench], dist_tab["Y"], atol=1e-12)
    np.testing.assert_allclose([-m.wrench.torque.z for _, m in wrench], dist_tab["N"], atol=1e-12)
    current = got["/sim/current"][1]
    assert current[0][1].header.frame_id == "map"
    np.testing.assert_allclose([m.twist.linear.y for _, m in current], dist_tab["uc"], atol=1e-12)
    np.testing.assert_allclose([m.twist.linear.x for _, m in current], dist_tab["vc"], atol=1e-12)
    if scenario == "paper":
        assert np.std(dist_tab["Y"]) > 0.05 and np.max(dist_tab["vc"] ** 2 + dist_tab["uc"] ** 2) > 0

    info = got["/controller/info"][1]
    status = info[0][1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert values["controller"] == rec.meta["controller"] == status.hardware_id
    assert values["status"] == rec.table("controller")["status"].iloc[0]
    solve = np.array([float({kv.key: kv.value for kv in m.status[0].values}["solve_ms"]) for _, m in info])
    np.testing.assert_array_equal(solve, rec.table("controller")["solve_ms"].to_numpy())


def test_meta_t0_is_used(runs, tmp_path):
    t0 = 1_790_000_000_123_456_789
    rec = runs["calm"].with_meta(t0_ns=t0)
    got = read_back(write_recording(rec, tmp_path / "a.mcap", format="mcap", odom_noise=False), "mcap")
    first = got["/vessel/odom"][1][0]
    assert first[0] == t0 and stamp_ns(first[1].header) == t0


# -- noise and determinism -----------------------------------------------------------------------
@pytest.mark.parametrize("fmt", FORMATS)
def test_writes_are_deterministic_and_seeded(runs, tmp_path, fmt):
    rec = runs["paper"]
    paths = []
    for sub, seed in (("a", 7), ("b", 7), ("c", 8)):
        (tmp_path / sub).mkdir()
        paths.append(write_recording(rec, tmp_path / sub / "run", format=fmt, seed=seed))
    a, b, c = (tree_digest(p) for p in paths)
    assert a == b
    assert a != c


def test_noise_is_plausible_and_seeded(runs, tmp_path):
    rec = runs["paper"]
    noisy = [odom_internal(read_back(write_recording(rec, tmp_path / f"n{i}.mcap", format="mcap", seed=s),
                                     "mcap")["/vessel/odom"][1]) for i, s in enumerate((1, 1, 2))]
    np.testing.assert_array_equal(noisy[0], noisy[1])
    assert not np.array_equal(noisy[0], noisy[2])
    err = noisy[0] - rec.states()
    err[:, 2] = wrap_angle(err[:, 2])
    pos_rms = np.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2))
    assert 0.01 < pos_rms < 0.1  # a few cm, like a SLAM pose
    assert np.max(np.hypot(err[:, 0], err[:, 1])) < 0.2
    assert 0.002 < np.sqrt(np.mean(err[:, 2] ** 2)) < 0.05
    assert 0.003 < np.sqrt(np.mean(err[:, 3] ** 2)) < 0.03
    # the reference and the thrust are never noisy
    got = read_back(tmp_path / "n0.mcap", "mcap")
    assert_states_close(odom_internal(got["/vessel/reference"][1]), rec.reference.to_numpy())


def test_custom_noise_levels_and_covariance(runs, tmp_path):
    rec = runs["calm"]
    quiet = OdomNoise(position_std_m=0.0, position_walk_m=0.0, heading_std_rad=0.0, heading_walk_rad=0.0,
                      velocity_std_mps=0.05, yaw_rate_std_rads=0.0)
    got = read_back(write_recording(rec, tmp_path / "q.bag", format="ros1", odom_noise=quiet), "ros1")
    odom = got["/vessel/odom"][1]
    err = odom_internal(odom) - rec.states()
    assert np.max(np.abs(err[:, :3])) < 1e-9 and np.max(np.abs(err[:, 5])) < 1e-9
    assert 0.03 < np.std(err[:, 3]) < 0.07
    assert odom[0][1].twist.covariance[0] == pytest.approx(0.05 ** 2)
    with pytest.raises(ConfigError, match="position_std_m"):
        OdomNoise(position_std_m=-1.0)


# -- output paths and bad input ----------------------------------------------------------------------
def test_output_path_rules(runs, tmp_path):
    rec = runs["calm"]
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(ConfigError, match="non-empty directory"):
        write_recording(rec, tmp_path / "full", format="rosbag2-mcap")
    (tmp_path / "empty").mkdir()
    assert (write_recording(rec, tmp_path / "empty", format="rosbag2-sqlite3") / "metadata.yaml").is_file()
    with pytest.raises(ConfigError, match="writes a rosbag2 directory"):
        write_recording(rec, tmp_path / "r.bag", format="rosbag2-mcap")
    with pytest.raises(ConfigError, match="writes a .bag file"):
        write_recording(rec, tmp_path / "x.mcap", format="ros1")
    write_recording(rec, tmp_path / "y.bag", format="ros1")
    with pytest.raises(ConfigError, match="exists already"):
        write_recording(rec, tmp_path / "y.bag", format="ros1")
    with pytest.raises(ConfigError, match="does not exist"):
        write_recording(rec, tmp_path / "no" / "such" / "z.mcap", format="mcap")
    with pytest.raises(ConfigError, match="unknown format"):
        write_recording(rec, tmp_path / "w", format="hdf5")
    with pytest.raises(RecordingError, match="without a 'state' table"):
        write_recording(Recording({"thrust": rec.thrust}), tmp_path / "t.mcap", format="mcap")
    leftovers = [p.name for p in tmp_path.iterdir() if ".fieldkit-" in p.name]
    assert leftovers == []


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fieldkit", *args], capture_output=True, text=True)


@pytest.mark.parametrize("fmt", FORMATS)
def test_cli_simulate_out(tmp_path, fmt, capsys):
    from fieldkit.cli import main

    code = main(["simulate", "--scenario", "calm", "--duration", "2", "--format", fmt,
                 "--out", str(tmp_path / "run"), "--no-odom-noise", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    path = Path(summary["path"])
    assert path.exists()
    got = read_back(path, fmt)
    assert len(got["/vessel/odom"][1]) == summary["metrics"]["samples"] == 20


def test_cli_unwritable_path_is_one_line_error(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a directory")
    res = run_cli("simulate", "--scenario", "calm", "--duration", "1", "--out", str(blocker / "run"),
                  "--format", "ros1")
    assert res.returncode != 0
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fieldkit: error: cannot write") and "does not exist" in lines[0]
