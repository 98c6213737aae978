"""Outputs replace only what fieldkit wrote, survive SIGKILL and full disks, and honour the umask (issue 16).

One regression test per reproducer of the second hostile probe's output
classes: foreign files, folders, links and device nodes at an output path
(class 1); a SIGKILL between the renames of a folder swap (class 2); a full
disk while a ``.rrd`` or a report is written (class 3, as ``RLIMIT_FSIZE``:
a write past the limit fails with EFBIG, as one past a full disk fails with
ENOSPC); paths in a result that lead out of it, ``view`` of a garbage file
or with a display that does not answer, ``sweep --duration 0.1`` (class 10).
Every CLI case ends with exit 0 and a complete result or exit 2 and one
line, and touches nothing outside its output.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import reportkit

from fieldkit.atomic.temporaries import TMP_MARK
from fieldkit.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXCITATION = ROOT / "recordings" / "excitation_run.mcap"


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _one_error_line(code: int, err: str, *needles: str) -> str:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("fieldkit: error: "), (code, err)
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _tree(folder: Path) -> dict[str, bytes | str]:
    """Every entry below ``folder``: file bytes, a link's target, a device's kind."""
    out: dict[str, bytes | str] = {}
    for p in sorted(folder.rglob("*")):
        key = str(p.relative_to(folder))
        st = p.lstat()
        if stat.S_ISLNK(st.st_mode):
            out[key] = "link->" + os.readlink(p)
        elif stat.S_ISREG(st.st_mode):
            out[key] = p.read_bytes()
        elif not stat.S_ISDIR(st.st_mode):
            out[key] = f"node {stat.S_IFMT(st.st_mode)} {st.st_rdev}"
    return out


@pytest.fixture(scope="module")
def replay_result(tmp_path_factory) -> Path:
    folder, _ = reportkit.replay_folder(tmp_path_factory.mktemp("res"))
    return folder


# ---- class 1: an output replaces only an earlier output of its kind that fieldkit wrote ----

def test_report_rrd_never_overwrites_a_foreign_file(replay_result, tmp_path, capsys):
    notes, other = tmp_path / "notes.rrd", tmp_path / "other.rrd"
    notes.write_text("my notes, not a recording\n")
    shutil.copy(EXCITATION, other)  # someone's recording
    garbage = tmp_path / "magic.rrd"
    garbage.write_bytes(b"RRF2" + b"\x00" * 64)  # the magic alone does not make it fieldkit's
    before = _tree(tmp_path)
    for target in (notes, other, garbage):
        code, _, err = _cli(capsys, "report", replay_result, "--out", tmp_path / "rep", "--rrd", target)
        _one_error_line(code, err, str(target), "not a Rerun recording (.rrd) written by fieldkit")
    assert _tree(tmp_path) == before  # nothing written, not even the report folder


def test_report_rrd_replaces_its_own_earlier_recording(replay_result, tmp_path, capsys):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "runs.rrd"
    assert _cli(capsys, "report", replay_result, "--out", tmp_path / "rep", "--rrd", rrd)[0] == 0
    first = rrd.read_bytes()
    assert first[:4] == b"RRF2"
    code, _, err = _cli(capsys, "report", replay_result, "--out", tmp_path / "rep", "--rrd", rrd)
    assert code == 0, err
    assert rrd.read_bytes() != first  # a new recording (a new recording id), not the old file left alone
    marks = [c.to_record_batch().to_pydict() for c in RrdReader(str(rrd)).stream().to_chunks()
             if c.entity_path == "/__properties/fieldkit_output"]
    assert marks and marks[0]["written_by"] == [["fieldkit"]]


def test_report_out_never_deletes_a_folder_that_holds_other_files(replay_result, tmp_path, capsys):
    """The probe's case: a report.json beside a thesis.tex made `report --out` delete the thesis."""
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "report.json").write_text("{}")
    (thesis / "thesis.tex").write_text("\\documentclass{article}\n")
    before = _tree(tmp_path)
    code, _, err = _cli(capsys, "report", replay_result, "--out", thesis)
    _one_error_line(code, err, str(thesis), "thesis.tex", "did not write")
    assert _tree(tmp_path) == before
    # an earlier report is replaced, but not once a file of someone else's has been put into it
    rep = tmp_path / "rep"
    assert _cli(capsys, "report", replay_result, "--out", rep)[0] == 0
    assert json.loads((rep / ".fieldkit").read_text())["kind"] == "report"
    assert _cli(capsys, "report", replay_result, "--out", rep)[0] == 0
    (rep / "notes.txt").write_text("mine")
    code, _, err = _cli(capsys, "report", replay_result, "--out", rep)
    _one_error_line(code, err, "notes.txt", "move them out")
    assert (rep / "notes.txt").read_text() == "mine" and (rep / "report.html").is_file()


