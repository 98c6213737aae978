"""The day after a trial, end to end on the bundled recordings (``fieldkit demo``).

1. inspect ``recordings/paper_run`` (topics, rates, audit);
2. import it (aligned tables, audit) into ``DIR/paper_run``;
3. identify the boat from ``recordings/excitation_run.mcap`` into ``DIR/identified.toml``;
4. replay the logged MPC run with MPC and MPC-CBF into ``DIR/replay`` (with the closure error);
5. report everything into ``DIR/report/report.html`` and a Rerun recording ``DIR/demo.rrd``.

``DIR/result.json`` (kind ``demo``) lists the parts, so ``fieldkit report DIR`` renders it again.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from fieldkit.errors import ConfigError

__all__ = ["DemoResult", "run_demo", "default_recordings_dir", "bundled_recordings", "precompile_demo",
           "PrecompileResult", "DEMO_CONTROLLERS"]

#: The counterfactual controllers of the demo's replay.
DEMO_CONTROLLERS = ("mpc", "mpc-cbf")
#: Start of the metrics window of the demo's replay, as in the paper's field numbers [s].
DEMO_T_START_S = 15.0
#: Parameter sets drawn from the identification's covariance for the replay's 95 % bands.
DEMO_ENSEMBLE = 8
#: Synthetic twins of the twin-calibrated band (about 10 s of a 100 s run on one core).
DEMO_TWINS = 8
_STEPS = 5
#: Longest the demo stays silent inside a step that reports its progress [s].
_QUIET_S = 5.0


@dataclass(frozen=True)
class DemoResult:
    """Where the demo put its outputs, and the headline numbers."""

    out_dir: Path
    report: Path
    rrd: Path
    params: Path
    replay: Path
    summary: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    lines: tuple[str, ...] = ()
    cpu_s: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"out_dir": str(self.out_dir), "report": str(self.report), "rrd": str(self.rrd),
                "params": str(self.params), "replay": str(self.replay), "summary": self.summary,
                "timings_s": self.timings_s, "cpu_s": self.cpu_s, "lines": list(self.lines)}

    def timing_line(self) -> str:
        """``stage times (wall / CPU): inspect 0.3 / 0.3 s, ...; total 25.1 / 24.0 s``."""
        parts = ", ".join(f"{k} {v:.1f} / {self.cpu_s.get(k, float('nan')):.1f} s" for k, v in self.timings_s.items())
        return (f"stage times (wall / CPU): {parts}; total {sum(self.timings_s.values()):.1f} / "
                f"{sum(self.cpu_s.values()):.1f} s")


def default_recordings_dir() -> Path:
    """The ``recordings/`` folder of a fieldkit checkout (beside the package), else ``./recordings``."""
    beside = Path(__file__).resolve().parent.parent / "recordings"
    return beside if beside.is_dir() else Path("recordings")


def run_demo(out_dir: str | Path, recordings: str | Path | None = None,
             progress: Callable[[int, int, str], None] | None = None, workers: int | None = None) -> DemoResult:
    """Run the whole day-after-the-trial job into ``out_dir`` (replaced as a whole when it completes).

    Args:
        out_dir: Output folder; an earlier demo there is replaced only once the new one is complete.
        recordings: Folder with ``paper_run/`` and ``excitation_run.mcap`` (default: the bundled ones).
        progress: Called as ``progress(step, steps, what)`` before each step.
        workers: Processes the calibration runs on, this one included (default :func:`default_workers`: the
            band is the same whatever the number). With 2 or more, the helpers start at once and load their
            modules while this process inspects, imports and identifies.
    """
    from fieldkit.atomic.owner import check_folder
    from fieldkit.atomic.store import replace_dir
    from fieldkit.atomic.temporaries import recover_hidden
    from fieldkit.io import open_recording
    from fieldkit.io.audit import inspect_recording
    from fieldkit.io.export import export_tables
    from fieldkit.results.types import DemoSummary
    from fieldkit.sysid import identify

    paper, excitation = bundled_recordings(recordings)
    out_dir = Path(out_dir)
    recover_hidden(out_dir)
    check_folder(out_dir, "demo")  # only an earlier demo fieldkit wrote, holding nothing else, is replaced
    say = progress or (lambda step, steps, what: None)
    clock = _StageClock(say)
    timed = clock.run

    def import_paper() -> Any:
        rec = open_recording([paper])
        export_tables(rec, tmp / "paper_run")
        return rec

    def identify_boat() -> Any:
        fitted_on = open_recording([excitation])
        fit = identify(fitted_on)
        fit.save(tmp / "identified.toml", source=str(excitation))
        return fitted_on

    # on a failure the helpers are stopped first, then the staging folder they wrote into is removed
    with replace_dir(out_dir, "demo") as tmp, _helpers(workers or default_workers()) as helpers:
        inspection = timed("inspect", 1, f"inspect {paper}", lambda: inspect_recording([paper]))
        logged = timed("import", 2, f"import {paper}", import_paper)
        fitted_on = timed("identify", 3, f"identify the boat from {excitation}", identify_boat)
        replay_progress = _replay_progress(say)
        replay, lines = timed("replay", 4, "replay the logged run with " + " and ".join(DEMO_CONTROLLERS)
                              + f" ({DEMO_ENSEMBLE} parameter sets from the identification's covariance, "
                              f"{DEMO_TWINS} calibration twins)",
                              lambda: _replay(logged, tmp / "identified.toml", tmp / "replay",
                                              out_dir / "identified.toml", replay_progress, helpers))
        DemoSummary(parts={"import": "paper_run", "identify": "identified.toml", "replay": "replay"},
                    identify_recording=str(excitation),
                    inspect={"format": inspection.get("format"), "message_count": inspection.get("message_count"),
                             "topics": len(inspection.get("topics") or [])},
                    replay=replay).save(tmp)
        timed("report", 5, "write the report and the Rerun recording",
              lambda: _report(tmp, out_dir, fitted_on, helpers))
    return DemoResult(out_dir, out_dir / "report" / "report.html", out_dir / "demo.rrd", out_dir / "identified.toml",
                      out_dir / "replay", replay, clock.timings, tuple(lines), clock.cpu)


def bundled_recordings(recordings: str | Path | None) -> tuple[Path, Path]:
    """The demo's two recordings, ``paper_run/`` and ``excitation_run.mcap``, both checked to exist."""
    rec_dir = Path(recordings) if recordings is not None else default_recordings_dir()
    paper, excitation = rec_dir / "paper_run", rec_dir / "excitation_run.mcap"
    for p in (paper, excitation):
        if not p.exists():
            raise ConfigError(f"the demo needs the bundled recording {p} (run it from a fieldkit checkout, or "
                              "regenerate the recordings with scripts/make_recordings.py)")
    return paper, excitation


