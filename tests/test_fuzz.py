"""Fuzzing of the readers, the import and mapping files (issue 12 item 3), and one regression per class fixed.

The budget test runs ``scripts/fuzz_readers.py``'s cases in two worker processes (per-case time
limit, capped address space): only a FieldkitError with a one-line message may escape, and the
peak memory stays bounded. The other tests pin the one-line message or finding of each class.
"""

from __future__ import annotations

import math
import os
import sqlite3
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import fuzz_readers as fz  # noqa: E402

from fieldkit.errors import ConfigError, RecordingError  # noqa: E402
from fieldkit.io.audit import inspect_recording  # noqa: E402
from fieldkit.io.importer import open_recording  # noqa: E402
from fieldkit.io.mapping import TopicMapping, load_mapping  # noqa: E402
from fieldkit.io.readers.raw import open_raw  # noqa: E402
from fieldkit.io.readers.typestores import default_store  # noqa: E402


def test_fuzz_budget(tmp_path):
    """2 000 seeded cases (3 more through the CLI): no traceback, no hang, peak worker memory under 1 GB."""
    stats = fz.fuzz(2000, seed=12, workers=2, timeout=30.0, base=tmp_path, cli=3)
    assert stats["cases"] == 2006  # each CLI case runs inspect and import
    assert stats["failures"] == {}, {k: v[:3] for k, v in stats["failures"].items()}
    assert stats["errors"] > 100 and stats["ok"] > 100  # the mutations both break files and leave some readable
    assert stats["peak_rss_mb"] < 1024


def _findings(report: dict, kind: str) -> list[str]:
    return [f["detail"] for f in report["findings"] if f["kind"] == kind]


# -- memory and time ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("codec", ["zstd", "lz4"])
def test_mcap_bomb_is_bounded_by_the_declared_size(tmp_path, codec):
    path = fz.mcap_bomb(tmp_path / "bomb.mcap", codec, 64 << 20)  # 64 MiB of zeros declared as 1 KiB
    report = inspect_recording(path)
    assert any(f"{codec} chunk inflates beyond its declared 1024 bytes" in d for d in _findings(report, "corrupt_chunk"))


def test_forged_zstd_size_is_not_allocated(tmp_path):
    path = fz.mcap_bomb(tmp_path / "bomb.mcap", "zstd", 4096, declared=2**62)
    details = _findings(inspect_recording(path), "corrupt_chunk")
    assert any(f"declares {2**62} uncompressed bytes from" in d and "more than 64:1" in d for d in details)


@pytest.mark.parametrize("codec", ["bz2", "lz4"])
def test_ros1_bomb_is_bounded_by_the_declared_size(tmp_path, codec):
    path = fz.ros1_bomb(tmp_path / "bomb.bag", codec, 16 << 20)
    src = open_raw(path)
    assert any(f"{codec} chunk inflates beyond its declared 1024 bytes" in f.detail for f in src.findings)


@pytest.mark.parametrize("name", ["x.bag", "x.mcap", "x"])
def test_fifo_and_devices_are_refused_as_recordings(tmp_path, name):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    with pytest.raises(RecordingError, match=r"is not a regular file or a directory \(a pipe, device or socket\)"):
        open_raw(fifo)
    zero = tmp_path / ("zero-" + name)
    zero.symlink_to("/dev/zero")
    with pytest.raises(RecordingError, match="is not a regular file"):
        inspect_recording(zero)


def test_fifo_is_refused_as_a_mapping_file(tmp_path):
    fifo = tmp_path / "mapping.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match=r"mapping file .* is not a regular file \(a directory, pipe or device\)"):
        load_mapping(fifo)


# -- tracebacks -------------------------------------------------------------------------------------------------

@pytest.fixture
def sqlite_bag(tmp_path):
    from bags import write_rosbag2

    return write_rosbag2(tmp_path / "r2", fz._streams(default_store("cdr")), storage="sqlite3")


