"""fieldkit.recording.arrays gives NumPy's values bit for bit (it exists to keep numpy.ma off `fieldkit import`)."""

import numpy as np
import pytest

from fieldkit.recording.arrays import distinct, distinct_rows, median, percentile


def _arrays():
    rng = np.random.default_rng(20)
    for n in (1, 2, 3, 4, 5, 10, 11, 100, 101, 1000):
        yield rng.normal(size=n)
        yield rng.integers(-5, 5, n).astype(float)  # ties
        yield np.round(rng.normal(size=n) * 1e9) * 1e-9 + 1.7e9  # large offsets, as log times in seconds
    yield np.array([1.0, np.inf, 3.0, -np.inf])
    yield np.array([np.inf, np.inf, 1.0])
    yield np.array([0.0, -0.0, 0.0])


def _same(a, b):
    return (np.isnan(a) and np.isnan(b)) or (a == b and np.signbit(a) == np.signbit(b))


@pytest.mark.parametrize("q", [0, 10, 50, 90, 99.5, 100, 33.3])
def test_percentile_is_numpys_percentile(q):
    for a in _arrays():
        got, want = percentile(a, q), np.percentile(a, q)
        assert _same(float(got), float(want)), (a, q, got, want)
        assert type(got) is type(want)


def test_median_is_numpys_median():
    for a in _arrays():
        assert _same(float(median(a)), float(np.median(a))), a
    for ints in (np.array([3, 1, 2]), np.array([10**18, 10**18 + 3]), np.array([5, -7, 2, 9])):
        assert median(ints) == np.median(ints) and type(median(ints)) is type(np.median(ints))


def test_nan_anywhere_gives_nan_as_numpy_does():
    a = np.array([1.0, 2.0, np.nan, 4.0, 5.0])
    assert np.isnan(median(a)) and np.isnan(np.median(a))
    assert np.isnan(percentile(a, 90)) and np.isnan(np.percentile(a, 90))
    with pytest.warns(RuntimeWarning):
        assert np.isnan(np.median(np.zeros(0)))
    assert np.isnan(median(np.zeros(0)))


def test_distinct_is_numpys_unique():
    rng = np.random.default_rng(3)
    for a in (rng.integers(0, 7, 50), rng.integers(0, 10**12, 9), np.zeros(0, np.int64), np.array([4]),
              rng.integers(0, 3, (4, 5))):
        np.testing.assert_array_equal(distinct(a), np.unique(a))
    s, c = rng.integers(0, 4, 40), rng.integers(0, 3, 40)
    np.testing.assert_array_equal(distinct_rows(s, c), np.unique(np.stack([s, c], axis=1), axis=0))
    assert distinct_rows(np.zeros(0, np.int64), np.zeros(0, np.int64)).shape == (0, 2)


def test_payload_rows_of_one_buffer_copy_each_message_whole():
    """Payloads.rows over one buffer (one element per byte offset): every message, the last one ending at the
    buffer's last byte, read-only input, and no message at all."""
    from fieldkit.io.readers.payloads import Payloads

    rng = np.random.default_rng(5)
    buf = rng.integers(0, 256, 1000, dtype=np.uint8).tobytes()  # bytes: read-only
    offsets = np.array([0, 1, 500, 7, 1000 - 24])
    p = Payloads.spans(buf, offsets, np.full(5, 24))
    m = p.rows(np.arange(5), 24)
    assert m.shape == (5, 24) and m.dtype == np.uint8
    assert [bytes(r) for r in m] == [buf[o:o + 24] for o in offsets]
    assert [bytes(r) for r in p.rows(np.array([4, 0]), 24)] == [buf[976:], buf[:24]]
    assert p.rows(np.zeros(0, np.int64), 24).shape == (0, 24)
