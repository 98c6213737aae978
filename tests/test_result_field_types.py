"""Every field fieldkit reads from ``result.json`` and ``audit.json``, wrong-typed, duplicated or missing (issue 16,
probe class 6): ``fieldkit report`` exits 0 with a complete report or 2 with one line — never 1, never a traceback.

The fields are one list, :data:`FIELDS`, found in the readers: ``report.headline``, ``report.result_report``,
``report.recording_report`` (``audit_section``, ``read_import_dir``), ``report.__init__`` (the kinds, the demo's
parts, the identify folder's parameter file) and ``io.owner`` (an existing ``--out`` folder's ``result.json``);
:func:`test_the_field_list_is_what_the_report_reads` checks the list against the fields the report actually reads
(every ``get`` and ``[]`` of the loaded dictionaries is recorded), so a field added to the readers and not to the
list fails. The report reads a ``result.json`` as its typed result (``fieldkit.results.types``): the typed result
is made of the loaded dictionary's own values, so the reads inside its fields (``typed.runs[...]``) are recorded
as before, and its ``from_dict`` reads every top-level key, so every top-level key of a base file is listed (an
attribute read of the typed result itself is not recorded apart). Every field gets every value of :data:`WRONG` (a string, a list, a boolean, null, the largest 64-bit
integer, NaN, a list nested 300 deep, an object), a duplicate of its key and its removal; the CLI runs in-process.

By default each field gets one of these in turn (``FIELDKIT_PROBE_ALL=1``: all of them). The matrix replaces only the figures' rasterisation (``figures._save``: the PNG encoding of a drawn figure, the
same for every case) by a fixed one-pixel PNG, so a thousand reports take a minute; the fields that reach a figure
(the window, the baseline, the bands, the controllers) are rerun with the real rasterisation in
:func:`test_fields_that_reach_a_figure_render_for_real`.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import reportkit

from fieldkit.cli import main

#: A damaged field must give a clear outcome, not a library's deprecation path that a future pandas turns into a
#: crash (a list of mismatched rows reached ``pd.DataFrame`` with only a Pandas4Warning).
pytestmark = [pytest.mark.filterwarnings("error::FutureWarning"), pytest.mark.filterwarnings("error::DeprecationWarning")]

#: (base folder, file in it, path of the field in the file); an int in the path is a list index.
FIELDS: list[tuple[str, str, tuple[str | int, ...]]] = [
    *[("replay", "result.json", p) for p in [
        ("kind",), ("t_start_s",), ("controllers",), ("controllers", 0), ("mode",), ("source",), ("logged_controller",), ("params",),
        ("ensemble",), ("stand_in",), ("closure_error_m",), ("disturbance_rms_error",), ("disturbance_rms_error", "X"),
        ("runs",), ("runs", "mpc-cbf"), ("runs", "mpc-cbf", "mae_m"), ("runs", "mpc-cbf", "effort_n"),
        ("runs", "mpc-cbf", "samples"), ("runs", "mpc-cbf", "rate_hz"), ("runs", "logged"), ("runs", "logged", "mae_m"),
        ("runs", "logged", "effort_n"), ("runs", "closure", "mae_m"), ("differences",), ("differences", "mpc-cbf"),
        ("differences", "mpc-cbf", "mae_pct"), ("differences", "mpc-cbf", "effort_pct"),
        ("differences", "mpc-cbf", "band95"), ("differences", "mpc-cbf", "band95", "mae_pct"),
        ("differences", "mpc-cbf", "band95", "mae_pct", 0), ("differences", "mpc-cbf", "band95", "effort_pct"),
        ("differences", "mpc-cbf", "band95", "effort_pct", 1),
        ("differences", "mpc-cbf", "median"), ("differences", "mpc-cbf", "median", "mae_pct"),
        ("differences", "mpc-cbf", "median", "effort_pct"), ("differences", "mpc-cbf", "verdict"),
        ("differences", "mpc-cbf", "verdict_effort"), ("differences", "mpc-cbf", "verdict_reason"),
        ("differences", "mpc-cbf", "band_method"), ("differences", "mpc-cbf", "mae_pct_vs_logged"),
        ("differences", "mpc-cbf", "effort_pct_vs_logged"), ("trust",), ("trust", "closure_error_vs_log_m"),
        ("trust", "noise_floor_m"), ("trust", "closure_limit_m"), ("trust", "trustworthy"), ("trust", "reasons"),
        ("trust", "reasons", 0), ("version",)]],
    *[("openloop", "result.json", p) for p in [
        ("mode",), ("runs", "mpc-cbf", "rms_diff_n"), ("runs", "mpc-cbf", "rms_diff_n", 0),
        ("runs", "mpc-cbf", "effort_n"), ("runs", "mpc-cbf", "logged_effort_n")]],
    *[("sweep", "result.json", p) for p in [
        ("kind",), ("rows",), ("rows", 0), ("rows", 0, "scale"), ("rows", 0, "seed"), ("rows", 0, "controller"),
        ("rows", 0, "mae_m"), ("rows", 0, "effort_n"), ("rows", 0, "relaxed_steps"), ("summary",),
        ("summary", "mean_mae_reduction_pct"), ("summary", "mean_effort_increase_pct"),
        ("summary", "fraction_cbf_better"), ("summary", "sign_test_p"), ("summary", "better"), ("summary", "pairs"),
        ("scenario",), ("duration_s",), ("version",), ("controllers",), ("scales",), ("seeds",), ("params",),
        ("rejected_task_files",), ("resumed",), ("t_start_s",), ("tasks",)]],
    *[("reproduce", "result.json", p) for p in [
        ("kind",), ("table",), ("table", 0), ("table", 0, "quantity"), ("table", 0, "fieldkit"), ("table", 0, "paper"),
        ("table", 0, "min"), ("table", 0, "max"), ("table", 0, "unit"), ("table", 1, "fieldkit"), ("single",),
        ("single", "mpc"), ("single_settings",), ("single_settings", "seeds"), ("t_start_s",), ("version",), ("sweep",),
        ("quick",), ("single_seeds",), ("sweep_settings",)]],
    *[("reproduce", "sweep/result.json", p) for p in [("kind",), ("rows",), ("rows", 0, "mae_m"), ("summary",)]],
    *[("demo", "result.json", p) for p in [
        ("kind",), ("parts",), ("parts", "import"), ("parts", "identify"), ("parts", "replay"),
        ("identify_recording",), ("version",), ("replay",), ("inspect",)]],
    *[("demo", "replay/result.json", p) for p in [("differences", "mpc-cbf", "mae_pct"), ("trust",), ("controllers",)]],
    *[("identify", "result.json", p) for p in [("kind",), ("params",), ("version",)]],
    *[("import", "audit.json", p) for p in [
        ("t0_ns",), ("paths",), ("paths", 0), ("topics",), ("topics", 0), ("topics", 0, "topic"),
        ("topics", 0, "msgtype"), ("topics", 0, "count"), ("topics", 0, "rate_hz"), ("topics", 0, "gaps"),
        ("topics", 0, "dropouts"), ("findings",), ("findings", 0), ("findings", 0, "severity"),
        ("findings", 0, "kind"), ("findings", 0, "topic"), ("findings", 0, "detail"), ("format",), ("duration_s",),
        ("message_count",), ("mapping",), ("capabilities",), ("capabilities", 0), ("capabilities", 0, "name"),
        ("capabilities", 0, "ok"), ("capabilities", 0, "detail"), ("capabilities", 0, "fix")]],
]


def _deep(n: int) -> Any:
    v: Any = []
    for _ in range(n):
        v = [v]
    return v


#: The wrong values every field gets.
WRONG: dict[str, Any] = {"string": "x", "list": [1, "a"], "bool": True, "null": None, "huge-int": 2**63 - 1,
                         "nan": math.nan, "deep": _deep(300), "object": {"a": 1}}


class _Dup:
    """An object written with one key twice (JSON allows the text; fieldkit must refuse or handle it)."""

    def __init__(self, pairs: list[tuple[str, Any]]) -> None:
        self.pairs = pairs


def _dumps(v: Any) -> str:
    if isinstance(v, _Dup):
        return "{" + ", ".join(f"{json.dumps(k)}: {_dumps(x)}" for k, x in v.pairs) + "}"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)}: {_dumps(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_dumps(x) for x in v) + "]"
    return json.dumps(v)  # NaN is written as the bare token NaN, as a hand edit or another program would


def _tampered(doc: Any, path: tuple[str | int, ...], how: str) -> str:
    """The text of ``doc`` with the field at ``path`` given the value ``WRONG[how]``, removed or duplicated."""
    doc = json.loads(json.dumps(doc))
    parent = doc
    for step in path[:-1]:
        parent = parent[step]
    last = path[-1]
    if how == "missing":
        if isinstance(last, int):
            del parent[last]
        else:
            parent.pop(last)
    elif how == "duplicate":
        if isinstance(last, int):
            parent.insert(last, parent[last])  # a list entry twice
        else:
            items = list(parent.items())
            at = next(i for i, (k, _) in enumerate(items) if k == last)
            items.insert(at + 1, (last, WRONG["string"]))
            dup = _Dup(items)
            if len(path) == 1:
                return _dumps(dup)
            grand = doc
            for step in path[:-2]:
                grand = grand[step]
            grand[path[-2]] = dup
    else:
        parent[last] = WRONG[how]
    return _dumps(doc)


def _with_verdicts(folder: Path) -> None:
    from fieldkit.results.files import read_result, write_result

    result = read_result(folder)
    result["differences"]["mpc-cbf"].update(reportkit.VERDICT_KEYS, band_method="twin calibration")
    result["trust"] = {**reportkit.TRUST, "closure_error_vs_log_m": 0.02}
    result["stand_in"] = True
    write_result(folder, "replay", {k: v for k, v in result.items() if k not in ("kind", "fieldkit_version")})


@pytest.fixture(scope="module")
def bases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One complete result folder of every kind the report reads."""
    from fieldkit.io.export import export_tables
    from fieldkit.results.files import read_result, write_result

    root = tmp_path_factory.mktemp("bases")
    replay, _ = reportkit.replay_folder(root, "replay")
    _with_verdicts(replay)
    openloop = root / "openloop"
    shutil.copytree(replay, openloop)
    (openloop / "ensemble.parquet").unlink()
    r = read_result(openloop)
    r.update(mode="open-loop", runs={n: {"rms_diff_n": [0.1, 0.2, 0.3, 0.4], "effort_n": 40.0, "logged_effort_n": 41.0}
                                     for n in ("closure", "mpc-cbf")})
    write_result(openloop, "replay", {k: v for k, v in r.items() if k not in ("kind", "fieldkit_version")})
    sweep, _ = reportkit.sweep_folder(root, "sweep")
    s = read_result(sweep)
    s["summary"].update(sign_test_p=0.03125, better=6, pairs=6)
    write_result(sweep, "sweep", {k: v for k, v in s.items() if k not in ("kind", "fieldkit_version")})
    reproduce, _ = reportkit.reproduce_folder(root)
    rp = read_result(reproduce)
    write_result(reproduce, "reproduce", {**{k: v for k, v in rp.items() if k not in ("kind", "fieldkit_version")},
                                          "t_start_s": 0.0})
    demo, _ = reportkit.demo_folder(root)
    dm = read_result(demo)
    dm["identify_recording"] = str(root / "no_such_recording.mcap")  # provenance; opened only when it exists
    write_result(demo, "demo", {k: v for k, v in dm.items() if k not in ("kind", "fieldkit_version")})
    identify = root / "identify"
    identify.mkdir()
    (identify / "params.toml").write_text(reportkit.IDENTIFIED_TOML)
    write_result(identify, "identify", {"params": "params.toml"})
    imp = root / "import"
    export_tables(reportkit.sim(1), imp)
    audit = json.loads((imp / "audit.json").read_text())
    audit.update(t0_ns=1_781_510_400_000_000_000, paths=[str(root / "no_such.mcap")], format="mcap", duration_s=20.0,
                 message_count=400,
                 topics=[{"topic": "/vessel/odom", "msgtype": "nav_msgs/msg/Odometry", "count": 200, "rate_hz": 10.0,
                          "gaps": 1, "dropouts": 0}],
                 findings=[{"severity": "warning", "kind": "gap", "topic": "/vessel/odom", "detail": "a 2 s gap"},
                           {"severity": "info", "kind": "rate", "topic": None, "detail": "10 Hz"}])
    (imp / "audit.json").write_text(json.dumps(audit))
    folders = {"replay": replay, "openloop": openloop, "sweep": sweep, "reproduce": reproduce, "demo": demo,
               "identify": identify, "import": imp}
    from fieldkit.results.types import load_result

    for folder in (*folders.values(), reproduce / "sweep", demo / "replay"):  # as fieldkit writes it: every typed key
        if (folder / "result.json").exists():
            load_result(folder).save(folder)
    for name, folder in folders.items():  # every base is itself a complete report
        assert main(["report", str(folder), "--out", str(root / f"{name}_report")]) == 0, name
    return folders


