"""The catalog file: one DuckDB database (``trials.duckdb``) with a row per run, added in parallel, read-only queries.

Tables:

- ``runs``: one row per distinct recording content (see :data:`COLUMNS`): the
  content hash (``run_id`` is its first 16 hex digits), where it came from, its
  ``version`` (1, 2, ... for successive contents of one source path) and whether
  it is the ``latest`` of its source, when and how long it ran, vessel,
  controller, findings by severity, the tracking metrics over the whole run and
  over the paper's field window t ≥ 15 s with the windows spelled out, the
  water (disturbance force RMS, current speed), the identified parameters with
  95 % intervals, the paths of its parquet tables, and ``error`` for a run
  that could not be read;
- ``findings``: every audit finding of every run;
- ``samples`` (a view): every run's ``aligned.parquet`` through ``read_parquet``,
  with its ``run_id``.

Writes are transactional: each run's row and findings go in in one
transaction, committed as soon as the run is measured, so an interrupted
``add`` leaves a readable catalog holding the runs finished so far, and the
next ``add`` of the same paths measures only the rest (a run is skipped when
its content hash is in the catalog). The parquet tables of the runs live in
``<catalog>.runs/<run_id>/`` (a ``fieldkit import`` folder) next to the file;
an import folder given as input is used where it is.

User SQL (``query``, ``campaign --where``) runs on a read-only connection with
DuckDB's file access limited to the runs' folders and its configuration locked,
and must be one ``SELECT`` (or ``EXPLAIN``): ``DROP``, ``ATTACH``, ``COPY ... TO``,
``SET``, ``INSTALL`` ... are refused with one line.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from fieldkit.catalog.measure import PARAMS, RunTask, content_hash, is_import_dir, measure_run
from fieldkit.errors import FieldkitError

__all__ = ["CatalogError", "AddSummary", "COLUMNS", "add_runs", "list_runs", "query", "read_only", "runs_dir",
           "check_select", "create_schema", "run_folder"]


class CatalogError(FieldkitError):
    """A catalog that cannot be opened or written, or SQL that is refused."""


_PARAM_COLUMNS = [(f"{p}{s}", "DOUBLE") for p in PARAMS for s in ("", "_lo", "_hi", "_std")]
#: The columns of ``runs`` (name, DuckDB type), in order.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("run_id", "VARCHAR"), ("content_hash", "VARCHAR"), ("source_path", "VARCHAR"), ("version", "INTEGER"),
    ("latest", "BOOLEAN"), ("added_utc", "TIMESTAMPTZ"), ("measure_version", "INTEGER"), ("format", "VARCHAR"),
    ("start_utc", "TIMESTAMPTZ"), ("duration_s", "DOUBLE"), ("vessel", "VARCHAR"), ("controller", "VARCHAR"),
    ("controller_source", "VARCHAR"), ("findings_error", "INTEGER"), ("findings_warning", "INTEGER"),
    ("findings_info", "INTEGER"), ("has_thrust", "BOOLEAN"),
    ("mae_m", "DOUBLE"), ("effort_n", "DOUBLE"), ("rmse_m", "DOUBLE"), ("samples", "INTEGER"), ("window_all", "VARCHAR"),
    ("mae_field_m", "DOUBLE"), ("effort_field_n", "DOUBLE"), ("rmse_field_m", "DOUBLE"), ("samples_field", "INTEGER"),
    ("window_field", "VARCHAR"), ("disturbance_rms_n", "DOUBLE"), ("disturbance_method", "VARCHAR"),
    ("current_speed_mps", "DOUBLE"), ("identified", "BOOLEAN"), ("ident_note", "VARCHAR"), *_PARAM_COLUMNS,
    ("import_dir", "VARCHAR"), ("aligned_path", "VARCHAR"), ("state_path", "VARCHAR"), ("thrust_path", "VARCHAR"),
    ("reference_path", "VARCHAR"), ("notes", "VARCHAR"), ("error", "VARCHAR"),
)
_NAMES = tuple(n for n, _ in COLUMNS)
#: Statement types user SQL may be.
_ALLOWED = ("SELECT", "EXPLAIN")


def runs_dir(catalog: Path) -> Path:
    """Where the runs' parquet tables go: ``trials.duckdb`` -> ``trials.runs/``."""
    return catalog.with_name(catalog.stem + ".runs")