@pytest.mark.parametrize(("col", "value"), [("timestamp", "\x1b[2J"), ("data", 3), ("timestamp", 1.5)])
def test_sqlite_message_cells_of_the_wrong_type_are_skipped(sqlite_bag, col, value):
    db = next(sqlite_bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute(f"UPDATE messages SET {col} = ? WHERE rowid IN (1, 2)", (value,))
    rec = open_recording(sqlite_bag, {"odom": "/vessel/odom", "thrust": "/thrusters"})
    lost = [f.detail for f in rec.findings if f.kind == "corrupt_message"]
    assert lost == [f"{db.name}: 1 messages have a timestamp that is not an integer or data that is not a blob; "
                    "skipped"] * 2  # rows 1 and 2: the first odometry and the first thrust message
    assert len(rec.tables["state"]) + len(rec.tables["thrust"]) == 78


def test_sqlite_topic_cells_of_the_wrong_type_are_reported(sqlite_bag):
    db = next(sqlite_bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("UPDATE topics SET name = X'00ff' WHERE name = '/thrusters'")
    src = open_raw(sqlite_bag)
    assert [c.topic for c in src.channels] == ["/vessel/odom"]
    assert any("has cells of the wrong type (id must be an integer; name, type and serialization format non-empty "
               "text); its messages are skipped" in f.detail for f in src.findings)


def test_sqlite_text_that_is_not_utf8_is_read(sqlite_bag):
    """A damaged definition text (invalid UTF-8, a newline) neither fails the file nor breaks the message line."""
    db = next(sqlite_bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("UPDATE message_definitions SET encoded_message_definition = CAST(X'ff0a41' AS TEXT)")
    src = open_raw(sqlite_bag)
    assert {c.topic: c.count for c in src.channels} == {"/thrusters": 40, "/vessel/odom": 40}


@pytest.mark.parametrize("value", ["7", "'file.db3'", "[1, 2]"])
def test_metadata_file_list_of_the_wrong_type(sqlite_bag, value):
    meta = sqlite_bag / "metadata.yaml"
    text = meta.read_text().splitlines()
    i = next(i for i, line in enumerate(text) if "relative_file_paths" in line)
    j = i + 1
    while j < len(text) and text[j].lstrip().startswith("- "):
        j += 1
    text[i:j] = [text[i].split(":")[0] + f": {value}"]
    meta.write_text("\n".join(text) + "\n")
    if value == "'file.db3'":  # one name, not a list
        with pytest.raises(RecordingError, match="relative_file_paths must be a list of file names, got 'file.db3'"):
            open_raw(sqlite_bag)
    else:
        with pytest.raises(RecordingError, match="relative_file_paths must be a list of file names"):
            open_raw(sqlite_bag)


def test_storage_file_that_is_a_directory(sqlite_bag):
    db = next(sqlite_bag.glob("*.db3"))
    db.unlink()
    db.mkdir()
    with pytest.raises(RecordingError, match="rosbag2 recording without any .db3 storage file"):
        open_raw(sqlite_bag)


@pytest.mark.parametrize(("line", "message"), [
    ("scale = " + "1" * 400, r"the integer at thrust\.scale has 400 digits; integers must fit in 64 bits"),
    ("scale = nan", r"the number at thrust\.scale is nan; only finite numbers are allowed"),
    ("offset = [0, 0, 1e308, 0]", r"\[thrust\] offset must be a finite number within ±1e\+09, got 1e\+308"),
    ("pwm = [[1000, 0], [2000, nan]]", r"the number at thrust\.pwm\[1\]\[1\] is nan"),
    ("pwm = [[1000, 0], [inf, 1]]", r"the number at thrust\.pwm\[1\]\[0\] is inf"),
    ("pwm = [[1000, 0], [2000, 1e308]]", r"\[thrust\] pwm force must be a finite number"),
    ("fields = 1", r"\[thrust\] fields must be a table of names to field paths \(strings\), got 1"),
    ("channels = [0, 1, 2, " + "9" * 400 + "]", r"the integer at thrust\.channels\[3\] has 400 digits"),
    ("scale = true", r"\[thrust\] scale must be a number or a list of 4 numbers"),
])
def test_mapping_numbers_and_types_are_checked(tmp_path, line, message):
    path = tmp_path / "mapping.toml"
    path.write_text(f'[thrust]\ntopic = "/thrusters"\n{line}\n')
    with pytest.raises(ConfigError, match=message):
        load_mapping(path)


def test_yaw_offset_of_400_digits(tmp_path):
    path = tmp_path / "mapping.toml"
    path.write_text('[odom]\ntopic = "/o"\nyaw_offset_deg = ' + "1" * 400 + "\n")
    with pytest.raises(ConfigError, match=r"the integer at odom\.yaw_offset_deg has 400 "
                                          "digits"):
        load_mapping(path)


_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                       lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner,
                                                                                     max_size=4), max_leaves=12)
_role = st.dictionaries(st.sampled_from(["topic", "frame", "time", "fields", "channels", "scale", "offset", "pwm",
                                         "field", "position", "velocity", "yaw_offset_deg", "unit"]), _values,
                        max_size=5)


@settings(max_examples=300, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(["odom", "thrust", "heading", "frame", "time", "bogus"]),
                       _role | _values, max_size=3))
