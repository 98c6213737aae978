#!/usr/bin/env python
"""Benchmark reading + decoding the analysis topics of a large recording (issue 4 item 7).

Generates (unless already there) a rosbag2-MCAP directory and a ROS1 bag with 10 min of the
sample topics — /vessel/odom (nav_msgs/Odometry, 100 Hz), /imu/data (sensor_msgs/Imu, 100 Hz),
/vessel/thrusters (std_msgs/Float32MultiArray, 10 Hz), /vessel/reference (nav_msgs/Odometry,
10 Hz) — plus a synthetic sensor_msgs/PointCloud2 LiDAR topic at 10 Hz sized so each file reaches
``--size-mb`` (default 1024). Files are written with rosbags' writers under ``bench_data/``
(gitignored), then, in one run and on the same hot page cache, it prints:

* raw read: bytes/s of reading the file once (plain ``read`` in 8 MB blocks);
* rosbags: ``AnyReader`` + ``deserialize`` loop over the analysis topics (msgs/s, wall time);
* fieldkit read+decode: ``open_raw`` + ``read`` + ``decode_topic`` of the same topics (msgs/s,
  wall time), its ratio to the rosbags loop and to the raw read;
* fieldkit import: the whole ``fieldkit import`` pipeline of the same topics —
  ``open_recording(path)`` (guessed mapping, frames, audit) + ``rec.aligned()`` — with the same
  ratios, and, timed separately, writing its parquet/JSON outputs (``export_tables``);
* command: the whole ``fieldkit import PATH --out DIR`` as a new process (best of N, page cache warm
  unless ``--cold``), next to the rosbags loop;
* paired: ``--pairs`` (default 7) pairs of whole processes, each the rosbags loop in a new Python
  (its imports included) followed by ``fieldkit import``; the medians of their wall times, of the
  ratios per pair (against the loop's own time and against its whole process) and the command's peak
  RSS (``wait4``); each pair also imports once with an empty cache folder, as the first import of the
  recording's message types on a machine does (their definitions parsed, not read from
  ``<cache>/msgdefs``). ``--command-only`` runs just this part;
* decode only: per topic, rosbags' deserializer over in-memory payloads vs ``decode_topic`` over the
  same messages (their bytes in the page cache).

Targets (issue 4): decoding >= 10x faster than the rosbags loop (>= 1 M msg/s for Odometry);
whole import <= 2x the time to read the file's bytes once. Issue 20: the whole command >= 4x faster
than the rosbags loop, median of 7 paired whole-process runs, peak RSS <= 400 MiB. With ``--cold`` every measurement is
also made with the recording evicted from the page cache first (``posix_fadvise DONTNEED``).

    python scripts/bench_import.py                 # ~1 GB files, full run
    python scripts/bench_import.py --size-mb 100   # quick run
    python scripts/bench_import.py --cold          # also with the files evicted from the page cache
    python scripts/bench_import.py --command-only --dir /tmp/bench   # the 7 paired whole-process runs only
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
import zlib
from pathlib import Path

import numpy as np
from summary_table import emit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fieldkit.io import open_recording  # noqa: E402
from fieldkit.io.decode.topic import decode_topic  # noqa: E402
from fieldkit.io.readers.raw import open_raw  # noqa: E402
from fieldkit.io.readers.typestores import default_store  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ANALYSIS = ("/vessel/odom", "/imu/data", "/vessel/thrusters", "/vessel/reference")
RATES = {"/vessel/odom": 100, "/imu/data": 100, "/vessel/thrusters": 10, "/vessel/reference": 10,
         "/lidar/points": 10}
TYPES = {"/vessel/odom": "nav_msgs/msg/Odometry", "/imu/data": "sensor_msgs/msg/Imu",
         "/vessel/thrusters": "std_msgs/msg/Float32MultiArray", "/vessel/reference": "nav_msgs/msg/Odometry",
         "/lidar/points": "sensor_msgs/msg/PointCloud2"}
T0 = 1_700_000_000 * 10**9


def _messages(store, duration_s: float, cloud_bytes: int, rng: np.random.Generator):
    """(t_ns, topic, message) in time order: a boat on a sine path, noisy IMU, thrusts, a LiDAR cloud."""
    T = store.types
    ros1 = "seq" in dict(store.fielddefs["std_msgs/msg/Header"][1])

    def header(t: int, frame: str):
        stamp = T["builtin_interfaces/msg/Time"](t // 10**9, t % 10**9)
        return T["std_msgs/msg/Header"](0, stamp, frame) if ros1 else T["std_msgs/msg/Header"](stamp, frame)

    vec, cov = T["geometry_msgs/msg/Vector3"], np.eye(6).ravel() * 0.01

    def odom(t: int, s: float):
        x, y, yaw = 0.2 * s, np.sin(0.2 * s), np.arctan2(0.2 * np.cos(0.2 * s), 0.2)
        pose = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](x, y, 0.0),
                                           T["geometry_msgs/msg/Quaternion"](0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)))
        twist = T["geometry_msgs/msg/Twist"](vec(0.2, 0.01, 0.0), vec(0.0, 0.0, 0.05))
        return T["nav_msgs/msg/Odometry"](header(t, "map"), "base_link",
                                          T["geometry_msgs/msg/PoseWithCovariance"](pose, cov),
                                          T["geometry_msgs/msg/TwistWithCovariance"](twist, cov))

    def imu(t: int):
        q = T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
        return T["sensor_msgs/msg/Imu"](header(t, "imu_link"), q, np.zeros(9), vec(0.0, 0.0, rng.normal(0, 0.01)),
                                        np.zeros(9), vec(rng.normal(), rng.normal(), 9.81), np.zeros(9))

    def thrust(s: float):
        layout = T["std_msgs/msg/MultiArrayLayout"]([], 0)
        return T["std_msgs/msg/Float32MultiArray"](layout, np.array([1 + np.sin(s), 1 - np.sin(s), 0.1, -0.1],
                                                                    np.float32))

    field = T["sensor_msgs/msg/PointField"]
    fields = [field("x", 0, 7, 1), field("y", 4, 7, 1), field("z", 8, 7, 1), field("intensity", 12, 7, 1)]
    points = max(1, cloud_bytes // 16)
    cloud_data = rng.integers(0, 255, points * 16, dtype=np.uint8)

    def cloud(t: int):
        return T["sensor_msgs/msg/PointCloud2"](header(t, "lidar"), 1, points, fields, False, 16, 16 * points,
                                                cloud_data, True)

    events = []
    for topic, rate in RATES.items():
        n = int(duration_s * rate)
        events.extend((T0 + int(i * 1e9 / rate) + zlib.crc32(topic.encode()) % 1000, topic) for i in range(n))
    events.sort()
    for t, topic in events:
        s = (t - T0) / 1e9
        if topic in ("/vessel/odom", "/vessel/reference"):
            yield t, topic, odom(t, s)
        elif topic == "/imu/data":
            yield t, topic, imu(t)
        elif topic == "/vessel/thrusters":
            yield t, topic, thrust(s)
        else:
            yield t, topic, cloud(t)


def _cloud_bytes(size_mb: float, duration_s: float) -> int:
    small = 700 * (RATES["/vessel/odom"] + RATES["/vessel/reference"]) + 330 * RATES["/imu/data"] + 60 * 10
    per_s = size_mb * 2**20 / duration_s - small
    return max(1024, int(per_s / RATES["/lidar/points"]))


def generate(out: Path, size_mb: float, duration_s: float) -> tuple[Path, Path]:
    """Write bench_data/rosbag2_mcap/ and bench_data/run.bag (rosbags writers); reuse them when present."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    tag = f"{int(size_mb)}mb_{int(duration_s)}s"
    r2, r1 = out / f"rosbag2_mcap_{tag}", out / f"run_{tag}.bag"
    cloud = _cloud_bytes(size_mb, duration_s)
    if not r2.exists():
        store = default_store("cdr")
        t = time.perf_counter()
        with Writer2(r2, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {tp: w.add_connection(tp, ty, typestore=store) for tp, ty in TYPES.items()}
            for ts, tp, msg in _messages(store, duration_s, cloud, np.random.default_rng(0)):
                w.write(conns[tp], ts, store.serialize_cdr(msg, TYPES[tp]))
        print(f"wrote {r2} in {time.perf_counter() - t:.1f} s")
    if not r1.exists():
        store = default_store("ros1")
        t = time.perf_counter()
        with Writer1(r1) as w:
            conns = {tp: w.add_connection(tp, ty, typestore=store) for tp, ty in TYPES.items()}
            for ts, tp, msg in _messages(store, duration_s, cloud, np.random.default_rng(0)):
                w.write(conns[tp], ts, store.serialize_ros1(msg, TYPES[tp]))
        print(f"wrote {r1} in {time.perf_counter() - t:.1f} s")
    return r2, r1


def _files(path: Path) -> list[Path]:
    return sorted(path.glob("*.mcap")) if path.is_dir() else [path]


def raw_read(path: Path) -> tuple[float, int]:
    """Seconds to read every byte of the recording once (8 MB blocks) and the byte count."""
    total, t = 0, time.perf_counter()
    for f in _files(path):
        with f.open("rb", buffering=0) as fh:
            while block := fh.read(8 << 20):
                total += len(block)
    return time.perf_counter() - t, total


def rosbags_loop(path: Path) -> tuple[float, int]:
    from rosbags.highlevel import AnyReader

    t, n = time.perf_counter(), 0
    with AnyReader([path], default_typestore=default_store("cdr")) as reader:
        conns = [c for c in reader.connections if c.topic in ANALYSIS]
        for conn, _ts, raw in reader.messages(connections=conns):
            reader.deserialize(raw, conn.msgtype)
            n += 1
    return time.perf_counter() - t, n


def fieldkit_read(path: Path) -> tuple[float, int, dict]:
    t = time.perf_counter()
    src = open_raw(path)
    raw = src.read(ANALYSIS)
    cols = {topic: decode_topic(r) for topic, r in raw.items()}
    return time.perf_counter() - t, sum(len(r.payloads) for r in raw.values()), cols


def fieldkit_import(path: Path) -> tuple[float, int, object]:
    """What ``fieldkit import`` computes: open_recording (guessed mapping) + the aligned table."""
    t = time.perf_counter()
    rec = open_recording(path)
    table = rec.aligned()
    return time.perf_counter() - t, sum(s["count"] for s in rec.meta["topics"] if s["topic"] in ANALYSIS), (rec, table)


def export(rec, out: Path) -> float:
    """Seconds to write the import's outputs (aligned + role parquets, audit.json)."""
    from fieldkit.io.export import export_tables

    t = time.perf_counter()
    export_tables(rec, out)
    return time.perf_counter() - t


def whole_command(path: Path, out: Path) -> tuple[float, float, None]:
    """Wall and CPU (user + sys) seconds of ``fieldkit import PATH --out OUT`` as a new process.

    The CPU time is what the command costs on an idle machine; the wall time
    also holds the waits for a core when other jobs share the machine. Byte-code
    caching is on (as in a normal install) even when this shell disables it.
    """
    import os
    import resource
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "fieldkit", "import", str(path), "--out", str(out)], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), None