def create_schema(con: Any) -> None:
    cols = ", ".join(f"{n} {t}" for n, t in COLUMNS)
    con.execute(f"CREATE TABLE IF NOT EXISTS runs ({cols}, PRIMARY KEY (content_hash))")
    con.execute("CREATE TABLE IF NOT EXISTS findings (run_id VARCHAR, severity VARCHAR, kind VARCHAR, topic VARCHAR, "
                "detail VARCHAR)")


def _connect(path: Path, read_only: bool = False, config: dict[str, Any] | None = None) -> Any:
    import duckdb

    try:
        return duckdb.connect(str(path), read_only=read_only, config=config or {})
    except duckdb.Error as err:
        raise CatalogError(f"cannot open the catalog {path}: {_one_line(err)}") from None


def _absolute(catalog: Path, rel: str | None) -> str | None:
    if rel is None:
        return None
    p = Path(rel)
    return str(p if p.is_absolute() else (catalog.resolve().parent / p).resolve())


def run_folder(catalog: Path, import_dir: str | None) -> Path | None:
    """The absolute import folder of a row's ``import_dir`` (stored relative to the catalog's folder)."""
    full = _absolute(Path(catalog), import_dir)
    return Path(full) if full is not None else None


def _samples_sql(rows: Sequence[tuple[str, str]], catalog: Path, absolute: bool) -> str | None:
    """The ``samples`` query over ``rows`` (run_id, aligned_path as stored): absolute paths resolved from where the
    catalog is now, or the stored paths (relative to the catalog's folder) for the view kept in the file."""
    if not rows:
        return None
    files = [(_absolute(catalog, p) if absolute else p) or "" for _, p in rows]
    # read_parquet reports each file's resolved path: a stored relative path is matched as its tail
    cases = " ".join((f"WHEN filename = {_quote(f)}" if Path(f).is_absolute() else
                      f"WHEN ends_with(filename, {_quote('/' + f)})") + f" THEN {_quote(r)}"
                     for (r, _), f in zip(rows, files))
    listing = ", ".join(_quote(f) for f in files)
    return (f"SELECT CASE {cases} END AS run_id, * EXCLUDE (filename) "
            f"FROM read_parquet([{listing}], filename = true, union_by_name = true)")


def _samples_rows(con: Any) -> list[tuple[str, str]]:
    return con.execute("SELECT run_id, aligned_path FROM runs WHERE latest AND aligned_path IS NOT NULL "
                       "ORDER BY run_id").fetchall()


def _refresh_samples(con: Any, catalog: Path) -> None:
    """(Re)create the ``samples`` view kept in the file, over every latest run's aligned table.

    Its paths are stored relative to the catalog's folder (as the rows' paths), so the view still works when the
    folder is moved: DuckDB resolves them against ``file_search_path``, which :func:`read_only` sets to the
    catalog's folder (from the DuckDB shell: ``SET file_search_path = '<folder>'``, or start it in that folder).
    """
    con.execute("DROP VIEW IF EXISTS samples")
    sql = _samples_sql(_samples_rows(con), catalog, absolute=False)
    if sql is not None:
        con.execute(f"SET file_search_path = {_quote(str(catalog.resolve().parent))}")
        con.execute(f"CREATE VIEW samples AS {sql}")


def _quote(text: str | None) -> str:
    return "NULL" if text is None else "'" + str(text).replace("'", "''") + "'"


@dataclass(frozen=True)
class AddSummary:
    """What :func:`add_runs` did."""

    added: tuple[str, ...]        # run ids measured and written
    skipped: tuple[str, ...]      # sources whose content was in the catalog already
    failed: tuple[str, ...]       # run ids written with an error
    executor: str


def _tasks(paths: Sequence[str | Path], catalog: Path, controller: str | None, have: set[str],
           on_new: Callable[[], None]) -> list[RunTask]:
    """The distinct recordings of ``paths`` (by content hash); ``on_new`` is called at each one not in ``have``
    (the catalog's hashes) as soon as it is hashed."""
    seen: dict[str, RunTask] = {}
    for p in paths:
        path = Path(p)
        h = content_hash(path)
        if h not in seen:
            if h not in have:
                on_new()
            seen[h] = RunTask(str(path.resolve()), h, str(runs_dir(catalog).resolve()), controller)
    return list(seen.values())


