"""The sweep: task grid, per-task results, resume, identical results on every executor, summary maths."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fieldkit.cli import main
from fieldkit.errors import ConfigError, SimulationError
from fieldkit.model.params import VesselParams
from fieldkit.results.files import read_result
from fieldkit.study.sweep import (
    DEFAULT_CONTROLLERS,
    SweepSpec,
    SweepTask,
    parse_scales,
    parse_seeds,
    read_rows,
    run_sweep,
    task_controller,
)
from fieldkit.study.sweep_summary import summarize

# the tiny sweep of the executor checks: 2 scales x 1 seed x 2 controllers x 10 s
TINY = SweepSpec(scales="0.8,2.4", seeds=1, controllers="mpc,mpc-cbf", duration_s=10.0)


@pytest.fixture(scope="module")
def dask_cluster():
    """A real Dask scheduler and two worker processes on 127.0.0.1 (LocalCluster), shut down after the module."""
    from fieldkit.study.executor import DaskExecutor

    with DaskExecutor("local", workers=2) as cluster:
        yield cluster


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny sweep run in this process (the reference every other executor must match)."""
    out = tmp_path_factory.mktemp("sweep") / "tiny"
    return out, run_sweep(TINY, out)


# -- grid ---------------------------------------------------------------------------------------------------
def test_scale_range_is_inclusive_and_evenly_spaced():
    scales = parse_scales("0.7:2.5:50")
    assert len(scales) == 50 and scales[0] == 0.7 and scales[-1] == 2.5
    assert np.allclose(np.diff(scales), 1.8 / 49)
    assert parse_scales("0.7, 1.5,2.5") == (0.7, 1.5, 2.5)
    assert parse_scales("1.2:1.2:1") == (1.2,)
    assert parse_seeds("3") == (0, 1, 2) and parse_seeds("4,9") == (4, 9)


@pytest.mark.parametrize("text, words", [("1:2:0", "empty"), ("1:2", "start:stop:count"), ("a:b:3", "numbers"),
                                         ("1:2:1", "start != stop"), ("-1,2", ">= 0"), ("", "no scale")])
def test_bad_scales_say_what_is_wrong(text, words):
    with pytest.raises(ConfigError, match=words):
        parse_scales(text)


def test_mpc_and_cbf_at_one_scale_and_seed_see_the_same_water():
    tasks = SweepSpec(scales="1.0,2.0", seeds="3,4", controllers="mpc,mpc-cbf").tasks()
    assert len(tasks) == 8 and len({t.task_id for t in tasks}) == 8
    for scale in (1.0, 2.0):
        for seed in (3, 4):
            same = [t for t in tasks if (t.scale, t.seed) == (scale, seed)]
            assert [t.controller for t in same] == ["mpc", "mpc-cbf"]
            assert same[0].disturbance_seed == same[1].disturbance_seed  # paired: the same water
    # and every (scale, seed) pair its own realisation
    assert len({t.disturbance_seed for t in tasks}) == 4


def _wave_and_wind_force(task, steps=6000):
    """The sway force of ``task``'s water on a boat held at rest heading north, divided by the scale [N]."""
    from fieldkit.sim import get_scenario

    process = get_scenario(task.scenario, task.scale).disturbance(task.disturbance_seed)
    return np.array([process.step(0.01, 0.0, 0.0, 0.0)[1][1] for _ in range(steps)]) / task.scale


def test_two_scales_draw_independent_water_and_a_seed_changes_it():
    """Not one seed's noise scaled: the normalised forces at two scales are not proportional."""
    one, two, other_seed = (SweepTask("paper", scale, seed, "mpc", 100.0)
                            for scale, seed in ((1.0, 0), (2.0, 0), (1.0, 1)))
    f1, f2, f1b = _wave_and_wind_force(one), _wave_and_wind_force(two), _wave_and_wind_force(other_seed)
    # the mean is the wind (the same steady push per unit scale); the fluctuation is the seeded waves
    w1, w2, w1b = f1 - f1.mean(), f2 - f2.mean(), f1b - f1b.mean()
    assert np.std(w1) > 0.1 and np.std(w2) > 0.1
    # a scaled copy of one realisation would give w2 == w1 (correlation 1); independent water ~0 (60 s: ±0.3)
    assert abs(np.corrcoef(w1, w2)[0, 1]) < 0.5
    assert abs(np.corrcoef(w1, w1b)[0, 1]) < 0.5
    # the same task twice is the same water, bit for bit
    np.testing.assert_array_equal(f1, _wave_and_wind_force(SweepTask("paper", 1.0, 0, "mpc-cbf", 100.0)))