def _process(args: list[str], extra_env: dict[str, str] | None = None) -> tuple[float, float, int, str]:
    """Wall and CPU seconds, peak RSS (bytes) and stdout of one new process (its own rusage, via ``wait4``)."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"} | (extra_env or {})
    t = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, cwd=ROOT, text=True)
    assert proc.stdout is not None
    out = proc.stdout.read()
    _pid, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"{' '.join(args)} failed with exit code {proc.returncode}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss * 1024, out


def paired(path: Path, out: Path, pairs: int) -> dict[str, float]:
    """``pairs`` x (the rosbags loop as a new process, then ``fieldkit import`` as a new process): medians.

    Each pair also runs the import once more with an empty cache folder (``FIELDKIT_CACHE_DIR``): the first
    import of these message types on a machine, which parses their definitions (fieldkit.io.readers.defcache).
    """
    import tempfile

    loop_s, base_s, cmd_s, cmd_cpu, rss, by_loop, by_proc, base_cpu = [], [], [], [], [], [], [], []
    first_s, by_loop_first = [], []
    _process([sys.executable, "-m", "fieldkit", "import", str(path), "--out", str(out)])  # byte-code caches written
    for _ in range(pairs):
        wall, cpu, _rss, said = _process([sys.executable, str(Path(__file__).resolve()), "--rosbags-loop", str(path)])
        loop_s.append(float(said.split()[0]))
        base_s.append(wall)
        base_cpu.append(cpu)
        wall, cpu, peak, _ = _process([sys.executable, "-m", "fieldkit", "import", str(path), "--out", str(out)])
        cmd_s.append(wall)
        cmd_cpu.append(cpu)
        rss.append(peak)
        by_loop.append(loop_s[-1] / wall)
        by_proc.append(base_s[-1] / wall)
        with tempfile.TemporaryDirectory() as empty:
            wall, _cpu, _peak, _ = _process([sys.executable, "-m", "fieldkit", "import", str(path), "--out", str(out)],
                                            {"FIELDKIT_CACHE_DIR": empty})
        first_s.append(wall)
        by_loop_first.append(loop_s[-1] / wall)
    med = {k: float(np.median(v)) for k, v in (("loop_s", loop_s), ("base_s", base_s), ("cmd_s", cmd_s),
                                               ("cmd_cpu", cmd_cpu), ("by_loop", by_loop), ("by_proc", by_proc),
                                               ("base_cpu", base_cpu), ("first_s", first_s),
                                               ("by_loop_first", by_loop_first))}
    med["rss_mib"] = max(rss) / 2**20
    med["min_by_loop"] = min(by_loop)
    return med


def decode_only(path: Path, repeat: int) -> list[tuple[str, int, float, float]]:
    """Per topic: messages, rosbags deserializer seconds, decode_topic seconds (bytes in page cache, best of N)."""
    src = open_raw(path)
    raw = src.read(ANALYSIS)
    enc = src.channels[0].encoding
    store = default_store(enc)
    des = store.deserialize_ros1 if enc == "ros1" else store.deserialize_cdr
    rows = []
    for topic, r in raw.items():
        decode_topic(r)  # warm the typestore cache
        payloads = [bytes(p) for p in r.payloads]
        t_ros = t_fk = float("inf")
        for _ in range(repeat):
            t = time.perf_counter()
            for p in payloads:
                des(p, r.channel.msgtype)
            t_ros = min(t_ros, time.perf_counter() - t)
            t = time.perf_counter()
            decode_topic(r)
            t_fk = min(t_fk, time.perf_counter() - t)
        rows.append((topic, len(payloads), t_ros, t_fk))
    return rows


def evict(path: Path) -> None:
    """Drop the recording's pages from the page cache (posix_fadvise DONTNEED; no root needed)."""
    import os

    for f in _files(path):
        fd = os.open(f, os.O_RDONLY)
        try:
            os.fsync(fd)
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)


