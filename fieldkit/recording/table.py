"""A recording's table as plain arrays (:class:`Columns`), and its parquet file written without pandas.

:class:`~fieldkit.recording.recording.Recording` hands out pandas DataFrames,
which is what a user of the library asks for. The ``fieldkit import``
command does not need them: it builds every role table as NumPy columns,
aligns them and writes them. :func:`write_parquet` writes a :class:`Columns`
with pyarrow alone, as the same file ``DataFrame.to_parquet`` writes for the
DataFrame :meth:`Columns.to_frame` gives (the same schema, the same pandas
metadata, so pandas reads back that DataFrame; tests/test_import_tables.py
compares the bytes). Where pandas would write something this module does not
reproduce (a column of mixed objects, pandas < 3), it hands over to pandas.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Columns", "write_parquet"]


@dataclass(frozen=True)
class Columns:
    """One table: sample times ``t_s`` [s] and named columns of the same length (a DataFrame's parts).

    Attributes:
        t_s: Sample times, the table's index.
        data: Column name -> values (NumPy arrays or sequences), in column order.
    """

    t_s: np.ndarray
    data: Mapping[str, Any]

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self.data)

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def empty(self) -> bool:
        """No rows or no columns (as ``DataFrame.empty``)."""
        return len(self.t_s) == 0 or not self.data

    def __contains__(self, name: object) -> bool:
        return name in self.data

    def floats(self, *names: str) -> np.ndarray:
        """The columns ``names`` as an ``(n, len(names))`` float array."""
        if not names:
            return np.empty((len(self), 0))
        return np.column_stack([np.asarray(self.data[c], dtype=float) for c in names])

    def normalized(self) -> Columns:
        """Float times, rows in time order (a stable sort, only when out of order): what a Recording stores."""
        t = np.asarray(self.t_s, dtype=float)
        if len(t) > 1 and not bool(np.all(t[1:] >= t[:-1])):
            order = np.argsort(t, kind="stable")
            return Columns(t[order], {k: _take(v, order) for k, v in self.data.items()})
        return self if t is self.t_s else Columns(t, self.data)

    def to_frame(self) -> pd.DataFrame:
        """The DataFrame of this table (index ``t_s``)."""
        import pandas as pd

        return pd.DataFrame(dict(self.data), index=pd.Index(self.t_s, name="t_s"))

    @classmethod
    def from_frame(cls, df: pd.DataFrame) -> Columns:
        """The columns of a DataFrame indexed by time."""
        return cls(df.index.to_numpy(dtype=float), {c: df[c].to_numpy() for c in df.columns})


def _take(values: Any, order: np.ndarray) -> Any:
    if isinstance(values, np.ndarray):
        return values[order]
    return [values[i] for i in order.tolist()]


def _pandas_version() -> str:
    """The installed pandas' version, read from its ``dist-info`` folder ("" when there is none).

    What ``importlib.metadata.version`` finds, at a fraction of its import time (it loads the email parser).
    """
    import os
    import sys

    for entry in sys.path:
        if not os.path.isdir(os.path.join(entry or ".", "pandas")):
            continue
        for name in os.listdir(entry or "."):
            if name.startswith("pandas-") and name.endswith(".dist-info"):
                return name[len("pandas-"):-len(".dist-info")]
    return ""


def _arrow(values: np.ndarray) -> Any:
    """A 1-D numeric or bool NumPy array as an arrow array, built from its buffers.

    ``pyarrow.array`` asks pandas whether the object is one of its types, which imports pandas.
    """
    import pyarrow as pa  # type: ignore[import-untyped]

    arr = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("="))
    if arr.dtype.kind == "b":
        data = pa.py_buffer(np.packbits(arr, bitorder="little").tobytes())
        return pa.Array.from_buffers(pa.bool_(), len(arr), [None, data])
    nan = np.isnan(arr) if arr.dtype.kind == "f" else None
    if nan is not None and nan.any():  # NaN is a null, as pandas hands floats to arrow (``from_pandas``)
        valid = pa.py_buffer(np.packbits(~nan, bitorder="little").tobytes())
        return pa.Array.from_buffers(pa.from_numpy_dtype(arr.dtype), len(arr), [valid, pa.py_buffer(arr)],
                                     null_count=int(nan.sum()))
    return pa.Array.from_buffers(pa.from_numpy_dtype(arr.dtype), len(arr), [None, pa.py_buffer(arr)])


def _strings(items: list[str | None]) -> Any:
    """Strings (None for a missing one) as an arrow ``large_string`` array, built from its buffers."""
    import pyarrow as pa

    raw = [b"" if v is None else v.encode("utf-8") for v in items]
    offsets = np.zeros(len(raw) + 1, np.int64)
    np.cumsum([len(b) for b in raw], out=offsets[1:])
    nulls = np.array([v is None for v in items], bool)
    valid = pa.py_buffer(np.packbits(~nulls, bitorder="little").tobytes()) if nulls.any() else None
    return pa.Array.from_buffers(pa.large_string(), len(raw), [valid, pa.py_buffer(offsets), pa.py_buffer(b"".join(raw))],
                                 null_count=int(nulls.sum()))


def _field(name: str, values: Any) -> tuple[Any, dict[str, Any]] | None:
    """The arrow array of one column and its entry in the pandas metadata, or None where pandas must write it."""
    arr = values if isinstance(values, np.ndarray) else None
    if arr is not None and arr.dtype.kind in "biuf" and arr.ndim == 1:
        kind = arr.dtype.name
        return _arrow(arr), {"name": name, "field_name": name, "pandas_type": kind, "numpy_type": kind,
                             "metadata": None}
    items = list(values)
    if not all(v is None or isinstance(v, str) for v in items) or all(v is None for v in items):
        return None
    return _strings(items), {"name": name, "field_name": name, "pandas_type": "object", "numpy_type": "str",
                             "metadata": None}


def write_parquet(table: Columns, path: str | Path) -> None:
    """Write ``table`` to ``path`` as ``table.to_frame().to_parquet(path)`` would, float columns without dictionary.

    The file is written in place: callers go through :func:`fieldkit.atomic.store.atomic_target`.
    """
    fields = [_field(str(c), v) if isinstance(c, str) else None for c, v in table.data.items()]
    pandas_version = _pandas_version()
    if not pandas_version.startswith("3.") or any(f is None for f in fields) or "t_s" in table.data:
        df = table.to_frame()
        df.to_parquet(path, use_dictionary=[str(c) for c in df.columns if df[c].dtype.kind != "f"])
        return
    import pyarrow as pa

    t = np.asarray(table.t_s, dtype=float)
    arrays = [f[0] for f in fields if f is not None] + [_arrow(t)]
    meta = [f[1] for f in fields if f is not None] + [
        {"name": "t_s", "field_name": "t_s", "pandas_type": "float64", "numpy_type": "float64", "metadata": None}]
    pandas_meta = {"index_columns": ["t_s"],
                   "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "str",
                                       "metadata": {"encoding": "UTF-8"}}],
                   "columns": meta, "attributes": {},
                   "creator": {"library": "pyarrow", "version": pa.__version__},
                   "pandas_version": pandas_version}
    names = [*map(str, table.data), "t_s"]
    out = pa.Table.from_arrays(arrays, names=names, metadata={b"pandas": json.dumps(pandas_meta).encode()})
    plain = [n for n, m in zip(names[:-1], meta) if m["numpy_type"] not in ("float64", "float32", "float16")]
    if not _write_table(out, path, plain):
        import pyarrow.parquet as pq  # type: ignore[import-untyped]

        pq.write_table(out, path, compression="snappy", use_dictionary=plain)


#: ``pyarrow.parquet.write_table``'s defaults (pyarrow 26), passed to the compiled writer it wraps
_WRITER = {"version": "2.6", "compression": "snappy", "write_statistics": True, "use_deprecated_int96_timestamps": False,
           "writer_engine_version": "V2", "data_page_version": "1.0", "use_compliant_nested_type": True,
           "store_schema": True}


def _write_table(table: Any, path: str | Path, plain: list[str]) -> bool:
    """Write ``table`` as ``pyarrow.parquet.write_table(table, path, compression="snappy", use_dictionary=plain)``
    does, through the compiled writer that function wraps; False (nothing written) where it is not there.

    ``pyarrow.parquet`` imports pyarrow's file-system layer (S3, GCS, HDFS bindings) to open a local path,
    a third of pyarrow's import time; the writer itself needs none of it. tests/test_import_tables.py
    checks the bytes are those of ``DataFrame.to_parquet``.
    """
    import pyarrow as pa

    try:
        from pyarrow._parquet import ParquetWriter  # type: ignore[import-untyped]
    except ImportError:
        return False
    with pa.OSFile(str(path), "wb") as sink:
        try:
            writer = ParquetWriter(sink, table.schema, use_dictionary=plain, **_WRITER)
        except (TypeError, ValueError):  # another pyarrow's writer arguments: the public function writes it
            return False
        writer.write_table(table, row_group_size=None)
        writer.close()
    return True