def _report(folder: Path, out: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The property: exit 0 and a complete report, or exit 2 and one ``fieldkit: error:`` line."""
    capsys.readouterr()
    code = main(["report", str(folder), "--out", str(out)])
    said = capsys.readouterr()
    err = said.err
    assert code in (0, 2), (code, err)
    assert "Traceback" not in err, err
    if code == 0:
        assert {p.name for p in out.iterdir()} >= {"report.html", "report.md", "report.json"}, (said, list(out.iterdir()))
        assert json.loads((out / "report.json").read_text())["sections"]
    else:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("fieldkit: error: "), err
        assert not out.exists()


def _case(bases: dict[str, Path], tmp_path: Path, base: str, file: str, path: tuple[str | int, ...],
          how: str) -> Path:
    folder = tmp_path / base
    shutil.copytree(bases[base], folder, symlinks=True)
    target = folder / file
    target.write_text(_tampered(json.loads(target.read_text()), path, how))
    return folder


HOW = (*WRONG, "missing", "duplicate")
#: ``FIELDKIT_PROBE_ALL=1``: every field with every wrong value, its duplicate and its removal (1 200 reports, about
#: ten minutes on two cores); by default each field gets one of them in turn, so every kind of damage meets about a
#: tenth of the fields and every field is damaged once (the whole matrix was run when the list was written).
ALL = os.environ.get("FIELDKIT_PROBE_ALL") == "1"
CASES = [(b, f, p, how) for i, (b, f, p) in enumerate(FIELDS) for j, how in enumerate(HOW)
         if ALL or j == i % len(HOW)]


def _id(case: tuple[str, str, tuple[str | int, ...], str]) -> str:
    b, f, p, how = case
    return f"{b}:{f.replace('/result.json', '/')}:{'.'.join(map(str, p))}:{how}"


@pytest.fixture()
def one_pixel_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    """The figures are drawn as always; only their PNG encoding is a fixed one-pixel image (see the module doc)."""
    from fieldkit.report import figures

    png = bytes.fromhex("89504e470d0a1a0a0000000d4948445200000001000000010806000000"
                        "1f15c4890000000d4944415478da63f8ffff3f0005fe02fea7d6a4b30000000049454e44ae426082")
    monkeypatch.setattr(figures, "_save", lambda fig, fmt: png)


@pytest.mark.parametrize("case", CASES, ids=[_id(c) for c in CASES])
def test_a_wrong_duplicate_or_missing_field_is_exit_0_or_one_line_exit_2(bases, tmp_path, capsys, one_pixel_figures,
                                                                          case):
    base, file, path, how = case
    _report(_case(bases, tmp_path, base, file, path, how), tmp_path / "rep", capsys)


FIGURE_FIELDS = [("replay", "result.json", p) for p in [
    ("t_start_s",), ("logged_controller",), ("controllers",), ("differences",),
    ("differences", "mpc-cbf", "band95", "mae_pct"), ("differences", "mpc-cbf", "band95", "mae_pct", 0),
    ("differences", "mpc-cbf", "band_method")]] + [("sweep", "result.json", ("rows", 0, "mae_m")),
                                                   ("reproduce", "result.json", ("t_start_s",))]
FIGURE_HOW = ("string", "bool", "huge-int", "list", "null", "missing")
FIGURE_CASES = [(b, f, p, how) for i, (b, f, p) in enumerate(FIGURE_FIELDS) for j, how in enumerate(FIGURE_HOW)
                if ALL or j % 3 == i % 3]


@pytest.mark.parametrize("case", FIGURE_CASES, ids=[_id(c) for c in FIGURE_CASES])
def test_fields_that_reach_a_figure_render_for_real(bases, tmp_path, capsys, monkeypatch, case):
    from fieldkit.report import figures

    monkeypatch.setattr(figures, "DPI", 30)  # rasterised for real, at a tenth of the pixels per side
    base, file, path, how = case
    _report(_case(bases, tmp_path, base, file, path, how), tmp_path / "rep", capsys)


class _Reads(dict):  # type: ignore[type-arg]
    """A dictionary that records the path of every key read from it (and from what it holds)."""

    def __init__(self, data: dict[str, Any], where: tuple[str | int, ...], log: set[tuple[str | int, ...]]) -> None:
        super().__init__({k: _track(v, (*where, k), log) for k, v in data.items()})
        self._where, self._log = where, log

    def __getitem__(self, key: Any) -> Any:
        self._log.add((*self._where, key))
        return super().__getitem__(key)

    def get(self, key: Any, default: Any = None) -> Any:
        self._log.add((*self._where, key))
        return super().get(key, default)

    def __iter__(self) -> Iterator[Any]:  # copies (dict(x), {**x}) read every key
        for k in super().__iter__():
            self._log.add((*self._where, k))
            yield k

    def items(self) -> Any:
        return [(k, self[k]) for k in super().keys()]

    def values(self) -> Any:
        return [self[k] for k in super().keys()]

    def keys(self) -> Any:
        return list(iter(self))


class _ReadList(list):  # type: ignore[type-arg]
    """A list that records the index of every entry read from it."""

    def __init__(self, data: list[Any], where: tuple[str | int, ...], log: set[tuple[str | int, ...]]) -> None:
        super().__init__(_track(x, (*where, i), log) for i, x in enumerate(data))
        self._where, self._log = where, log

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, int):
            self._log.add((*self._where, i % max(1, len(self))))
        return super().__getitem__(i)

    def __iter__(self) -> Iterator[Any]:
        for i, x in enumerate(super().__iter__()):
            self._log.add((*self._where, i))
            yield x


def _track(v: Any, where: tuple[str | int, ...], log: set[tuple[str | int, ...]]) -> Any:
    if isinstance(v, dict):
        return _Reads(v, where, log)
    if isinstance(v, list):
        return _ReadList(v, where, log)
    return v


def _general(path: tuple[str | int, ...]) -> tuple[str | int, ...]:
    """``path`` with the run, controller and list entry it names replaced by ``*`` (the matrix varies one of each)."""
    out = list(path)
    for i, step in enumerate(out):
        if isinstance(step, int) or (i == 1 and out[0] in ("runs", "differences", "single", "parts", "disturbance_rms_error")):
            out[i] = "*"
    return tuple(out)


def test_the_field_list_is_what_the_report_reads(bases, monkeypatch):
    """Every field the report reads from a base folder's result.json or audit.json is in :data:`FIELDS` (up to
    which run, controller or list entry it is), and every listed field is read: the list is the readers' own."""
    import fieldkit.inputs as inputs
    from fieldkit.report import build_report

    reads: set[tuple[str, str, tuple[str | int, ...]]] = set()
    base = {"name": ""}
    load_json = inputs.load_json

    def tracked_load_json(path: Any, *args: Any, **kw: Any) -> Any:
        data = load_json(path, *args, **kw)
        file = Path(path).resolve().relative_to(bases[base["name"]].resolve()).as_posix()
        if Path(file).name not in ("result.json", "audit.json"):
            return data
        log: set[tuple[str | int, ...]] = set()
        out = _track(data, (), log)
        logs.append((base["name"], file, log))
        return out

    logs: list[tuple[str, str, set[tuple[str | int, ...]]]] = []
    monkeypatch.setattr(inputs, "load_json", tracked_load_json)  # read_result and read_import_dir import it late
    for name in bases:
        base["name"] = name
        build_report(bases[name])
    for name, file, log in logs:
        reads |= {(name, file, _general(p)) for p in log if p != ("fieldkit_version",)}
    listed = {(b, f, _general(p)) for b, f, p in FIELDS}
    # the same reader on a nested or second copy: covered by the base that lists the field
    aliases = {("demo", "replay/result.json"): ("replay", "result.json"), ("openloop", "result.json"):
               ("replay", "result.json"), ("reproduce", "sweep/result.json"): ("sweep", "result.json"),
               ("demo", "paper_run/audit.json"): ("import", "audit.json")}
    reads = {r for r in reads if r not in listed and (*aliases.get(r[:2], r[:2]), r[2]) not in listed} | (reads & listed)
    unlisted = sorted("{}:{}:{}".format(b, f, ".".join(map(str, q))) for b, f, q in reads - listed)
    unread = sorted("{}:{}:{}".format(b, f, ".".join(map(str, q))) for b, f, q in listed - reads)
    assert (unlisted, unread) == ([], [])