@dataclass
class _StageClock:
    """Runs the demo's stages, saying what each starts and how long it took; keeps the times by stage [s]."""

    say: Callable[[int, int, str], None]
    timings: dict[str, float] = field(default_factory=dict)
    cpu: dict[str, float] = field(default_factory=dict)

    def run(self, name: str, step: int, what: str, fn: Callable[[], Any]) -> Any:
        self.say(step, _STEPS, what)
        start, start_cpu = time.perf_counter(), time.process_time()
        value = fn()
        self.timings[name] = round(time.perf_counter() - start, 3)
        self.cpu[name] = round(time.process_time() - start_cpu, 3)
        # every stage says how long it took; its CPU time is what it takes on an idle machine (one process)
        self.say(step, _STEPS, f"{name} done in {self.timings[name]:.1f} s (CPU {self.cpu[name]:.1f} s)")
        return value


def _replay_progress(say: Callable[[int, int, str], None]) -> Callable[[float], None]:
    """The replay's progress callback: no silent step."""
    quarters = [0]
    last = [time.perf_counter(), 0.0]

    def replay_progress(fraction: float) -> None:
        """No silent step: a line at every quarter of the replay (its end included), and one whenever 5 s
        passed without one."""
        q = min(4, int(4 * fraction + 1e-9))
        now = time.perf_counter()
        if q > quarters[0]:
            quarters[0] = q
            say(4, _STEPS, f"replay {25 * q} % done")
        elif now - last[0] >= _QUIET_S and fraction > last[1]:
            say(4, _STEPS, f"replay {100 * fraction:.0f} % done")
        else:
            return
        last[0], last[1] = now, fraction

    return replay_progress


def default_workers() -> int:
    """Processes the demo's calibration runs on, this one included: 2 on a machine with two cores or more
    (one helper: the twins' true runs beside the replay of the trial, then half of the twins' replays),
    else 1 (everything here, one after the other). The band is the same whatever the number."""
    from fieldkit.study.executor import default_workers as cores

    return min(2, cores())