# -- results ------------------------------------------------------------------------------------------------
def test_a_row_is_the_run_fieldkit_simulate_makes(tiny):
    """Each row equals an independent closed-loop run of that controller, scale and seed."""
    from fieldkit.metrics import tracking_metrics
    from fieldkit.sim import get_scenario, realisation_seed, simulate

    out, result = tiny
    row = next(r for r in result["rows"] if r["controller"] == "mpc-cbf" and r["scale"] == 2.4)
    scenario = get_scenario("paper", 2.4)
    task = SweepTask("paper", 2.4, 0, "mpc-cbf", 10.0)
    assert row["disturbance_seed"] == realisation_seed(0, 2.4) == task.disturbance_seed
    rec = simulate(task_controller(task, scenario), scenario, duration_s=10.0, seed=row["disturbance_seed"])
    metrics = tracking_metrics(rec)
    assert row["mae_m"] == metrics.mae_m and row["effort_n"] == metrics.effort_n
    assert row["steps"] == 100 and row["error"] is None
    assert row["relaxed_steps"] == int(rec.table("controller")["status"].str.contains("relaxed").sum())
    stored = read_result(out)
    assert stored["kind"] == "sweep" and stored["rows"] == json.loads(json.dumps(result["rows"]))
    assert stored["scales"] == [0.8, 2.4] and stored["seeds"] == [0] and stored["duration_s"] == 10.0
    assert sorted(p.name for p in (out / "tasks").iterdir()) == sorted(
        f"{c}_scale{s:g}_seed0.parquet" for c in ("mpc", "mpc-cbf") for s in (0.8, 2.4))


def test_resumed_sweep_equals_fresh_and_skips_finished_tasks(tiny, tmp_path):
    out, fresh = tiny
    copy = tmp_path / "resumed"
    shutil.copytree(out, copy)
    (copy / "result.json").unlink()
    removed = sorted((copy / "tasks").iterdir())[:2]
    kept = {p: p.stat().st_mtime_ns for p in (copy / "tasks").iterdir() if p not in removed}
    for p in removed:
        p.unlink()
    resumed = run_sweep(TINY, copy)
    assert resumed["rows"] == fresh["rows"] and resumed["summary"] == fresh["summary"]
    assert resumed["resumed"] == 2
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())  # finished tasks were not rerun


def test_stored_results_of_other_settings_are_not_reused(tiny, tmp_path):
    out, fresh = tiny
    copy = tmp_path / "other"
    shutil.copytree(out, copy)
    shorter = run_sweep(SweepSpec(scales="0.8,2.4", seeds=1, controllers="mpc,mpc-cbf", duration_s=5.0), copy)
    assert shorter["resumed"] == 0
    assert all(r["steps"] == 50 for r in shorter["rows"])


def test_task_files_of_the_shared_noise_seeding_are_recomputed(tiny, tmp_path):
    """A task file written before the independent seeding (format 1: seed K's noise at every scale) is stale."""
    import pandas as pd

    out, fresh = tiny
    copy = tmp_path / "old-seeding"
    shutil.copytree(out, copy)
    (copy / "result.json").unlink()
    path = copy / "tasks" / "mpc-cbf_scale2.4_seed0.parquet"
    df = pd.read_parquet(path)
    task = SweepTask("paper", 2.4, 0, "mpc-cbf", 10.0)
    df["settings"] = json.dumps({"format": 1, "scenario": "paper", "duration_s": 10.0, "t_start_s": 0.0,
                                 "params": task.params.as_dict()}, sort_keys=True)
    df["mae_m"] = 123.0
    df.to_parquet(path)
    resumed = run_sweep(TINY, copy)
    assert resumed["resumed"] == 3 and resumed["rows"] == fresh["rows"]