class _Workers:
    """The executor of an add, started in a thread at the first new recording together with its workers' imports
    (:func:`~fieldkit.catalog.measure.warm_up`), so that they overlap with the hashing of the rest here."""

    def __init__(self, workers: int | None, scheduler: str | None) -> None:
        self._args = (workers, scheduler)
        self._thread: Any = None
        self._ex: Any = None
        self._error: BaseException | None = None

    def start(self) -> None:
        import threading

        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="catalog-workers", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        from fieldkit.catalog.measure import warm_up
        from fieldkit.study.executor import make_executor

        try:
            self._ex = make_executor(*self._args)
            for _ in self._ex.map_unordered(warm_up, range(self._ex.workers)):
                pass
        except BaseException as err:  # handed to the caller's thread by :meth:`ready`
            self._error = err

    def ready(self) -> Any:
        """The started executor (its workers warmed up), or the error that stopped it."""
        self.start()
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._ex

    def close(self, failed: bool = False) -> None:
        if self._thread is not None:
            self._thread.join()
        if self._ex is not None:
            self._ex.__exit__(*((RuntimeError, None, None) if failed else (None, None, None)))
            self._ex = None


def add_runs(paths: Sequence[str | Path], catalog: str | Path, *, workers: int | None = 1,
             scheduler: str | None = None, controller: str | None = None,
             progress: Callable[[int, int], None] | None = None) -> AddSummary:
    """Measure every recording of ``paths`` not yet in ``catalog`` and write its row (see the module docstring).

    Args:
        paths: Bags, rosbag2 folders (split ones too), MCAP files or ``fieldkit import`` folders.
        catalog: The ``.duckdb`` file (created when missing).
        workers: Local worker processes (1: in this process); ignored with ``scheduler``.
        scheduler: A Dask scheduler address or ``"local"`` (see :func:`fieldkit.study.executor.make_executor`).
        controller: The controller of every run, overriding its controller info.
        progress: Called with (done, total) after each run is committed.
    """
    from fieldkit.atomic.store import _failpoint
    from fieldkit.errors import RecordingError

    catalog = Path(catalog)
    if catalog.exists() and not catalog.is_file():
        raise CatalogError(f"cannot use {catalog} as the catalog: it is not a file")
    missing = next((Path(p) for p in paths if not Path(p).exists()), None)
    if missing is not None:  # before anything is opened or started
        raise RecordingError(f"recording not found: {missing}")
    con = _connect(catalog, config={"threads": 1})  # one writer thread: a row is a few small statements
    pool = _Workers(workers, scheduler)
    failed_add = True
    try:
        create_schema(con)
        have = {h for (h,) in con.execute("SELECT content_hash FROM runs").fetchall()}
        versions = dict(con.execute("SELECT source_path, count(*) FROM runs GROUP BY source_path").fetchall())
        # the executor starts at the first new recording: none (no pool, no cluster) when every run is in already
        tasks = _tasks(paths, catalog, controller, have, pool.start)
        todo = [t for t in tasks if t.content_hash not in have]
        skipped = tuple(t.source for t in tasks if t.content_hash in have)
        if any(not is_import_dir(Path(t.source)) for t in todo):
            runs_dir(catalog).mkdir(exist_ok=True)
        added: list[str] = []
        failed: list[str] = []
        description = "nothing to do"
        if todo:
            ex = pool.ready()
            description = ex.description
            with _one_thread_in_process(ex):
                for done, (_, row) in enumerate(ex.map_unordered(measure_run, todo), 1):
                    _write_row(con, row, versions)
                    added.append(row["run_id"])
                    if row.get("error"):
                        failed.append(row["run_id"])
                    _failpoint("catalog.row_committed")
                    if progress is not None:
                        progress(done, len(todo))
            with _transaction(con):
                _refresh_samples(con, catalog)
        failed_add = False
    finally:
        pool.close(failed_add)  # interrupted or failed: a process pool stops its running items at once
        con.close()
    return AddSummary(tuple(added), skipped, tuple(failed), description)


@contextmanager
def _one_thread_in_process(ex: Any) -> Iterator[None]:
    """With one worker (this process), the runs measured on one BLAS thread like a pool's workers
    (:func:`fieldkit.study.executor._init_worker`): OpenBLAS's extra thread only spin-waits on a run's products."""
    from fieldkit.study.executor import InProcessExecutor

    if not isinstance(ex, InProcessExecutor):
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        yield


@contextmanager
def _transaction(con: Any) -> Iterator[None]:
    con.execute("BEGIN TRANSACTION")
    try:
        yield
    except BaseException:
        con.execute("ROLLBACK")
        raise
    con.execute("COMMIT")