@example({"odom": {"topic": "x", "fields": {"\n": "a"}}})       # a key that is a newline: quoted in the message
@example({"thrust": {"topic": "x", "channels": ["\x1b[2J"]}})    # a value with an escape sequence
def test_mapping_dicts_of_any_shape_raise_only_config_errors(data):
    """Any parsed-TOML-like dict either builds a mapping whose numbers are finite, or raises a one-line ConfigError."""
    try:
        m = TopicMapping.from_dict(data)
    except ConfigError as err:
        assert str(err) and "\n" not in str(err)
        return
    for spec in m.roles.values():
        assert all(math.isfinite(v) for v in spec.scale + spec.offset)
        assert isinstance(spec.topic, str)


# -- silent wrong results ---------------------------------------------------------------------------------------

def test_short_ros1_index_count_is_detected_and_read_past(tmp_path):
    from bags import write_ros1

    path = write_ros1(tmp_path / "short.bag", fz._streams(default_store("ros1")))
    data = bytearray(path.read_bytes())
    at = data.find(b"\x0a\x00\x00\x00count=") + 10  # the first index data record's count
    n = int.from_bytes(data[at:at + 4], "little")
    data[at:at + 4] = (n - 3).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    report = inspect_recording(path)
    assert {t["name"]: t["count"] for t in report["topics"]} == {"/thrusters": 40, "/vessel/odom": 40}
    assert report["message_count"] == 80
    assert any("its index lists 77 messages, its chunk info 80, its records hold 80; read from the records" in d
               for d in _findings(report, "index_mismatch"))


def test_inspect_summary_agrees_with_the_topics_when_the_index_is_forged(tmp_path):
    """A forged MCAP statistics/index count: the summary line is the sum of the per-topic rows."""
    from bags import write_mcap

    path = write_mcap(tmp_path / "x.mcap", fz._streams(default_store("cdr")), compression="")
    data = bytearray(path.read_bytes())
    src = open_raw(path)
    assert src.message_count == 80
    # forge every chunk-index / statistics message count of 40 into 4000
    data = data.replace((40).to_bytes(8, "little"), (4000).to_bytes(8, "little"))
    path.write_bytes(bytes(data))
    report = inspect_recording(path)
    assert report["message_count"] == sum(t["count"] for t in report["topics"])


def test_nonfinite_and_absurd_samples_are_findings_not_data(tmp_path):
    from bags import float32_array, odometry, write_mcap

    store, t0, dt = default_store("cdr"), 10**18, 10**8
    xs = [math.nan if i in (5, 6) else 1e308 if i == 7 else 0.5 * i for i in range(40)]
    odom = [(t0 + i * dt, odometry(store, t0 + i * dt, x)) for i, x in enumerate(xs)]
    thrust = [(t0 + i * dt + 3, float32_array(store, [math.inf if i == 9 else 1.0, 1.0, 1.0, 1.0])) for i in range(40)]
    path = write_mcap(tmp_path / "nan.mcap", [("/o", "nav_msgs/msg/Odometry", odom),
                                              ("/t", "std_msgs/msg/Float32MultiArray", thrust)])
    rec = open_recording(path, {"odom": "/o", "thrust": "/t"})
    for role in ("state", "thrust"):
        vals = rec.tables[role].to_numpy(float)
        assert not np.isinf(vals).any() and np.nanmax(np.abs(vals)) < 1e12
    details = [f.detail for f in rec.findings if f.kind == "nonfinite" and f.topic is None]
    assert any(d.startswith("state: 3 of 40 samples hold NaN/Inf or values beyond 1e+12") for d in details)
    assert any(d.startswith("thrust: 1 of 40 samples hold NaN/Inf") for d in details)


def test_sequence_of_empty_messages_with_a_huge_count(tmp_path):
    """2**32 - 1 empty ROS1 messages fit in four bytes: refused by type, not looped over for hours."""
    path = fz.empty_sequence_mcap(tmp_path / "empty.mcap")
    details = _findings(inspect_recording(path), "undecodable")
    assert any("a sequence of empty messages (items[]) whose length cannot be checked; not decoded" in d
               for d in details)


@pytest.mark.parametrize(("payload", "kind", "detail"), [
    (b"[" * 100_000 + b"]" * 100_000, "undecodable", "JSON nested too deep"),
    (b'{"x": ' + b"1" * 400 + b"}", "nonfinite", "5 of 5 messages hold NaN/Inf (x)"),
])
def test_hostile_json_messages(tmp_path, payload, kind, detail):
    details = _findings(inspect_recording(fz.json_mcap(tmp_path / "j.mcap", payload)), kind)
    assert any(detail in d for d in details)


