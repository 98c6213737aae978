"""Nothing lost, nothing half-written (issue 12 item 5), by fault injection at the last moment.

For every kind of output (text/JSON, parquet, ``result.json``, parameter
TOML, ``.rrd``, a stored recording, an import folder, a bag) a first version
is written, then a second write is interrupted (``KeyboardInterrupt``, as
SIGINT/SIGTERM raise it in the CLI) or fails (``OSError``) exactly when the
finished file or folder is renamed onto the target. The first version must
still be there byte for byte, no temporary may be left, and writing again
must work. For folders the interrupt lands between "move the old folder
aside" and "move the new one in": the old folder must come back.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest

from fieldkit.atomic.store import atomic_parquet, atomic_write_text
from fieldkit.atomic.temporaries import TMP_MARK
from fieldkit.control.baseline import BaselineController
from fieldkit.errors import ConfigError
from fieldkit.model.params import VesselParams
from fieldkit.recording.store import load_recording, save_recording
from fieldkit.results.files import read_result, write_result
from fieldkit.sim import get_scenario, simulate


@pytest.fixture(scope="module")
def run():
    return simulate(BaselineController(), get_scenario("calm"), duration_s=3.0, seed=4)


def _snapshot(path: Path) -> dict[str, bytes]:
    if path.is_file():
        return {path.name: path.read_bytes()}
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if TMP_MARK in p.name)


def _fail_when_renamed_onto(monkeypatch, target: Path, exc: BaseException, exchange: bool = True) -> None:
    """Make the first rename of a finished temporary onto ``target`` raise ``exc`` (os.replace, os.rename and
    the atomic exchange of folders, :func:`fieldkit.atomic.fsops.exchange`).

    Only the first: the CLI turns one signal into one exception, and a restoring rename must be allowed.
    Without ``exchange`` the platform is made one that cannot exchange (the swap's two renames are used).
    """
    from fieldkit.atomic import fsops

    fired: list[bool] = []
    real_exchange = fsops.exchange

    def exchange_hooked(a, b):
        if not exchange:
            return False
        if not fired and Path(b).resolve() == target.resolve():
            fired.append(True)
            raise exc
        return real_exchange(a, b)

    monkeypatch.setattr(fsops, "exchange", exchange_hooked)
    for name in ("replace", "rename"):
        real = getattr(os, name)

        def hooked(src, dst, *args, _real=real, **kwargs):
            if not fired and Path(dst).resolve() == target.resolve():
                fired.append(True)
                raise exc
            return _real(src, dst, *args, **kwargs)

        monkeypatch.setattr(os, name, hooked)


def _writers(run) -> dict[str, tuple[str, Callable[[Path, int], object]]]:
    """kind -> (target name, write(target, version))."""
    from fieldkit.io.export import export_tables
    from fieldkit.viz import write_rrd

    def params(path: Path, v: int) -> object:
        return VesselParams(m11=20.0 + v).save(path)

    def rrd(path: Path, v: int) -> object:
        return write_rrd(path, {f"run{v}": run})

    def imported(path: Path, v: int) -> object:
        return export_tables(run, path, rate_hz=5.0 * v)

    return {
        "text": ("notes.json", lambda p, v: atomic_write_text(p, f'{{"v": {v}}}')),
        "parquet": ("table.parquet", lambda p, v: atomic_parquet(pd.DataFrame({"a": [float(v)] * 3}), p)),
        "result": ("res", lambda p, v: (p.mkdir(exist_ok=True), write_result(p, "demo", {"v": v}))),
        "params": ("params.toml", params),
        "rrd": ("runs.rrd", rrd),
        "recording": ("stored", lambda p, v: save_recording(run.with_meta(version=v), p)),
        "import": ("imp", imported),
    }


KINDS = ["text", "parquet", "result", "params", "rrd", "recording", "import"]


@pytest.mark.parametrize("swap", ["exchange", "two-renames"])
@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError(28, "No space left on device")],
                         ids=["interrupt", "disk-full"])
@pytest.mark.parametrize("kind", KINDS)
def test_failed_rewrite_keeps_the_previous_output(kind, exc, swap, run, tmp_path, monkeypatch):
    name, write = _writers(run)[kind]
    target = tmp_path / name
    write(target, 1)
    before = _snapshot(target)
    rename_target = target / "result.json" if kind == "result" else target
    with monkeypatch.context() as m:
        _fail_when_renamed_onto(m, rename_target, exc, exchange=swap == "exchange")
        with pytest.raises((KeyboardInterrupt, ConfigError, OSError)):
            write(target, 2)
    assert _snapshot(target) == before
    assert _temporaries(tmp_path) == []
    write(target, 2)  # and a rerun replaces it
    assert _snapshot(target) != before and _temporaries(tmp_path) == []


def test_rewritten_outputs_hold_the_new_version(run, tmp_path):
    """The control of the test above: the second version really differs and reads back."""
    w = _writers(run)
    for kind in ("result", "recording", "import"):
        name, write = w[kind]
        write(tmp_path / name, 1)
        write(tmp_path / name, 2)
    assert read_result(tmp_path / "res")["v"] == 2
    assert load_recording(tmp_path / "stored").meta["version"] == 2
    assert len(pd.read_parquet(tmp_path / "imp" / "aligned.parquet")) == 30  # 30 control steps at 10 Hz, not 15 at 5


@pytest.mark.parametrize("fmt", ["rosbag2-mcap", "mcap", "ros1"])
def test_interrupted_bag_write_leaves_nothing(fmt, run, tmp_path, monkeypatch):
    from fieldkit.io.writers import output_path, write_recording

    target = output_path(tmp_path / "bag", fmt)
    with monkeypatch.context() as m:
        _fail_when_renamed_onto(m, target, KeyboardInterrupt())
        with pytest.raises(KeyboardInterrupt):
            write_recording(run, tmp_path / "bag", format=fmt)
    assert list(tmp_path.iterdir()) == []  # no bag, no half bag, no staging folder
    assert write_recording(run, tmp_path / "bag", format=fmt) == target and target.exists()


def test_failed_reimport_keeps_the_previous_import(run, tmp_path):
    """A re-import that cannot produce an aligned table fails without touching the earlier import."""
    from fieldkit.errors import RecordingError
    from fieldkit.io.export import export_tables
    from fieldkit.recording.recording import Recording

    out = tmp_path / "imp"
    export_tables(run, out)
    before = _snapshot(out)
    with pytest.raises(ConfigError, match="rate"):
        export_tables(run, out, rate_hz=1e300)
    no_state = Recording({"thrust": run.table("thrust")}, dict(run.meta))
    with pytest.raises(RecordingError, match="earlier import .* is kept"):
        export_tables(no_state, out)
    assert _snapshot(out) == before and _temporaries(tmp_path) == []
    with pytest.raises(RecordingError, match="role tables and the audit are in"):  # a new folder gets them
        export_tables(no_state, tmp_path / "fresh")
    assert sorted(p.name for p in (tmp_path / "fresh").iterdir()) == [".fieldkit", "audit.json", "thrust.parquet"]


def test_identify_never_replaces_its_input_or_a_foreign_file(tmp_path):
    from fieldkit.sysid.result import check_parameter_target

    notes = tmp_path / "notes.toml"
    notes.write_text("title = 'field notes, not parameters'\n")
    with pytest.raises(ConfigError, match="not a parameter file"):
        check_parameter_target(notes)
    VesselParams().save(tmp_path / "p.toml")
    assert check_parameter_target(tmp_path / "p.toml") == tmp_path / "p.toml"  # an earlier file may be replaced


def test_only_stale_temporaries_of_the_target_are_removed(tmp_path):
    import subprocess
    import sys
    import time

    from fieldkit.atomic.temporaries import remove_stale_temporaries

    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(done.stdout)
    old = time.time() - 3600
    names = {"stale": f".run{TMP_MARK}{dead}-a1", "young": f".run{TMP_MARK}{dead}-b2",
             "live": f".run{TMP_MARK}{os.getpid()}-c3", "other": f".other{TMP_MARK}{dead}-d4"}
    for key, name in names.items():
        (tmp_path / name).mkdir()
        if key != "young":
            os.utime(tmp_path / name, (old, old))
    assert remove_stale_temporaries(tmp_path / "run") == [tmp_path / names["stale"]]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(n for k, n in names.items() if k != "stale")