def _write_row(con: Any, row: dict[str, Any], versions: dict[str, int]) -> None:
    """One run's row and findings in one transaction; earlier contents of its source stop being the latest.

    ``versions`` (source path -> rows of it in the catalog, read once by the add that holds the catalog's only
    writable connection) is updated here, so a new source costs no query of its earlier versions.
    """
    findings = row.get("findings") or []
    source = row["source_path"]
    prior = versions.get(source, 0)
    with _transaction(con):
        if prior:
            con.execute("UPDATE runs SET latest = false WHERE source_path = ?", [source])
        values = {**row, "version": prior + 1, "latest": True, "added_utc": datetime.now(UTC)}
        con.execute(f"INSERT INTO runs ({', '.join(_NAMES)}) VALUES ({', '.join('?' for _ in _NAMES)})",
                    [values.get(n) for n in _NAMES])
        if findings:  # one statement for all of them (executemany costs a statement per finding)
            con.execute("INSERT INTO findings VALUES " + ", ".join("(?, ?, ?, ?, ?)" for _ in findings),
                        [v for f in findings for v in (row["run_id"], f["severity"], f["kind"], f["topic"],
                                                       f["detail"])])
    versions[source] = prior + 1


def check_select(sql: str, what: str = "query") -> str:
    """``sql`` if it is exactly one ``SELECT`` (or ``EXPLAIN``) statement; else a :class:`CatalogError` in one line."""
    import duckdb

    try:
        statements = duckdb.extract_statements(sql)
    except duckdb.Error as err:
        raise CatalogError(f"the {what} is not valid SQL: {_one_line(err)}") from None
    if len(statements) != 1:
        raise CatalogError(f"the {what} must be one SQL statement, got {len(statements)}")
    kind = statements[0].type.name
    if kind not in _ALLOWED:
        raise CatalogError(f"the {what} is refused: it is a {kind} statement, and the catalog takes one "
                           "read-only SELECT here")
    return sql


@contextmanager
def read_only(catalog: str | Path, samples: bool = True) -> Iterator[Any]:
    """A read-only connection to ``catalog``, file access limited to the runs' folders, configuration locked.

    With ``samples``, the ``samples`` view is built over the runs' tables where the catalog is now (a moved
    folder still works); without, the connection does not read the tables' footers (listing the runs).
    """
    catalog = Path(catalog)
    if not catalog.is_file():
        raise CatalogError(f"no catalog at {catalog} (create it with `fieldkit catalog add PATH... --catalog "
                           f"{catalog}`)")
    con = _connect(catalog, read_only=True)
    try:
        try:
            dirs = {str(runs_dir(catalog).resolve()) + "/"}
            for (d,) in con.execute("SELECT DISTINCT import_dir FROM runs WHERE import_dir IS NOT NULL").fetchall():
                dirs.add(str(Path(_absolute(catalog, d) or ".")) + "/")
            con.execute(f"SET allowed_directories = [{', '.join(_quote(d) for d in sorted(dirs))}]")
        except Exception as err:  # a file that is not a catalog: duckdb.CatalogException and kin
            raise CatalogError(f"{catalog} is not a fieldkit catalog: {_one_line(err)}") from None
        # the samples as the catalog is now: a folder that was moved still finds its runs' tables
        con.execute(f"SET file_search_path = {_quote(str(catalog.resolve().parent))}")
        sql = _samples_sql(_samples_rows(con), catalog, absolute=True) if samples else None
        if sql is not None:
            con.execute(f"CREATE TEMP VIEW samples AS {sql}")
        con.execute("SET enable_external_access = false")
        con.execute("SET lock_configuration = true")
        yield con
    finally:
        con.close()


def query(catalog: str | Path, sql: str) -> tuple[list[str], list[tuple[Any, ...]]]:
    """Run one read-only ``SELECT`` on the catalog: (column names, rows)."""
    import duckdb

    check_select(sql)
    with read_only(catalog, samples="samples" in sql.lower()) as con:
        try:
            cur = con.execute(sql)
            return [d[0] for d in cur.description], cur.fetchall()
        except duckdb.Error as err:
            raise CatalogError(f"the query failed: {_one_line(err)}") from None


def list_runs(catalog: str | Path, where: str | None = None) -> list[dict[str, Any]]:
    """The latest row of every source (optionally filtered by a SQL ``where`` condition), oldest run first."""
    import duckdb

    sql = "SELECT * FROM runs WHERE latest" + (f" AND ({where})" if where else "") + \
        " ORDER BY start_utc NULLS LAST, source_path"
    check_select(sql, "--where condition")
    with read_only(catalog, samples="samples" in sql.lower()) as con:
        try:
            cur = con.execute(sql)
        except duckdb.Error as err:
            raise CatalogError(f"the --where condition failed: {_one_line(err)}") from None
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r)) for r in cur.fetchall()]


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__