def test_every_typed_attribute_the_report_reads_is_a_listed_field(bases, monkeypatch):
    """The typed result reads every top-level key when it loads, so the dictionary tracking above sees them all: an
    attribute the report reads whose key is absent from a base file (it silently gets its default) would escape the
    matrix. Here the attribute reads themselves are recorded, and each must be a field the matrix damages."""
    import dataclasses

    import fieldkit.results.types as types
    from fieldkit.report import build_report

    reads: set[tuple[str, str]] = set()
    for cls in types.RESULT_TYPES.values():
        names = {f.name for f in dataclasses.fields(cls)} | {n for n, v in vars(cls).items() if isinstance(v, property)}
        names -= {"extra", "version", "fieldkit_version"}

        def tracked(self: Any, name: str, _names: frozenset[str] = frozenset(names)) -> Any:
            if name in _names:
                reads.add((type(self).KIND, name))
            return object.__getattribute__(self, name)

        monkeypatch.setattr(cls, "__getattribute__", tracked)
    for folder in bases.values():
        build_report(folder)
    monkeypatch.undo()  # the bookkeeping below reads results unobserved

    def kind(base: str, file: str) -> str:
        return str(json.loads((bases[base] / file).read_text()).get("kind", ""))

    listed = {(kind(b, f), p[0]) for b, f, p in FIELDS if f.endswith("result.json") and p and isinstance(p[0], str)}
    assert reads, "no typed attribute was read: the tracking is broken"
    assert sorted(reads - listed) == []


OWNER_CASES = [(p, how) for p in (("kind",), ("fieldkit_version",)) for how in (*WRONG, "missing", "duplicate")]


@pytest.mark.parametrize("case", OWNER_CASES, ids=[f"{'.'.join(p)}:{how}" for p, how in OWNER_CASES])
def test_an_out_folder_with_a_tampered_result_json_is_replaced_or_refused_in_one_line(bases, tmp_path, case):
    """``--out`` of replay, sweep, reproduce and demo reads an existing folder's ``result.json`` (written before the
    ownership marker) to decide whether it may be replaced: a tampered one is a one-line refusal, never a crash."""
    from fieldkit.atomic.owner import MARKER_FILE, check_folder
    from fieldkit.errors import FieldkitError

    path, how = case
    folder = tmp_path / "sweep"
    shutil.copytree(bases["sweep"], folder)
    (folder / MARKER_FILE).unlink(missing_ok=True)  # an older result: only its result.json can say what it is
    (folder / "result.json").write_text(_tampered(json.loads((folder / "result.json").read_text()), path, how))
    try:
        assert check_folder(folder, "sweep") == folder
    except FieldkitError as err:
        assert "\n" not in str(err) and "cannot write" in str(err)
