"""The DuckDB catalog on a real seeded campaign: rows, re-adds, versions, failures, split bags, SIGINT, executors, SQL.

Every number a row holds is checked against an answer computed apart from the
catalog: the content hash with hashlib, the start time from the campaign's
plan, the field-window MAE and effort against the simulation the bag was
written from (t ≥ 15 s, before odometry noise), the 95th-percentile error
query against numpy on the run's parquet table.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import campaignkit
import numpy as np
import pandas as pd
import pytest

from fieldkit.catalog.db import CatalogError, add_runs, list_runs, query

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    folder, manifest = campaignkit.shared(tmp_path_factory)
    return folder, manifest, campaignkit.run_paths(folder, manifest)


@pytest.fixture(scope="module")
def catalog(campaign, tmp_path_factory):
    return campaignkit.shared_catalog(tmp_path_factory)


def _rows(db: Path) -> dict[str, dict]:
    return {r["source_path"]: r for r in list_runs(db)}


def test_every_run_is_one_row_with_the_numbers_of_its_simulation(campaign, catalog):
    folder, manifest, paths = campaign
    rows = _rows(catalog)
    assert len(rows) == len(manifest["runs"]) == 6
    for plan, path in zip(manifest["runs"], paths):
        row = rows[str(path.resolve())]
        if path.is_file():
            assert row["content_hash"] == hashlib.sha256(path.read_bytes()).hexdigest()
        assert row["version"] == 1 and row["latest"]
        if plan["truncated"]:  # 40 % cut off a 30-s MCAP: its one zstd chunk is lost, and the row says so
            assert row["error"].startswith("no state could be built") and row["findings_warning"] >= 1
            assert row["mae_field_m"] is None
            continue
        assert row["error"] is None, row["error"]
        assert row["start_utc"] == datetime.fromtimestamp(plan["t0_ns"] / 1e9, UTC)
        assert row["controller"] == plan["controller"] and row["controller_source"] == "controller info"
        assert row["vessel"] == "vessel"
        assert row["window_field"].startswith("t ≥ 15 s")
        truth = plan["truth"][plan["controller"]]
        assert row["duration_s"] == pytest.approx(30.0, abs=0.2)
        # the bag carries RTK-grade odometry noise (1 cm): the MAE agrees to a centimetre, the effort (logged
        # exactly) to float32 rounding (the odometry drift, 1 mm/sqrt(s), moves the MAE by up to ~1 cm)
        assert row["mae_field_m"] == pytest.approx(truth["mae_m"], abs=0.02)
        if plan["thrust"]:
            assert row["effort_field_n"] == pytest.approx(truth["effort_n"], rel=1e-5)
            assert row["disturbance_rms_n"] > 0 and 0 <= row["current_speed_mps"] < 1
            assert row["ident_note"].startswith("not identified")  # tracking runs do not excite surge
        else:
            assert row["effort_field_n"] is None and row["disturbance_rms_n"] is None and not row["has_thrust"]


def test_the_water_level_is_the_true_disturbance_force_of_the_run(campaign, catalog):
    """The level (RMS of the reconstructed horizontal force) against the simulation's own force on the same
    footing (τ_env plus the current's effect, :func:`equivalent_truth`, from the bag's ground-truth topics)."""
    from fieldkit.catalog.db import run_folder
    from fieldkit.model.params import VesselParams
    from fieldkit.replay.reconstruct import equivalent_truth, logged_table
    from fieldkit.report.recording_report import read_import_dir

    levels = [r for r in list_runs(catalog) if r["disturbance_rms_n"] is not None]
    assert len(levels) == 4
    for row in levels:
        rec, _ = read_import_dir(run_folder(catalog, row["import_dir"]))
        table = logged_table(rec)
        true = equivalent_truth(rec, VesselParams(), table)
        rms = float(np.sqrt(np.mean(true[:, 0] ** 2 + true[:, 1] ** 2)))
        assert row["disturbance_rms_n"] == pytest.approx(rms, rel=0.1)


def test_split_rosbag2_is_one_run_of_the_whole_duration(campaign, catalog):
    _, manifest, paths = campaign
    (i,) = [k for k, r in enumerate(manifest["runs"]) if r["split"]]
    assert len(list(paths[i].glob("*.mcap"))) == 2
    row = _rows(catalog)[str(paths[i].resolve())]
    assert row["error"] is None and row["duration_s"] == pytest.approx(30.0, abs=0.2)
    assert row["samples"] == 300


def test_re_adding_changes_nothing_and_a_changed_file_is_a_new_version(campaign, catalog, tmp_path):
    _, _, paths = campaign
    before = list_runs(catalog)
    again = add_runs(paths, catalog, workers=1)
    assert again.added == () and len(again.skipped) == len(paths)
    assert list_runs(catalog) == before                         # not one value touched, added_utc included
    pooled = add_runs(paths, catalog, workers=2)               # nothing new: no pool is started for it
    assert pooled.added == () and pooled.executor == "nothing to do"
    db = tmp_path / "c.duckdb"
    mcap = next(p for p in paths if p.suffix == ".mcap")
    bag = tmp_path / "trial.mcap"
    shutil.copy(mcap, bag)
    first = add_runs([bag], db, workers=1)
    with open(bag, "r+b") as fh:                                 # the same path, other bytes
        fh.truncate(int(bag.stat().st_size * 0.8))
    second = add_runs([bag], db, workers=1)
    assert len(first.added) == len(second.added) == 1 and first.added != second.added
    names, rows = query(db, "SELECT run_id, version, latest FROM runs ORDER BY version")
    assert rows == [(first.added[0], 1, False), (second.added[0], 2, True)]
    assert [r["run_id"] for r in list_runs(db)] == [second.added[0]]


def test_a_run_that_fails_is_a_row_with_its_error_and_the_others_are_complete(campaign, tmp_path):
    _, _, paths = campaign
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not a recording\n" * 10)
    db = tmp_path / "c.duckdb"
    summary = add_runs([junk, paths[1]], db, workers=1)
    assert len(summary.failed) == 1
    rows = {Path(r["source_path"]).name: r for r in list_runs(db)}
    assert rows["junk.mcap"]["error"] and "mcap" in rows["junk.mcap"]["error"].lower()
    assert rows["junk.mcap"]["mae_field_m"] is None
    good = rows[paths[1].name]
    assert good["error"] is None and good["mae_field_m"] > 0 and good["effort_field_n"] > 0


def test_a_missing_recording_fails_the_add_before_a_catalog_or_a_worker_is_started(campaign, tmp_path):
    """A path that is not there fails the add in one line, before the catalog file is created and before the
    workers (which start at the first new recording, while the rest are hashed) are started."""
    import multiprocessing

    from fieldkit.errors import RecordingError

    _, _, paths = campaign
    db = tmp_path / "c.duckdb"
    with pytest.raises(RecordingError, match="recording not found: .*nowhere.mcap"):
        add_runs([paths[1], paths[2], tmp_path / "nowhere.mcap"], db, workers=2)
    assert multiprocessing.active_children() == [] and not db.exists()


def test_after_the_warm_up_measuring_a_run_imports_nothing_more(campaign, tmp_path):
    """What a worker imports ahead (while the parent hashes) is what measuring a run with thrust needs, in each of
    the four formats: no package and no fieldkit or scipy module is imported first by the runs."""
    _, manifest, paths = campaign
    picked: dict[str, Path] = {}
    for p, r in zip(paths, manifest["runs"]):
        if r["thrust"] and not r["truncated"]:
            picked.setdefault(r["format"], p)
    assert len(picked) == 4, picked
    code = ("import sys\n"
            "from fieldkit.catalog.measure import RunTask, content_hash, measure_run, warm_up\n"
            "warm_up()\n"
            "before = set(sys.modules)\n"
            f"for src in {[str(p) for p in picked.values()]!r}:\n"
            f"    row = measure_run(RunTask(src, content_hash(src), {str(tmp_path)!r}))\n"
            "    assert row.get('error') is None and row['disturbance_rms_n'] > 0, row\n"
            "tops = {m.split('.')[0] for m in before}\n"
            "print(sorted(m for m in set(sys.modules) - before if m.split('.')[0] not in tops\n"
            "             or m.split('.')[0] in ('fieldkit', 'scipy')))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=_env())
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_the_95th_percentile_error_per_run_in_one_query_equals_numpy(catalog):
    names, rows = query(catalog, "SELECT run_id, quantile_cont(sqrt((x - reference_x)^2 + (y - reference_y)^2), "
                                 "0.95) AS p95, count(*) AS n FROM samples GROUP BY run_id ORDER BY run_id")
    assert names == ["run_id", "p95", "n"] and len(rows) == 5  # every run but the truncated one
    paths = dict(query(catalog, "SELECT run_id, aligned_path FROM runs")[1])
    for run_id, p95, n in rows:
        df = pd.read_parquet(catalog.parent / paths[run_id])
        err = np.hypot(df["x"] - df["reference_x"], df["y"] - df["reference_y"]).dropna()
        assert n == len(df) and p95 == pytest.approx(np.quantile(err, 0.95), rel=1e-12)


def test_a_moved_catalog_folder_still_reads_its_samples(catalog, tmp_path):
    """The rows and the view keep paths relative to the catalog's folder: moved, the folder still works, through
    fieldkit and through DuckDB itself (its file_search_path set to the folder, as a user of the DuckDB shell does)."""
    import duckdb

    sql = "SELECT run_id, count(*) AS n, max(x) AS x FROM samples GROUP BY run_id ORDER BY run_id"
    _, before = query(catalog, sql)
    shutil.copytree(catalog.parent, tmp_path / "first")
    shutil.move(tmp_path / "first", tmp_path / "second")         # the old place is gone
    moved = tmp_path / "second" / catalog.name
    _, after = query(moved, sql)
    assert after == before and len(after) == 5
    con = duckdb.connect(str(moved), read_only=True)
    try:
        con.execute(f"SET file_search_path = '{moved.parent}'")
        assert con.execute(sql).fetchall() == before
    finally:
        con.close()


@pytest.mark.parametrize("sql", ["DROP TABLE runs", "ATTACH 'other.duckdb' AS o",
                                 "COPY (SELECT * FROM runs) TO 'stolen.csv'", "SELECT 1; DROP TABLE runs",
                                 "INSTALL httpfs", "SET enable_external_access = true"])
def test_sql_that_would_write_is_refused_with_one_line(catalog, sql):
    before = list_runs(catalog)
    res = subprocess.run([sys.executable, "-m", "fieldkit", "catalog", "query", sql, "--catalog", str(catalog)],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2 and res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert "refused" in res.stderr or "one SQL statement" in res.stderr
    assert list_runs(catalog) == before
    assert not (ROOT / "stolen.csv").exists() and not (ROOT / "other.duckdb").exists()


def test_where_is_read_only_and_files_outside_the_runs_are_out_of_reach(catalog):
    with pytest.raises(CatalogError, match="not valid SQL"):
        list_runs(catalog, "true; DROP TABLE runs")
    with pytest.raises(CatalogError, match="must be one SQL statement, got 3"):  # closing the parenthesis itself
        list_runs(catalog, "true); DROP TABLE runs; SELECT (1")
    with pytest.raises(CatalogError, match="Permission|disabled"):
        query(catalog, "SELECT * FROM read_csv('/etc/passwd')")
    assert len(list_runs(catalog, "controller = 'mpc'")) == 2  # the third mpc run is the truncated one


def _env(failpoint: str | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "FIELDKIT_FAILPOINT"}
    if failpoint:
        env["FIELDKIT_FAILPOINT"] = failpoint
    return env


def test_sigint_mid_add_leaves_a_readable_catalog_and_a_rerun_completes_it(campaign, tmp_path):
    _, _, paths = campaign
    db, gate = tmp_path / "c.duckdb", tmp_path / "gate"
    gate.mkdir()
    args = [sys.executable, "-m", "fieldkit", "catalog", "add", *map(str, paths[:3]), "--catalog", str(db),
            "--workers", "1"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env=_env(f"catalog.row_committed:{gate}"))
    end = time.monotonic() + 120
    while not (gate / "catalog.row_committed.reached").exists():  # the handshake: the first row is committed
        assert proc.poll() is None and time.monotonic() < end, proc.communicate()[1]
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err
    first = list_runs(db)
    assert len(first) == 1 and first[0]["error"] is None
    res = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, env=_env())
    assert res.returncode == 0, res.stderr
    assert "added 2 run(s)" in res.stdout and "1 unchanged" in res.stdout
    rows = list_runs(db)
    assert len(rows) == 3 and all(r["error"] is None for r in rows)
    assert [r for r in rows if r["run_id"] == first[0]["run_id"]] == first


def test_process_pool_and_a_loopback_dask_cluster_give_identical_rows(campaign, tmp_path):
    _, _, paths = campaign
    dbs = {"pool": tmp_path / "pool" / "t.duckdb", "dask": tmp_path / "dask" / "t.duckdb"}
    for d in dbs.values():
        d.parent.mkdir()
    pool = add_runs(paths[:3], dbs["pool"], workers=2)
    dask = add_runs(paths[:3], dbs["dask"], workers=2, scheduler="local")
    assert "local worker" in pool.executor and "Dask LocalCluster" in dask.executor

    def rows(db):
        return sorted(({k: v for k, v in r.items() if k != "added_utc"} for r in list_runs(db)),
                      key=lambda r: r["run_id"])

    assert rows(dbs["pool"]) == rows(dbs["dask"])
    assert len(rows(dbs["pool"])) == 3


def test_an_import_folder_is_used_where_it_is_and_controller_overrides_the_info(campaign, catalog, tmp_path):
    from fieldkit.io.export import export_tables
    from fieldkit.io.importer import open_recording

    _, _, paths = campaign
    folder = tmp_path / "imported"
    export_tables(open_recording(paths[1]), folder)
    db = tmp_path / "c.duckdb"
    add_runs([folder], db, workers=1, controller="mpc-stiff")
    (row,) = list_runs(db)
    from fieldkit.catalog.db import run_folder

    # stored relative to the catalog's folder (it lies beside the catalog), no copy made in c.runs/
    assert row["import_dir"] == "imported" and run_folder(db, row["import_dir"]) == folder.resolve()
    assert not (tmp_path / "c.runs").exists()
    assert row["controller"] == "mpc-stiff" and row["controller_source"] == "--controller"
    bag_row = _rows(catalog)[str(paths[1].resolve())]
    for key in ("mae_field_m", "effort_field_n", "samples_field", "disturbance_rms_n", "start_utc"):
        assert row[key] == pytest.approx(bag_row[key]) if isinstance(row[key], float) else row[key] == bag_row[key]