def test_a_result_folder_of_another_kind_is_never_replaced(replay_result, tmp_path, capsys):
    rep = tmp_path / "rep"
    assert _cli(capsys, "report", replay_result, "--out", rep)[0] == 0
    before = _tree(tmp_path)
    code, _, err = _cli(capsys, "import", EXCITATION, "--out", rep)
    _one_error_line(code, err, "it is a fieldkit report result")
    assert _tree(tmp_path) == before


def test_a_replay_folder_written_before_the_marker_is_still_replaced(replay_result, tmp_path, capsys):
    """Backward compatibility: a result.json of the right kind identifies an older result folder."""
    old = tmp_path / "old"
    shutil.copytree(replay_result, old)
    (old / ".fieldkit").unlink(missing_ok=True)
    from fieldkit.replay.result import check_replaceable

    check_replaceable(old, "replay")  # accepted
    (old / "thesis.tex").write_text("x")
    with pytest.raises(Exception, match="thesis.tex"):
        check_replaceable(old, "replay")


def test_map_out_never_overwrites_a_toml_it_did_not_write(tmp_path, capsys):
    pyproject = tmp_path / "pyproject.toml"
    pyproject.write_text('[project]\nname = "thesis"\n')
    params = tmp_path / "boat.toml"
    params.write_text("[vessel]\nm11 = 12.0\n")  # a hand-written parameter file parses as a mapping's TOML too
    before = _tree(tmp_path)
    for target in (pyproject, params):
        code, _, err = _cli(capsys, "map", EXCITATION, "--out", target)
        _one_error_line(code, err, str(target), "not a mapping file written by fieldkit")
    assert _tree(tmp_path) == before
    mine = tmp_path / "mapping.toml"
    assert _cli(capsys, "map", EXCITATION, "--out", mine)[0] == 0
    assert mine.read_text().splitlines()[0] == "# mapping file written by fieldkit"
    assert _cli(capsys, "map", EXCITATION, "--out", mine)[0] == 0  # its own earlier file is replaced
    legacy = tmp_path / "legacy.toml"  # the first line mappings had before the header
    legacy.write_text("# fieldkit topic mapping proposed for x.mcap (fieldkit 0.1 map).\nframe = \"enu\"\n")
    assert _cli(capsys, "map", EXCITATION, "--out", legacy)[0] == 0


def test_map_out_never_replaces_a_device_node(tmp_path, capsys):
    """The probe turned the system's /dev/null into a regular file; here a device node made in tmp_path."""
    node = tmp_path / "null"
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("making a character device needs root")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    before = _tree(tmp_path)
    for target in (node, fifo):
        for cmd in (["map", EXCITATION, "--out", target], ["report", EXCITATION, "--out", tmp_path / "r",
                                                           "--rrd", target]):
            code, _, err = _cli(capsys, *cmd)
            _one_error_line(code, err, str(target))
    assert _tree(tmp_path) == before
    assert stat.S_ISCHR(node.lstat().st_mode) and stat.S_ISFIFO(fifo.lstat().st_mode)