def _cache_files(cache):
    return {p.name: p.stat().st_mtime_ns for p in cache.iterdir()}


def test_local_pool_and_dask_cluster_give_identical_results(tiny, tmp_path, code_cache, dask_cluster):
    """Two local worker processes, and a real scheduler with two workers on 127.0.0.1 reached over tcp://.

    The workers share the caller's code cache and compile nothing: no library in it is added or replaced.
    """
    from fieldkit.study.executor import DaskExecutor, ProcessPoolExecutor

    _, reference = tiny
    before = _cache_files(code_cache)
    with ProcessPoolExecutor(2) as pool:
        pooled = run_sweep(TINY, tmp_path / "pool", pool)
        assert dict(pool.map_unordered(os.getenv, ["FIELDKIT_CACHE_DIR"])) == {0: str(code_cache)}
    address = dask_cluster._cluster.scheduler_address
    assert address.startswith("tcp://127.0.0.1:")
    with DaskExecutor(address) as remote:
        assert remote.workers == 2
        dasked = run_sweep(TINY, tmp_path / "dask", remote)
        assert dict(remote.map_unordered(os.getenv, ["FIELDKIT_CACHE_DIR"])) == {0: str(code_cache)}
    for result in (pooled, dasked):
        assert result["rows"] == reference["rows"]
        assert result["summary"] == reference["summary"]
    assert _cache_files(code_cache) == before


def _paused(hooks: Path, name: str = "sweep.group_started") -> list[int]:
    """Pids of the processes standing at failpoint ``name`` (complete lines of its ``.reached`` file)."""
    path = hooks / f"{name}.reached"
    text = path.read_text() if path.exists() else ""
    return [int(line) for line in text.split("\n")[:-1] if line]


def _wait(cond, proc: subprocess.Popen | None = None, timeout_s: float = 120.0) -> None:
    """Poll ``cond()`` until it holds; fails if ``proc`` ends first (a handshake, not a delay)."""
    end = time.monotonic() + timeout_s
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the sweep ended before the failpoint: {proc.stderr.read() if proc.stderr else ''}")
        if time.monotonic() > end:
            raise AssertionError("the sweep did not reach the failpoint")
        time.sleep(0.01)


def _saved(out: Path) -> list[Path]:
    return [p for p in (out / "tasks").glob("*.parquet") if ".fieldkit-" not in p.name] if out.is_dir() else []