def _helpers(workers: int) -> Any:
    """``workers - 1`` helper processes for the demo's calibration (a context giving None for one worker),
    started at once with their modules loaded in the background; closed (stopped, when the demo fails) on
    leaving the ``with``."""
    if workers < 2:
        return nullcontext(None)
    from fieldkit.study.beside import Beside
    from fieldkit.study.executor import ProcessPoolExecutor

    pool = ProcessPoolExecutor(workers - 1)
    Beside(pool, _warm_up, [None] * (workers - 1))  # nothing waits for it
    return pool


def _warm_up(_: Any) -> None:
    """A helper's first task: load what its work runs (while the demo inspects and imports): the
    calibration's runs, the replay's bags, the ``.rrd``."""
    import matplotlib.figure  # noqa: F401
    import rerun  # noqa: F401
    import rosbags.rosbag2  # noqa: F401
    import scipy.linalg.lapack  # noqa: F401  (the twin replays' zero-phase low-pass)
    import scipy.spatial  # noqa: F401  (their metrics' cross-track error)

    import fieldkit.control.registry  # noqa: F401
    import fieldkit.io.writers.bags  # noqa: F401
    import fieldkit.metrics  # noqa: F401
    import fieldkit.replay.current  # noqa: F401
    import fieldkit.replay.filters  # noqa: F401
    import fieldkit.replay.inertial  # noqa: F401
    import fieldkit.replay.lockstep  # noqa: F401
    import fieldkit.replay.trust  # noqa: F401
    import fieldkit.replay.twin_truth  # noqa: F401
    import fieldkit.replay.twins  # noqa: F401
    import fieldkit.report.recording_report  # noqa: F401
    import fieldkit.viz.rrd  # noqa: F401


def _report(tmp: Path, out_dir: Path, fitted_on: Any, helpers: Any) -> None:
    """The report of the demo folder ``tmp`` and its ``.rrd``: with a helper, the ``.rrd`` and the
    identification's figures are made there (from the folder's files) while this process draws the rest."""
    from fieldkit.report import render_report
    from fieldkit.study.beside import Beside, runs_elsewhere

    command = f"fieldkit demo --out {out_dir}"
    rrd = Beside(helpers, _demo_rrd, [(tmp, command)]) if runs_elsewhere(helpers) else None
    render_report(tmp, tmp / "report", rrd=None if rrd is not None else tmp / "demo.rrd", label=str(out_dir),
                  recording=fitted_on, command=command, executor=helpers)
    if rrd is not None:
        rrd.result()


def _demo_rrd(task: tuple[Path, str]) -> Path:
    """A helper's task: the demo folder's ``.rrd``, as :func:`fieldkit.report.render_report` writes it."""
    from fieldkit.report import write_result_rrd

    folder, command = task
    return write_result_rrd(folder, folder / "demo.rrd", command)


def _replay(logged: Any, params_file: Path, out: Path, final_params: Path,
            progress: Callable[[float], None] | None = None, executor: Any = None) -> tuple[dict[str, Any], list[str]]:
    """Closed-loop replay of the logged run under :data:`DEMO_CONTROLLERS` with the identified parameters.

    The disturbance the boat met is reconstructed from the log; the logged
    controller replayed the same way gives the closure error, and an ensemble
    of :data:`DEMO_ENSEMBLE` parameter sets drawn from the identification's
    covariance gives the parameter bands; :data:`DEMO_TWINS` calibration twins give the 95 % band of each
    difference and its verdict. Writes the replay result folder ``out``
    and returns its summary and its human-readable lines. ``final_params`` is
    where the parameter file will be once the demo folder is in place (the
    result names it, not the staging copy it was read from); ``progress`` gets the fraction done.
    """
    from dataclasses import replace

    from fieldkit.replay import replay

    result = replay(logged, DEMO_CONTROLLERS, params=params_file, t_start_s=DEMO_T_START_S, ensemble=DEMO_ENSEMBLE,
                    progress=progress, calibrate=DEMO_TWINS, executor=executor)
    result = replace(result, params=str(final_params))
    result.save(out, executor=executor)
    return dict(result.to_dict()), result.summary_lines()


#: Seconds of the paper run the precompile step replays: the demo's batches and settings, a short run.
_PRECOMPILE_WINDOW_S = 10.0


@dataclass(frozen=True)
class PrecompileResult:
    """What :func:`precompile_demo` found and built in the code cache.

    Attributes:
        cache: The code cache folder.
        built: Libraries compiled now (file names).
        cached: Libraries the cache held before (file names), all of them, not only the demo's.
        seconds: Wall time of the step [s].
    """

    cache: Path
    built: tuple[str, ...]
    cached: tuple[str, ...]
    seconds: float