def test_identify_out_never_overwrites_a_hand_written_parameter_file(tmp_path, capsys):
    mine = tmp_path / "boat.toml"
    mine.write_text("# measured on the slipway\n[vessel]\nm11 = 12.0\n")
    before = _tree(tmp_path)
    code, _, err = _cli(capsys, "identify", EXCITATION, "--out", mine)
    _one_error_line(code, err, "not a parameter file written by fieldkit")
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("what", ["folder", "file", "bag"])
def test_an_output_that_is_a_symbolic_link_is_refused_and_left_alone(replay_result, tmp_path, capsys, what):
    """Documented rule: fieldkit never writes through or replaces a link named as an output."""
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    if what == "folder":
        link.symlink_to(real, target_is_directory=True)
        args = ["report", replay_result, "--out", link]
    elif what == "bag":  # a rosbag2 directory through a link to an empty folder
        link.symlink_to(real, target_is_directory=True)
        args = ["simulate", "--duration", "1", "--out", link]
    else:
        target = real / "mapping.toml"
        target.write_text("# mapping file written by fieldkit\n")
        link.symlink_to(target)
        args = ["map", EXCITATION, "--out", link]
    before = _tree(tmp_path)
    code, _, err = _cli(capsys, *args)
    _one_error_line(code, err, "symbolic link")
    assert _tree(tmp_path) == before


# ---- umask (issue 18) ----

@pytest.mark.parametrize("umask,file_mode,dir_mode", [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700)])
def test_outputs_honour_the_umask(replay_result, tmp_path, umask, file_mode, dir_mode):
    from fieldkit.atomic.store import atomic_write_text
    from fieldkit.report import render_report

    old = os.umask(umask)
    try:
        atomic_write_text(tmp_path / "a.json", "{}")
        render_report(replay_result, tmp_path / "rep", rrd=tmp_path / "r.rrd")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == file_mode
    assert stat.S_IMODE((tmp_path / "r.rrd").stat().st_mode) == file_mode
    assert stat.S_IMODE((tmp_path / "rep").stat().st_mode) == dir_mode
    assert stat.S_IMODE((tmp_path / "rep" / "figures").stat().st_mode) == dir_mode
    assert stat.S_IMODE((tmp_path / "rep" / "report.html").stat().st_mode) == file_mode


# ---- class 2: a SIGKILL between the renames of a folder swap ----

