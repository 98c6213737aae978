"""``fieldkit import`` without the CLI framework: its command line read by hand, its body and its output.

``import`` is the command run on every new bag, so its start-up counts. Typer
coerces every option value through a pydantic adapter (pydantic, then typer's
adapters: about 0.15 s before the first byte is read), and its own import is
another 0.06 s. :func:`parse_import` reads a *well-formed* ``import`` command
line into the command's keyword arguments with nothing but the standard
library; anything else (``--help``, an unknown or repeated flag, a flag
without its value, a number that is not plainly written) gives ``None`` and
goes through typer like every other command, with typer's usage errors. The
flags are the ones :mod:`fieldkit.cli.cmd_import` declares
(tests/test_cli_import.py checks both lists are the same).

:func:`run_import` is the command's body, shared by both paths. For a process that runs one
import, :func:`prepare_process` tunes the allocator and numpy's BLAS threads before it and
:func:`leave_now` ends the process after it without the interpreter's teardown (see each).
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["IMPORT_ROLES", "IMPORT_OPTIONS", "IMPORT_SWITCHES", "parse_import", "run_import", "prepare_process",
           "keep_freed_memory", "one_blas_thread", "leave_now"]

#: The role flags of ``import`` (``--odom TOPIC`` ...), in the order the command lists them.
IMPORT_ROLES: tuple[str, ...] = ("odom", "pose", "twist", "thrust", "reference", "imu")
#: Flags that take a value -> (keyword argument, conversion).
IMPORT_OPTIONS: dict[str, tuple[str, str]] = {
    "--out": ("out", "path"), "--mapping": ("mapping", "path"), "--rate": ("rate", "float"),
    "--max-gap": ("max_gap", "float"), **{f"--{r}": (r, "str") for r in IMPORT_ROLES}}
#: Flags without a value -> keyword argument.
IMPORT_SWITCHES: dict[str, str] = {"--json": "json_out"}

#: a number as a person writes one (no sign, no underscore, no inf/nan: those go through typer)
_PLAIN_NUMBER = re.compile(r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def _value(kind: str, text: str) -> Any:
    if kind == "path":
        return Path(text)
    if kind == "float":
        return float(text) if _PLAIN_NUMBER.fullmatch(text) else None
    return text


def parse_import(args: Sequence[str]) -> dict[str, Any] | None:
    """The keyword arguments of :func:`run_import` for a well-formed ``[--debug] import ...`` line, else None."""
    args = list(args)
    if args[:1] == ["--debug"]:
        args = args[1:]
    if args[:1] != ["import"]:
        return None
    got: dict[str, Any] = {}
    paths: list[Path] = []
    rest = args[1:]
    i = 0
    while i < len(rest):
        arg = rest[i]
        i += 1
        if not arg.startswith("-"):
            if not arg:
                return None
            paths.append(Path(arg))
            continue
        flag, eq, inline = arg.partition("=")
        if flag in IMPORT_SWITCHES and not eq:
            name, value = IMPORT_SWITCHES[flag], True
        elif flag in IMPORT_OPTIONS:
            if not eq:
                if i >= len(rest):
                    return None
                inline, i = rest[i], i + 1
            name, kind = IMPORT_OPTIONS[flag]
            if not inline or inline.startswith("-"):
                return None
            value = _value(kind, inline)
            if value is None:
                return None
        else:
            return None  # --help, `--`, a short or unknown flag: typer answers
        if name in got:
            return None
        got[name] = value
    if not paths or "out" not in got:
        return None
    roles = {r: got.pop(r, None) for r in IMPORT_ROLES}
    return {"paths": paths, "out": got["out"], "mapping": got.get("mapping"), "rate": got.get("rate"),
            "max_gap": got.get("max_gap"), "json_out": bool(got.get("json_out", False)), "roles": roles}


def run_import(paths: list[Path], out: Path, mapping: Path | None, rate: float | None, max_gap: float | None,
               json_out: bool, roles: dict[str, str | None] | None) -> None:
    """Import a recording into ``out``: messages on stderr, the summary (or its JSON) on stdout.

    The cyclic garbage collector is paused meanwhile (and its state restored): importing numpy, pyarrow
    and the readers, then building the tables, allocates enough objects for about seventy collections,
    which find next to nothing (the tables are arrays; payloads are views) and cost the command about
    a tenth of its start-up.
    """
    import gc

    was = gc.isenabled()
    gc.disable()
    try:
        _run_import(paths, out, mapping, rate, max_gap, json_out, roles)
    finally:
        if was:
            gc.enable()


def _run_import(paths: list[Path], out: Path, mapping: Path | None, rate: float | None, max_gap: float | None,
                json_out: bool, roles: dict[str, str | None] | None) -> None:
    from fieldkit.cli.common import (
        check_output,
        finding_line,
        option_in_range,
        print_capabilities,
        print_json,
        topic_mapping,
    )
    from fieldkit.io.capability import Capability, CapabilityTable
    from fieldkit.io.export import MAX_GAP_S, MAX_RATE_HZ, check_export_dir, write_import
    from fieldkit.io.importer import read_tables
    from fieldkit.io.state import state_source_lines
    from fieldkit.safe_text import escape

    option_in_range("--rate", rate, 0, MAX_RATE_HZ, "Hz", low_open=True)  # before reading the recording
    option_in_range("--max-gap", max_gap, 0, MAX_GAP_S, "s", low_open=True)
    check_output(out, [*paths, mapping])
    check_export_dir(out)
    rec = read_tables(paths, topic_mapping(mapping, **(roles or {})))  # numpy columns: no DataFrame is built
    for line in rec.meta.get("mapping_description", ()):  # the roles used (guessed or mapped) and notes
        print(f"fieldkit: {escape(line)}", file=sys.stderr)
    for line in state_source_lines(rec.meta.get("state_sources", {})):
        print(f"fieldkit: {escape(line)}", file=sys.stderr)
    summary = write_import(rec, out, rate, max_gap)
    if json_out:
        print_json(summary.to_dict())
        return
    worst = [f for f in summary.findings if f["severity"] != "info"]
    print(f"wrote {summary.rows} rows x {len(summary.columns)} columns ({summary.duration_s:.2f} s) and "
          f"{len(summary.files) - 1} more files to {out}; {len(worst)} warning/error findings (audit.json)")
    for f in worst:
        print(finding_line(f))
    print_capabilities(CapabilityTable(tuple(Capability(**c) for c in summary.capabilities)))


#: glibc's mallopt parameters (malloc.h): the size from which a block is mapped on its own, the free top kept
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
#: blocks up to this size come from the heap and are reused once freed (the import's largest is tens of MB)
KEEP_FREED_BYTES = 1 << 30


def keep_freed_memory() -> bool:
    """Let this process reuse the memory it frees (glibc only): True when the allocator was told so.

    For the process that runs one ``fieldkit import`` (called before it starts). By default glibc maps
    every large block (the window copies, the payload matrices, the covariance columns: megabytes each)
    from the kernel on its own and unmaps it when freed, so the next one is faulted in and zeroed again,
    page by page; with both thresholds at :data:`KEEP_FREED_BYTES` those blocks come from the heap and a
    freed one is reused as it is. About 8 000 fewer page faults and 5 % of the command's CPU on the 1 GB
    bench files, for a peak RSS of about 250 instead of 206 MiB. Elsewhere (no glibc) it does nothing.
    """
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(_M_MMAP_THRESHOLD, KEEP_FREED_BYTES)) and bool(mallopt(_M_TRIM_THRESHOLD, KEEP_FREED_BYTES))


def one_blas_thread() -> bool:
    """Start numpy's BLAS with no worker threads (``OPENBLAS_NUM_THREADS=1`` unless set): True if it took effect.

    For the process that runs one ``fieldkit import`` or ``fieldkit demo``, before numpy is imported (later
    it changes nothing, and it returns False). The import does no linear algebra, but OpenBLAS starts a worker per further
    core when numpy is imported, and each spins for a while before it sleeps: CPU taken from the command
    and whatever else shares the cores (about 5 % of the command's CPU on the 1 GB bench files).
    """
    if "numpy" in sys.modules or "OPENBLAS_NUM_THREADS" in os.environ:
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    return True


def prepare_process() -> None:
    """Tune the process that runs one ``fieldkit import`` before it: :func:`keep_freed_memory`, :func:`one_blas_thread`."""
    keep_freed_memory()
    one_blas_thread()


def leave_now(code: int) -> None:
    """End this process with ``code`` at once, once its output is flushed; return if it cannot be flushed.

    For the process that ran one ``fieldkit import`` (the console script or ``python -m fieldkit``), after
    the command returned: its files are written, flushed to the disk and published (the folder swap), and
    nothing is left running (the flushing threads are joined). What the interpreter would still do is tear
    itself down: a last cyclic collection over every object of numpy, pyarrow and rosbags, then freeing
    each module, array and memory map one by one, about 45 ms of CPU on the 1 GB bench files (6-7 % of
    the command), for memory the kernel takes back at once at exit. ``os._exit`` skips that (and the
    ``atexit`` handlers: none of fieldkit's import path registers one). It returns, and the normal exit
    follows, when stdout or stderr cannot be flushed (a closed pipe: the exit reports it as before) and
    when a profiler, tracer or coverage runs in the process (``python -m cProfile -m fieldkit import``
    writes its profile at the normal exit).
    """
    if sys.getprofile() is not None or sys.gettrace() is not None or "coverage" in sys.modules:
        return
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        return
    os._exit(code)