def precompile_demo(recordings: str | Path | None = None, workers: int | None = None,
                    progress: Callable[[str, float], None] | None = None) -> PrecompileResult:
    """Build every compiled library ``fieldkit demo`` loads into the code cache, several compilers at once.

    The demo's own stages are run on its recordings with its settings (the identification, and the replay
    with its ensemble and twins on the first :data:`_PRECOMPILE_WINDOW_S` seconds of the run: the same
    batches and controllers, a shorter run), as tasks of
    :func:`~fieldkit.compile.codecache.run_parallel` (``workers`` threads, default one per core), so the
    compiler processes run side by side; a demo after it compiles nothing. Nothing is written outside the
    code cache. ``progress`` is called as ``progress(what, seconds)`` when each task is done.
    """
    from fieldkit.compile.codecache import cache_dir, run_parallel

    paper, excitation = bundled_recordings(recordings)
    cache = cache_dir()
    before = _libraries(cache)
    start = time.perf_counter()
    tasks = [("the replay's controllers and plants", lambda: _replay_skeleton(paper)),
             ("the identification's segment simulators", lambda: _identify_skeleton(excitation)),
             ("the calibration twins' plants", _twin_plants),
             ("the calibration twins' filter", lambda: _replay_skeleton(paper, twin=True))]

    def told(what: str, task: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            begin = time.perf_counter()
            task()
            if progress is not None:
                progress(what, time.perf_counter() - begin)
        return run

    run_parallel([told(what, task) for what, task in tasks], workers)
    after = _libraries(cache)
    return PrecompileResult(cache, tuple(sorted(after - before)), tuple(sorted(before)),
                            round(time.perf_counter() - start, 3))


def _libraries(cache: Path) -> set[str]:
    return {p.name for p in cache.glob("*.so")} if cache.is_dir() else set()


def _identify_skeleton(excitation: Path) -> None:
    """The demo's identification (its segment simulators are compiled on first use)."""
    from fieldkit.io import open_recording
    from fieldkit.sysid import identify

    identify(open_recording([excitation]))


def _replay_skeleton(paper: Path, twin: bool = False) -> None:
    """The demo's replay with its ensemble on a short window of the logged run, with the whole reference (the
    barrier's path is fitted to it and compiled into the filter); with ``twin``, as a twin log of its
    calibration sees the run (the reference the twins followed, no controller info), which builds the twins'
    filter. The calibration itself is left out (its plants: :func:`_twin_plants`)."""
    import numpy as np

    from fieldkit.io import open_recording
    from fieldkit.model.paramfile import ParameterFile
    from fieldkit.model.params import VesselParams
    from fieldkit.recording.recording import Recording
    from fieldkit.replay.calibrate import twin_log_reference
    from fieldkit.replay.counterfactual import logged_controller_name, replay_closed_loop

    rec = open_recording([paper])
    logged = logged_controller_name(rec)
    t0 = float(rec.table("state").index[0])
    short = rec.window(t0, t0 + _PRECOMPILE_WINDOW_S)
    if twin:
        tables = {**short.tables, "reference": twin_log_reference(rec, DEMO_CONTROLLERS, logged)}
        short = Recording(tables, {"controller": logged, "source": "twin"})
    else:
        short = replace(short, tables={**short.tables, "reference": rec.table("reference")})
    # a covariance to draw the ensemble from: the libraries do not depend on the parameters' values
    pfile = ParameterFile(VesselParams(), cov_names=("m11", "d11"), cov=np.diag([1e-4, 1e-4]))
    replay_closed_loop(short, DEMO_CONTROLLERS, parameters=pfile, logged_controller=logged, ensemble=DEMO_ENSEMBLE)


def _twin_plants() -> None:
    """The calibration twins' plants in their seeded water (one step), built while the replay compiles its
    controllers."""
    import numpy as np

    from fieldkit.sim import get_scenario
    from fieldkit.sim.loop import GeneratedDisturbance, HeldThrust, Plant, run_closed_loop

    runs = DEMO_TWINS * len(DEMO_CONTROLLERS)
    water = GeneratedDisturbance(get_scenario("paper").disturbance(list(range(runs))))
    run_closed_loop([Plant()] * runs, HeldThrust(np.zeros((runs, 1, 4))), water, None, np.zeros(6), 1)