def test_killed_worker_loses_no_finished_result_and_the_rerun_completes(tmp_path):
    """16 tasks in 4 groups of 4 on two pool workers; both workers stop as they start their third and fourth
    group (failpoint ``sweep.group_started@3``), so exactly two groups are finished and stored when one of
    them is killed."""
    out, hooks = tmp_path / "killed", tmp_path / "hooks"
    hooks.mkdir()
    args = ["sweep", "--scales", "0.7:2.5:8", "--controllers", "mpc,mpc-cbf", "--duration", "15", "--out",
            str(out)]
    code = "import sys; from fieldkit.cli import main; sys.exit(main(sys.argv[1:]))"
    env = {**os.environ, "FIELDKIT_FAILPOINT": f"sweep.group_started@3:{hooks}"}
    proc = subprocess.Popen([sys.executable, "-c", code, *args, "--workers", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        _wait(lambda: len(_paused(hooks)) == 2 and len(_saved(out)) == 8, proc)
        os.kill(_paused(hooks)[0], signal.SIGKILL)
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 2
    assert err.strip().count("\n") == 0 and "worker process died" in err and "run the same sweep again" in err
    assert "the 8 finished run(s) are stored" in err
    saved = {p.name: p.read_bytes() for p in _saved(out)}
    assert len(saved) == 8  # both finished groups, nothing of the two that stood at the failpoint
    assert main([*args, "--workers", "1"]) == 0
    result = read_result(out)
    assert len(result["rows"]) == 16 and all(r["error"] is None for r in result["rows"])
    assert result["resumed"] == len(saved)
    assert all((out / "tasks" / name).read_bytes() == data for name, data in saved.items())


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_diverging_run_is_a_stored_row_with_its_error_not_a_failed_sweep(tmp_path):
    # a yaw time constant m33/d33 of 1 µs: RK4 at the 10 ms plant step blows up within two steps
    stiff = VesselParams(m33=1e-3, d33=1e3)
    spec = SweepSpec(scales="1.0,2.0", seeds=1, controllers="baseline", duration_s=1.0, params=stiff)
    result = run_sweep(spec, tmp_path / "div")
    assert len(result["rows"]) == 2
    for row in result["rows"]:
        assert "diverged" in row["error"] and "np.float64" not in row["error"]
        assert np.isnan(row["mae_m"]) and row["steps"] == 0
    assert result["summary"]["controllers"]["baseline"]["failed"] == 2
    assert result["summary"]["controllers"]["baseline"]["mean_mae_m"] is None  # never averaged into a metric
    assert run_sweep(spec, tmp_path / "div")["resumed"] == 2  # a failed run is a result too: not rerun
    stored = read_rows(spec, tmp_path / "div")  # the rows the sweep summed are the files' rows, NaN included
    assert [json.dumps(r, sort_keys=True) for r in stored] == [json.dumps(r, sort_keys=True) for r in result["rows"]]


def test_the_summary_of_a_fresh_sweep_is_the_summary_of_its_files(tiny, tmp_path):
    """A fresh sweep sums the rows it has just written without reading the files back; read back (every task
    resumed), the same rows give the same result file, byte for byte apart from the resumed count."""
    out, fresh = tiny
    copy = tmp_path / "again"
    shutil.copytree(out, copy)
    (copy / "result.json").unlink()
    again = run_sweep(TINY, copy)
    assert again["resumed"] == len(fresh["rows"]) == 4
    a, b = json.loads((out / "result.json").read_text()), json.loads((copy / "result.json").read_text())
    assert a.pop("resumed") == 0 and b.pop("resumed") == 4
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_a_row_that_fails_the_file_check_fails_the_sweep_as_its_file_would(tmp_path, monkeypatch):
    import fieldkit.study.sweep as sweep

    real = sweep._row

    def absurd(task, rec, error=None):
        row = real(task, rec, error)
        return {**row, "mae_m": 1e9} if task.controller == "mpc-cbf" else row

    monkeypatch.setattr(sweep, "_row", absurd)
    with pytest.raises(SimulationError, match="mpc-cbf_scale0.8_seed0.*still unusable.*MAE 1000000000.0 m"):
        run_sweep(TINY, tmp_path / "absurd")
    rows = read_rows(TINY, tmp_path / "absurd")  # the file says the same: rejected when read back
    assert sum(r is None for r in rows) == 2


def test_scales_beyond_the_allowed_range_are_refused_up_front():
    with pytest.raises(ConfigError, match=r"\[0, 100\]"):
        parse_scales("1.0,1e6")


def test_dask_reruns_the_work_of_a_killed_worker_within_the_same_sweep(tmp_path, dask_cluster):
    """A Dask worker process killed mid-sweep: the scheduler hands its work to a worker that lives.

    12 tasks in 4 groups of 3; the workers (told through ``client.run``) stop as they start their third group
    and later ones, so the kill lands with exactly two groups stored and two still to run.
    """
    import threading

    spec = SweepSpec(scales="0.7:2.5:6", seeds=1, controllers="mpc,mpc-cbf", duration_s=10.0)
    out, hooks = tmp_path / "dask-killed", tmp_path / "hooks"
    hooks.mkdir()
    client = dask_cluster._client
    assert len(client.run(os.getpid)) == 2
    killed: list[int] = []

    def kill_a_stopped_worker():
        try:
            _wait(lambda: len(_paused(hooks)) >= 1 and len(_saved(out)) == 6)
            killed.append(len(_saved(out)))
            os.kill(_paused(hooks)[0], signal.SIGKILL)
        finally:
            (hooks / "sweep.group_started.go").touch()  # the others go on (and the one that replaces it)

    def setenv(value: str | None) -> None:  # run in each worker (cloudpickle sends it by value)
        import os

        if value is None:
            os.environ.pop("FIELDKIT_FAILPOINT", None)
        else:
            os.environ["FIELDKIT_FAILPOINT"] = value

    client.run(setenv, f"sweep.group_started@3:{hooks}")
    try:
        killer = threading.Thread(target=kill_a_stopped_worker)
        killer.start()
        result = run_sweep(spec, out, dask_cluster)
        killer.join()
    finally:
        client.run(setenv, None)
    assert killed == [6]  # a worker was killed while 6 of the 12 tasks were still to run
    assert len(result["rows"]) == 12 and all(r["error"] is None for r in result["rows"])
    assert result["rows"] == run_sweep(spec, tmp_path / "reference")["rows"]


# -- summary maths ------------------------------------------------------------------------------------------
def _row(scale, controller, mae, effort, seed=0, error=None):
    return {"scale": scale, "seed": seed, "controller": controller, "mae_m": mae, "effort_n": effort,
            "relaxed_steps": 0, "steps": 1000, "error": error}


def test_summary_compares_pairs_at_the_same_water():
    rows = [_row(1.0, "mpc", 0.2, 100.0), _row(1.0, "mpc-cbf", 0.18, 110.0),    # -10 % MAE, +10 % effort
            _row(2.0, "mpc", 0.4, 100.0), _row(2.0, "mpc-cbf", 0.32, 105.0),    # -20 %, +5 %
            _row(3.0, "mpc", 0.5, 100.0), _row(3.0, "mpc-cbf", 0.35, 100.0),    # -30 %, 0 %
            _row(4.0, "mpc", 0.5, 100.0), _row(4.0, "mpc-cbf", 0.55, 100.0),    # +10 % (worse), 0 %
            _row(5.0, "mpc", 0.5, 100.0), _row(5.0, "mpc-cbf", float("nan"), float("nan"), error="diverged"),
            _row(6.0, "mpc-cbf", 0.1, 100.0),                                   # no mpc run: no pair
            _row(1.0, "mpc-stiff", 0.1, 150.0)]
    s = summarize(rows)
    assert s["pairs"] == 4
    assert s["mean_mae_reduction_pct"] == pytest.approx((10 + 20 + 30 - 10) / 4)
    assert s["mean_effort_increase_pct"] == pytest.approx((10 + 5 + 0 + 0) / 4)
    assert s["fraction_cbf_better"] == 0.75
    # reductions 10, 20, 30, -10 at scales 1..4: rank differences (-1, -1, -1, 3) -> rho = 1 - 6*12/(4*15)
    assert s["trend"]["spearman_rho"] == pytest.approx(-0.2)
    assert s["trend"]["slope_pct_per_scale"] == pytest.approx(-5.0)  # sum dx*dy = -25 over sum dx^2 = 5
    assert s["trend"]["grows_with_scale"] is False
    assert (s["trend"]["at_smallest_scale_pct"], s["trend"]["at_largest_scale_pct"]) == pytest.approx((10.0, -10.0))
    assert s["trend"]["largest_pct"] == pytest.approx(30.0) and s["trend"]["scale_of_largest"] == 3.0
    stiff = s["versus_baseline"]["mpc-stiff"]
    assert (stiff["pairs"], stiff["better"], stiff["fraction_better"]) == (1, 1, 1.0)
    assert (stiff["mean_mae_reduction_pct"], stiff["mean_effort_increase_pct"]) == pytest.approx((50.0, 50.0))
    assert stiff["mae_reduction"]["ci95"] is None  # one pair: no interval
    # lower MAE in 3 of 4 independent pairs: two-sided sign test 2 * P(X >= 3 | n = 4, 1/2) = 2 * 5/16
    assert (s["better"], s["pairs"]) == (3, 4) and s["sign_test_p"] == pytest.approx(0.625)
    # reductions 10, 20, 30, -10: mean 12.5, sample sd sqrt(875/3), t(0.975, 3) = 3.182446305
    half = 3.182446305284263 * math.sqrt(875 / 3) / 2
    assert s["mae_reduction"]["ci95"] == pytest.approx([12.5 - half, 12.5 + half])
    assert (s["mae_reduction"]["min"], s["mae_reduction"]["max"]) == pytest.approx((-10.0, 30.0))
    assert s["controllers"]["mpc-cbf"]["failed"] == 1 and s["controllers"]["mpc-cbf"]["runs"] == 6


def test_trend_averages_seeds_per_scale_and_needs_three_scales():
    rows = []
    for scale, reductions in ((1.0, (5, 15)), (2.0, (20, 20)), (3.0, (25, 35))):
        for seed, red in enumerate(reductions):
            rows += [_row(scale, "mpc", 1.0, 10.0, seed), _row(scale, "mpc-cbf", 1.0 - red / 100, 10.0, seed)]
    t = summarize(rows)["trend"]
    assert t["spearman_rho"] == pytest.approx(1.0) and t["slope_pct_per_scale"] == pytest.approx(10.0)
    assert t["grows_with_scale"] is True
    # over the six independent pairs (ties in the scale): Pearson correlation of the mid-ranks
    scale_ranks, reduction_ranks = np.array([1.5, 1.5, 3.5, 3.5, 5.5, 5.5]), np.array([1, 2, 3.5, 3.5, 5, 6])
    assert t["pairs"] == 6 and t["pairs_spearman_rho"] == pytest.approx(np.corrcoef(scale_ranks, reduction_ranks)[0, 1])
    assert summarize(rows[:8])["trend"]["spearman_rho"] is None  # two scales: no trend
    assert summarize([_row(1.0, "mpc", 1.0, 1.0)])["mean_mae_reduction_pct"] is None


def test_every_figure_has_its_spread_over_the_seeds():
    rows = []
    for scale, reductions in ((1.0, (5, 15)), (2.0, (20, 20)), (3.0, (25, 35))):
        for seed, red in enumerate(reductions):
            rows += [_row(scale, "mpc", 1.0, 10.0, seed), _row(scale, "mpc-cbf", 1.0 - red / 100, 11.0, seed)]
    sp = summarize(rows)["seed_spread"]
    assert sp["seeds"] == 2
    # seed 0 alone: reductions 5, 20, 25 (mean 50/3); seed 1: 15, 20, 35 (mean 70/3)
    red = sp["mean_mae_reduction_pct"]
    assert (red["n"], red["min"], red["max"], red["mean"]) == pytest.approx((2, 50 / 3, 70 / 3, 20.0))
    # two values 50/3 and 70/3: sd = 10 sqrt(2) / 3, t(0.975, 1) = 12.7062047
    half = 12.706204736174698 * (10 * math.sqrt(2) / 3) / math.sqrt(2)
    assert red["ci95"] == pytest.approx([20.0 - half, 20.0 + half])
    assert sp["mean_effort_increase_pct"]["min"] == pytest.approx(10.0)
    # seed 0: slope of 5, 20, 25 over scales 1, 2, 3 is 10; seed 1: 15, 20, 35 -> 10; rho 1 both
    assert (sp["slope_pct_per_scale"]["min"], sp["slope_pct_per_scale"]["max"]) == pytest.approx((10.0, 10.0))
    assert sp["spearman_rho"]["mean"] == pytest.approx(1.0)


# -- CLI ----------------------------------------------------------------------------------------------------
def _one_line_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("fieldkit: error: ") and err.count("\n") == 1
    return err


def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path):
    out = str(tmp_path / "s")
    assert "empty" in _one_line_error(capsys, ["sweep", "--scales", "0.7:2.5:0", "--out", out])
    assert "unknown controller 'lqr'" in _one_line_error(capsys, ["sweep", "--controllers", "mpc,lqr",
                                                                  "--out", out])
    err = _one_line_error(capsys, ["sweep", "--scheduler", f"tcp://127.0.0.1:{_free_port()}", "--out", out])
    assert "cannot reach the Dask scheduler" in err and "refused" in err.lower()  # refused, not timed out
    assert "tcp://HOST:PORT" in _one_line_error(capsys, ["sweep", "--scheduler", "localhost", "--out", out])
    (tmp_path / "file").write_text("x")
    assert "not a sweep" in _one_line_error(capsys, ["sweep", "--scales", "1", "--controllers", "mpc",
                                                     "--duration", "1", "--out", str(tmp_path)])
    assert not (tmp_path / "s").exists()


def test_cli_default_controllers_are_the_library_defaults():
    import inspect

    from fieldkit.cli import cmd_sweep

    default = inspect.signature(cmd_sweep.sweep).parameters["controllers"].default.default
    assert default == ",".join(DEFAULT_CONTROLLERS)


def test_cli_json_is_the_result_file(capsys, tiny):
    out, _ = tiny
    assert main(["sweep", "--scales", "0.8,2.4", "--controllers", "mpc,mpc-cbf", "--duration", "10",
                 "--workers", "1", "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    stored = read_result(out)
    assert printed["rows"] == stored["rows"] and printed["summary"] == stored["summary"]
    assert printed["resumed"] == 4 and set(printed["summary"]) >= {"mean_mae_reduction_pct",
                                                                   "mean_effort_increase_pct",
                                                                   "fraction_cbf_better"}


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_read_rows_gives_the_stored_rows(tiny):
    out, result = tiny
    rows = read_rows(TINY, out)
    assert rows == result["rows"] and os.path.isdir(out / "tasks")


def test_the_printed_summary_of_a_sweep():
    """The terminal lines of `fieldkit sweep`, checked by hand: means over the runs that did not fail, the MAE
    change over six pairs (reductions 10, 20, 30 % per seed: mean 20, sample sd √80, t(0.975, 5) = 2.5706), the
    sign test 2/2⁶ and the trend over the scales."""
    from fieldkit.study.sweep_summary import format_summary

    rows = []
    for seed, k in ((0, 1.0), (1, 1.2)):
        rows += [_row(1.0, "mpc", 0.2 * k, 100.0, seed), dict(_row(1.0, "mpc-cbf", 0.18 * k, 110.0, seed),
                                                              relaxed_steps=3),
                 _row(2.0, "mpc", 0.4 * k, 100.0, seed), _row(2.0, "mpc-cbf", 0.32 * k, 105.0, seed),
                 _row(3.0, "mpc", 0.5 * k, 100.0, seed), _row(3.0, "mpc-cbf", 0.35 * k, 100.0, seed)]
    rows.append(_row(3.0, "mpc-cbf", float("nan"), float("nan"), 2, error="diverged"))
    text = format_summary({"summary": summarize(rows), "scales": [1.0, 2.0, 3.0], "scenario": "paper",
                           "seeds": [0, 1, 2], "controllers": ["mpc", "mpc-cbf"], "duration_s": 60.0, "tasks": 13,
                           "resumed": 4})
    assert text.splitlines() == [
        "sweep of paper: 3 scale(s) 1–3 × 3 seed(s) × 2 controller(s), 60 s runs (13 tasks, 4 already done)",
        "controller          runs failed  mean MAE m  mean effort N  relaxed",
        "mpc                    6      0      0.4033         100.00        0",
        "mpc-cbf                7      1      0.3117         105.00        6",
        "mpc-cbf vs mpc over 6 independent (scale, seed) pair(s): MAE -20.0 % (95 % interval -29.4 … -10.6 %), "
        "lower in 6 of 6 (sign test p = 0.031); effort +5.0 %; reduction vs scale: Spearman rho +1.00 (p = 0), "
        "slope +10.0 % per unit scale — grows with the scale; reduction 10.0 % at the smallest scale, 30.0 % at "
        "the largest, at most 30.0 % (scale 3)",
        "mpc-cbf vs mpc, each seed's sweep alone (2 seeds): MAE change -20.0 … -20.0 %, effort change +5.0 … +5.0 %"]
    one = format_summary({"summary": summarize([_row(1.0, "mpc", 0.2, 10.0), _row(1.0, "mpc-cbf", float("nan"),
                                                                                  float("nan"), error="x")]),
                          "scales": [1.0], "scenario": "s", "seeds": [0], "controllers": ["mpc", "mpc-cbf"],
                          "duration_s": 5.0, "tasks": 2, "resumed": 0})
    assert one.splitlines()[3] == "mpc-cbf                1      1           —              —        0"
    assert len(one.splitlines()) == 4  # no pair, no trend, no spread over seeds
