"""``decode_valid(raw, views=True)``: the columns ``fieldkit import`` reads without a copy of every field (issue 20).

The bulk decoder can hand a numeric field that sits at the same place in every message as a read-only
strided view of the messages' byte matrix. These tests decode real recordings (rosbags' writers, CDR
and ROS1) both ways and check every column is equal, that the views are views (no copy, read-only),
that a big-endian CDR payload and a topic of several lengths still decode right, and that the import's
tables are the same whichever way its topics are decoded.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from bags import float32_array, odom_stream, write_mcap, write_ros1

from fieldkit.io.decode.topic import decode_valid
from fieldkit.io.readers.raw import open_raw
from fieldkit.io.readers.typestores import default_store

N = 200


def _bag(tmp_path, fmt: str):
    store = default_store("ros1" if fmt == "ros1" else "cdr")
    thrust = [(10**18 + i * 10**8 + 5, float32_array(store, [i, -i, 0.5 * i, 1.0 + (i % 3)])) for i in range(N)]
    streams = [odom_stream(store, n=N, frames=("map", "odom_frame")),  # two frame ids: two payload lengths
               ("/vessel/thrusters", "std_msgs/msg/Float32MultiArray", thrust)]
    if fmt == "ros1":
        return write_ros1(tmp_path / "run.bag", streams)
    return write_mcap(tmp_path / "run.mcap", streams, compression="")


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_views_hold_the_values_of_the_copies(tmp_path, fmt):
    raw = open_raw(_bag(tmp_path, fmt)).read(["/vessel/odom", "/vessel/thrusters"])
    for topic, rt in raw.items():
        copied = decode_valid(rt).columns
        viewed = decode_valid(rt, views=True).columns
        assert copied.keys() == viewed.keys()
        for name, col in copied.items():
            np.testing.assert_array_equal(viewed[name], col, err_msg=f"{topic} {name}")
    odom = decode_valid(raw["/vessel/odom"], views=True).columns
    np.testing.assert_array_equal(odom["pose.pose.position.x"], 0.5 * np.arange(N))
    np.testing.assert_array_equal(odom["twist.covariance"], np.repeat(0.5 * np.arange(N)[:, None], 36, axis=1))


def test_a_uniform_topic_is_read_only_views_of_its_payload_matrix(tmp_path):
    store = default_store("cdr")
    path = write_mcap(tmp_path / "one.mcap", [odom_stream(store, n=N)], compression="")
    rt = open_raw(path).read(["/vessel/odom"])["/vessel/odom"]
    cols = decode_valid(rt, views=True).columns
    cov = cols["pose.covariance"]
    assert cov.shape == (N, 36) and not cov.flags.owndata and not cov.flags.writeable
    assert cov.strides[0] == len(rt.payloads[0])  # one row per message of the byte matrix
    with pytest.raises(ValueError, match="read-only"):
        cov[0, 0] = 1.0
    assert decode_valid(rt).columns["pose.covariance"].flags.writeable  # the default: copies, as before


def test_big_endian_cdr_is_decoded_by_copy(tmp_path):
    store = default_store("cdr")
    path = write_mcap(tmp_path / "be.mcap", [odom_stream(store, n=20)], compression="")
    rt = open_raw(path).read(["/vessel/odom"])["/vessel/odom"]
    little = decode_valid(rt).columns
    big_payloads = []
    for p in rt.payloads:
        msg = store.deserialize_cdr(bytes(p), "nav_msgs/msg/Odometry")
        big_payloads.append(bytes(store.serialize_cdr(msg, "nav_msgs/msg/Odometry", little_endian=False)))
    be = replace(rt, payloads=big_payloads)
    got = decode_valid(be, views=True).columns
    for name, col in little.items():
        np.testing.assert_array_equal(got[name], col, err_msg=name)
    assert got["pose.covariance"].flags.writeable  # not the machine's byte order: converted, so a copy


def test_the_import_tables_do_not_depend_on_views(tmp_path, monkeypatch):
    import fieldkit.io.decode.topic as topic
    from fieldkit.io.importer import read_tables

    path = _bag(tmp_path, "mcap")
    with_views = read_tables(path)
    real = topic.decode_valid
    monkeypatch.setattr(topic, "decode_valid", lambda raw, views=False: real(raw))  # every column a copy
    copies = read_tables(path)
    assert with_views.tables.keys() == copies.tables.keys()
    for name, table in copies.tables.items():
        mine = with_views.tables[name]
        np.testing.assert_array_equal(mine.t_s, table.t_s)
        assert mine.columns == table.columns
        for col, values in table.data.items():
            np.testing.assert_array_equal(mine.data[col], values, err_msg=f"{name}.{col}")
            # no table keeps a view of the payloads: its columns are the user's to change, and free the bytes
            assert not isinstance(mine.data[col], np.ndarray) or mine.data[col].flags.writeable, f"{name}.{col}"