def test_zero_padding_after_a_ros1_bag_costs_no_memory(tmp_path):
    """64 MiB of zeros after a closed bag: the index is read as usual, the zeros are not walked as records."""
    import tracemalloc

    from bags import write_ros1

    path = write_ros1(tmp_path / "p.bag", fz._streams(default_store("ros1")))
    clean = inspect_recording(path)["findings"]
    fz.padded(path, 64 << 20)
    tracemalloc.start()
    try:
        report = inspect_recording(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert report["message_count"] == 80 and report["findings"] == clean
    assert peak < 16 << 20  # bytes allocated: far below the 64 MiB of padding


def test_time_reversed_recording_is_an_error_finding(tmp_path):
    from bags import float32_array, odometry, write_mcap

    store, t0, dt, n = default_store("cdr"), 10**18, 10**8, 40
    odom = [(t0 + i * dt, odometry(store, t0 + (n - i) * dt, 0.5 * i)) for i in range(n)]  # header clock backwards
    thrust = [(t0 + i * dt + 3, float32_array(store, [1.0] * 4)) for i in range(n)]
    path = write_mcap(tmp_path / "rev.mcap", [("/o", "nav_msgs/msg/Odometry", odom),
                                              ("/t", "std_msgs/msg/Float32MultiArray", thrust)])
    rec = open_recording(path, {"odom": "/o", "thrust": "/t"})
    reversed_ = [f for f in rec.findings if f.kind == "time-reversed"]
    assert [(f.severity, f.topic) for f in reversed_] == [("error", "/o")]
    assert reversed_[0].detail.startswith("39 of 39 header stamps go backwards in log-time order")


@pytest.mark.parametrize("offset", [2**63, 2**64 - 1])
def test_mcap_summary_offsets_beyond_the_file(tmp_path, offset):
    """A footer pointing 2**63 bytes in: the data section is read instead, with a finding."""
    import struct

    from bags import write_mcap

    path = write_mcap(tmp_path / "o.mcap", fz._streams(default_store("cdr")), compression="")
    data = bytearray(path.read_bytes())
    struct.pack_into("<Q", data, len(data) - 8 - 20, offset)  # the footer's summary_start
    path.write_bytes(bytes(data))
    report = inspect_recording(path)
    assert {t["name"]: t["count"] for t in report["topics"]} == {"/thrusters": 40, "/vessel/odom": 40}
    assert _findings(report, "corrupt_record")


@pytest.mark.parametrize("offset", [2**63, 2**64 - 1, 0])
def test_ros1_chunk_offsets_beyond_the_file(tmp_path, offset):
    """A chunk info pointing 2**63 bytes in (or to byte 0): the index is distrusted and the chunks walked."""
    import struct

    from bags import write_ros1

    path = write_ros1(tmp_path / "o.bag", fz._streams(default_store("ros1")))
    data = bytearray(path.read_bytes())
    at = data.rfind(b"\x12\x00\x00\x00chunk_pos=") + 14
    struct.pack_into("<Q", data, at, offset)
    path.write_bytes(bytes(data))
    report = inspect_recording(path)
    assert {t["name"]: t["count"] for t in report["topics"]} == {"/thrusters": 40, "/vessel/odom": 40}
    assert any(f"a chunk info points to byte {offset}, past the end of the file" in d
               for d in _findings(report, "corrupt_record"))


def _planted_case(i: int, seed: int, base: Path) -> fz.Outcome:
    """Stands in for ``run_case`` in the (forked) workers: case 1 kills its worker, case 3 spins."""
    if i == 1:
        os.kill(os.getpid(), 9)
    if i == 3:
        while True:
            pass
    return fz.Outcome(i, f"planted{i}", "ok", detail=str(os.getpid()))


def test_fuzz_pool_replaces_a_dead_or_spinning_worker_and_runs_every_case(tmp_path, monkeypatch):
    """The long-lived workers: a worker killed mid-case and one spinning past the CPU limit are each reported
    as a failure of that case and replaced; every other case is answered, several by one worker."""
    monkeypatch.setattr(fz, "run_case", _planted_case)  # the workers are forked here, so they inherit the plant
    seen: list[fz.Outcome] = []
    fz.Pool(2, 0, tmp_path, [], fz.MEMORY_CAP, start_method="fork").run(range(8), 2.0, seen.append)
    by_case = {o.case: o for o in seen}
    assert sorted(by_case) == list(range(8)) and len(seen) == 8
    assert by_case[1].status == "fail" and by_case[1].klass == "worker died (exit -9)"
    assert by_case[3].status == "fail" and by_case[3].klass == "timeout"
    ok = [o for o in seen if o.status == "ok"]
    assert len(ok) == 6 and len({o.detail for o in ok}) < 6  # some worker ran more than one case