def best(fn, path: Path, repeat: int, cold: bool):
    """Run ``fn(path)`` ``repeat`` times (evicting the page cache first when ``cold``); the fastest result."""
    results = []
    for _ in range(repeat):
        if cold:
            evict(path)
        results.append(fn(path))
    return min(results, key=lambda r: r[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size-mb", type=float, default=1024, help="target size of each file (default 1024)")
    ap.add_argument("--duration", type=float, default=600, help="seconds of recording (default 600)")
    ap.add_argument("--dir", type=Path, default=Path(__file__).resolve().parents[1] / "bench_data")
    ap.add_argument("--repeat", type=int, default=3, help="best of N runs for every measurement (default 3)")
    ap.add_argument("--cold", action="store_true", help="also measure with the files evicted from the page cache")
    ap.add_argument("--clean", action="store_true", help="delete the generated files afterwards")
    ap.add_argument("--pairs", type=int, default=7, help="paired whole-process runs (default 7)")
    ap.add_argument("--command-only", action="store_true", help="run only the paired whole-process runs")
    ap.add_argument("--rosbags-loop", type=Path, help=argparse.SUPPRESS)  # one baseline process of `paired`
    args = ap.parse_args()
    if args.rosbags_loop:
        t_loop, n_loop = rosbags_loop(args.rosbags_loop)
        print(f"{t_loop:.6f} {n_loop}")
        return
    args.dir.mkdir(parents=True, exist_ok=True)
    r2, r1 = generate(args.dir, args.size_mb, args.duration)
    out = args.dir / "import_out"
    print(f"\n{args.pairs} paired whole-process runs (page cache warm): the rosbags loop in a new process, "
          "then `fieldkit import` in a new process; medians")
    print(f"{'file':26s} {'MB':>6s} | {'rosbags loop s':>14s} {'its process s':>13s} | {'import wall s':>13s} "
          f"{'cpu s':>6s} {'peak RSS':>9s} | {'loop/import':>11s} {'(worst)':>7s} {'process/import':>14s} "
          f"{'cpu/cpu':>8s}")
    for path in (r2, r1):
        m = paired(path, out, args.pairs)
        size = sum(f.stat().st_size for f in _files(path)) / 2**20
        print(f"{path.name:26s} {size:6.0f} | {m['loop_s']:14.2f} {m['base_s']:13.2f} | {m['cmd_s']:13.2f} "
              f"{m['cmd_cpu']:6.2f} {m['rss_mib']:5.0f} MiB | {m['by_loop']:10.2f}x {m['min_by_loop']:6.2f}x "
              f"{m['by_proc']:13.2f}x {m['base_cpu'] / m['cmd_cpu']:7.2f}x")  # two decimals: 3.97 is not 4.0
        print(f"{'':26s} {'':6s} | empty cache folder (first import of these types): import {m['first_s']:.2f} s, "
              f"loop/import {m['by_loop_first']:.2f}x")
        emit(f"whole fieldkit import, {path.name} (median of {args.pairs} pairs)", f"{m['cmd_s']:.2f} s wall, "
             f"{m['rss_mib']:.0f} MiB peak", f"rosbags loop {m['loop_s']:.2f} s", m["by_loop"], ">= 4x, <= 400 MiB")
    if args.command_only:
        shutil.rmtree(out, ignore_errors=True)
        return
    modes = [False, True] if args.cold else [False]
    print(f"\nbest of {args.repeat} (cold rosbags loop: 1 run); analysis topics: {', '.join(ANALYSIS)}")
    head = (f"{'file':26s} {'cache':5s} {'MB':>5s} | {'raw read':>16s} | {'rosbags loop':>20s} | "
            f"{'fieldkit read+decode':>33s} | {'fieldkit import (open_recording+aligned)':>42s} | {'parquet':>7s} | "
          f"{'command (new process)':>24s}")
    print(head)
    print(f"{'':26s} {'':5s} {'':5s} | {'s':>6s} {'GB/s':>9s} | {'s':>6s} {'kmsg/s':>13s} | {'s':>6s} "
          f"{'kmsg/s':>10s} {'/rosbags':>8s} {'/raw':>6s} | {'s':>6s} {'kmsg/s':>10s} {'/rosbags':>8s} "
          f"{'/raw':>6s}       | {'s':>7s} | {'wall s':>6s} {'cpu s':>6s} {'/rosbags':>9s}")
    for path in (r2, r1):
        for cold in modes:
            raw_read(path)
            t_raw, nbytes = best(raw_read, path, args.repeat, cold)
            t_ros, n_ros = best(rosbags_loop, path, 1 if cold else args.repeat, cold)
            fieldkit_read(path)  # warm the typestore cache (one-off code generation)
            t_fk, n_fk, _cols = best(fieldkit_read, path, args.repeat, cold)
            fieldkit_import(path)
            t_imp, n_imp, (rec, _table) = best(fieldkit_import, path, args.repeat, cold)
            if not n_fk == n_ros == n_imp:
                raise SystemExit(f"message counts differ: fieldkit {n_fk}, import {n_imp}, rosbags {n_ros}")
            t_out = min(export(rec, out) for _ in range(args.repeat))
            whole_command(path, out)  # byte-code caches written
            t_cmd, cpu_cmd, _ = best(lambda p: whole_command(p, out), path, args.repeat, cold)
            print(f"{path.name:26s} {'cold' if cold else 'warm':5s} {nbytes / 2**20:5.0f} | {t_raw:6.3f} "
                  f"{nbytes / t_raw / 1e9:9.2f} | {t_ros:6.2f} {n_ros / t_ros / 1e3:13.0f} | {t_fk:6.3f} "
                  f"{n_fk / t_fk / 1e3:10.0f} {t_ros / t_fk:7.1f}x {t_fk / t_raw:5.2f}x | {t_imp:6.3f} "
                  f"{n_imp / t_imp / 1e3:10.0f} {t_ros / t_imp:7.1f}x {t_imp / t_raw:5.2f}x       | {t_out:7.3f} | "
                  f"{t_cmd:6.3f} {cpu_cmd:6.3f} {t_ros / t_cmd:8.1f}x")
            if not cold:
                emit(f"whole fieldkit import, {path.name}", f"{t_cmd:.2f} s wall", f"rosbags loop {t_ros:.2f} s",
                     t_ros / t_cmd, ">= 4x")
    shutil.rmtree(out, ignore_errors=True)
    print(f"\n{'decode only (bytes in page cache)':34s} {'topic':20s} {'msgs':>7s} {'rosbags':>14s} "
          f"{'fieldkit':>14s} {'speed-up':>9s}")
    for path in (r2, r1):
        for topic, n, t_ros, t_fk in decode_only(path, args.repeat):
            print(f"{path.name:34s} {topic:20s} {n:7d} {n / t_ros / 1e3:8.0f} kmsg/s {n / t_fk / 1e3:8.0f} kmsg/s "
                  f"{t_ros / t_fk:8.1f}x")
    if args.clean:
        shutil.rmtree(r2)
        r1.unlink()


if __name__ == "__main__":
    main()