def _import_killed_between_renames(out: Path, hooks: Path, exchange: bool) -> None:
    """Run `import` into ``out``, SIGKILL it at the failpoint between the swap's renames."""
    code = ("import sys\n"
            + ("" if exchange else "import fieldkit.atomic.fsops as f\n"
                                   "f.exchange = lambda a, b: False  # a platform without renameat2\n")
            + "from fieldkit.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    env = {**os.environ, "FIELDKIT_FAILPOINT": f"store.between_renames:{hooks}"}
    proc = subprocess.Popen([sys.executable, "-c", code, "import", str(EXCITATION), "--out", str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    reached = hooks / "store.between_renames.reached"
    end = time.monotonic() + 120
    while not reached.exists():  # a handshake: the process stands at the failpoint, whatever the load
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < end, "the import never reached the swap"
        time.sleep(0.005)
    proc.kill()
    proc.communicate(timeout=300)
    assert proc.returncode == -signal.SIGKILL


@pytest.fixture(scope="module")
def earlier_import(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("imp") / "trial"
    assert main(["import", str(EXCITATION), "--out", str(out), "--rate", "2"]) == 0
    return out


def test_sigkill_during_an_atomic_exchange_leaves_a_complete_result(earlier_import, tmp_path):
    """renameat2(RENAME_EXCHANGE): at every instant the old or the new import is at the path."""
    out, hooks = tmp_path / "trial", tmp_path / "hooks"
    hooks.mkdir()
    shutil.copytree(earlier_import, out)
    old_rows = (out / "aligned.parquet").read_bytes()
    _import_killed_between_renames(out, hooks, exchange=True)
    assert (out / "audit.json").is_file() and (out / ".fieldkit").is_file()
    assert (out / "aligned.parquet").read_bytes() != old_rows  # the complete new import is in
    assert main(["import", str(EXCITATION), "--out", str(out)]) == 0


def test_sigkill_between_two_renames_is_recovered_by_the_next_run(earlier_import, tmp_path, capsys):
    """Without the exchange, the killed swap leaves the old import hidden; the next run puts it back."""
    out, hooks = tmp_path / "trial", tmp_path / "hooks"
    hooks.mkdir()
    shutil.copytree(earlier_import, out)
    before = _tree(out)
    _import_killed_between_renames(out, hooks, exchange=False)
    assert not out.exists()  # the window the probe found
    hidden = [p for p in tmp_path.iterdir() if TMP_MARK in p.name and "-old-" in p.name]
    assert len(hidden) == 1
    # the next run of any command that reads or writes the path restores it first: here a report
    code, _, err = _cli(capsys, "report", out, "--out", tmp_path / "rep")
    assert code == 0, err
    assert _tree(out) == before  # the previous import, byte for byte
    assert main(["import", str(EXCITATION), "--out", str(out)]) == 0
    assert not [p for p in tmp_path.iterdir() if TMP_MARK in p.name and "-old-" in p.name]


# ---- class 3: a full disk ----

def _limited(limit_bytes: int, *args: object) -> subprocess.CompletedProcess:
    """The CLI with every file it writes capped at ``limit_bytes`` (EFBIG past it, as ENOSPC on a full disk)."""
    code = ("import resource, signal, sys\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit_bytes}, {limit_bytes}))\n"
            "from fieldkit.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def test_full_disk_while_the_rrd_is_written_keeps_the_old_one(replay_result, tmp_path, capsys):
    rrd = tmp_path / "runs.rrd"
    assert _cli(capsys, "report", replay_result, "--out", tmp_path / "rep", "--rrd", rrd)[0] == 0
    before = _tree(tmp_path)
    assert rrd.stat().st_size > 100_000
    res = _limited(100_000, "report", replay_result, "--out", tmp_path / "rep", "--rrd", rrd)
    _one_error_line(res.returncode, res.stderr, str(rrd), "File too large")
    assert _tree(tmp_path) == before  # the old .rrd byte for byte, no truncated file, no temporary


def test_full_disk_while_a_report_is_written_keeps_the_old_one(replay_result, tmp_path, capsys):
    rep = tmp_path / "rep"
    assert _cli(capsys, "report", replay_result, "--out", rep)[0] == 0
    before = _tree(tmp_path)
    assert (rep / "report.html").stat().st_size > 100_000
    res = _limited(100_000, "report", replay_result, "--out", rep)
    _one_error_line(res.returncode, res.stderr, str(rep), "File too large")
    assert _tree(tmp_path) == before


# ---- class 10: paths in a result, view, sweep options ----

@pytest.mark.parametrize("name", ["/etc/passwd", "../outside.toml", "link/passwd"])
def test_report_reads_only_files_inside_the_result(tmp_path, capsys, name):
    outside = tmp_path / "outside.toml"
    outside.write_text("secret = 'do not show'\n")
    demo = tmp_path / "demo"
    demo.mkdir()
    (demo / "link").symlink_to("/etc", target_is_directory=True)
    (demo / "result.json").write_text(json.dumps({"kind": "demo", "fieldkit_version": "0", "parts":
                                                  {"identify": name}}))
    code, out, err = _cli(capsys, "report", demo, "--out", tmp_path / "rep")
    _one_error_line(code, err, "not a relative path inside the folder")
    assert "root:" not in out + err and "do not show" not in out + err
    assert not (tmp_path / "rep").exists()


def test_view_refuses_a_file_that_is_not_a_rerun_recording(tmp_path, capsys):
    fake = tmp_path / "fake.rrd"
    fake.write_text("not a recording")
    code, _, err = _cli(capsys, "view", fake)
    _one_error_line(code, err, "not a Rerun recording", "RRF2")


def test_view_does_not_claim_a_viewer_opened_without_a_display_server(replay_result, tmp_path, capsys,
                                                                      monkeypatch):
    from fieldkit.viz import view

    rrd = tmp_path / "r.rrd"
    assert _cli(capsys, "report", replay_result, "--out", tmp_path / "rep", "--rrd", rrd)[0] == 0
    monkeypatch.setenv("DISPLAY", ":4711")  # set, but no X server listens there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(view, "rerun_executable", lambda: "/bin/true")  # a viewer is installed
    code, out, _ = _cli(capsys, "view", rrd)
    assert code == 0 and "no display server answers" in out and "opened" not in out


def test_sweep_duration_too_short_to_score_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "sw"
    code, _, err = _cli(capsys, "sweep", "--out", out, "--duration", "0.1", "--scales", "1", "--controllers",
                        "mpc", "--workers", "1")
    _one_error_line(code, err, "at least 0.2 s")
    assert not out.exists()
