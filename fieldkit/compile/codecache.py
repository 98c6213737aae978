"""Compiled casadi functions, cached on disk, called without per-call conversions.

casadi generates C for a :class:`casadi.Function`; gcc turns it into a shared
library (seconds). The library is cached under a key that hashes the
function's serialised expression graph, the casadi version and the compiler
command, so the second construction of the same controller loads it from
disk. The code is compiled for the host CPU (``-march=native``, portable
flags when the compiler refuses it), so the key also holds the CPU's
instruction-set flags: a cache shared between different machines keeps one
library per CPU type. The cache directory is, in order: ``$FIELDKIT_CACHE_DIR``,
``$XDG_CACHE_HOME/fieldkit``, ``~/.cache/fieldkit``.

:class:`NumericFunction` binds NumPy buffers to the function's inputs and
outputs once; every call then costs one ctypes call instead of casadi's
conversion of NumPy arrays to ``DM`` on every call. Without
a compiler it falls back to casadi's virtual machine behind the same
interface (slower, same numbers).

Concurrent builders (threads of :func:`run_parallel`, sweep workers, two
``fieldkit`` commands) are safe: a library is built in a private temporary
folder and renamed into place atomically, and the build of one library holds
a lock file beside it (``flock``), so a second builder of the same library
waits for the first and loads its result instead of compiling it again.
:func:`run_parallel` runs build tasks on a small thread pool: the compiler
runs as a subprocess, so two builds use two cores.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from fieldkit.cachedir import cache_dir
from fieldkit.errors import CompileError

__all__ = ["cache_dir", "compile_function", "numeric_function", "NumericFunction", "CompiledFunction",
           "VirtualMachineFunction", "CODEGEN_VERSION", "run_parallel", "compile_workers"]

T = TypeVar("T")

#: Bump when the generated code or its calling convention changes.
CODEGEN_VERSION = "1"
#: Compiler flags, tried in order: tuned for the host CPU, then portable (a compiler without -march=native).
FAST_FLAGS = (("-O3", "-march=native", "-fPIC", "-shared"), ("-O3", "-fPIC", "-shared"))
#: For large generated functions where -O3 compiles several times longer for little gain.
QUICK_FLAGS = (("-O2", "-fPIC", "-shared"),)


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "gcc"))


@functools.lru_cache(maxsize=1)
def _machine() -> str:
    """What ``-march=native`` depends on: the architecture and the CPU's instruction-set flags."""
    flags = ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith(("flags", "Features")):
                    flags = line
                    break
    except OSError:
        pass
    return f"{platform.machine()}|{platform.processor()}|{flags}"


@functools.lru_cache(maxsize=64)  # a sweep builds the same controller a hundred times: hash its graph once
def _cache_key(graph: str, compiler: str, flags: tuple[str, ...], extra_source: str = "") -> str:
    import casadi as ca

    h = hashlib.sha256()
    parts = (CODEGEN_VERSION, str(getattr(ca, "__version__", "")), compiler, " ".join(flags), _machine(), graph)
    for part in parts + ((extra_source,) if extra_source else ()):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


@functools.lru_cache(maxsize=16)
def _serialized(fn: Any) -> str:
    """``fn.serialize()`` (the cache key's graph; ~20 ms for the RTI QP), once per Function object.

    A casadi Function is immutable and hashes by identity; the memo holds the object, so its identity
    cannot be reused while it is cached. The RTI builder is memoised too, so every controller of a
    sweep finds its library without serialising the graph again.
    """
    return str(fn.serialize())


def compile_function(fn: Any, directory: Path | None = None,
                     flag_sets: tuple[tuple[str, ...], ...] = FAST_FLAGS, extra_source: str = "") -> Path:
    """The shared library of ``fn`` (a casadi Function): from the cache, or generated and compiled now.

    ``extra_source`` is C appended to casadi's generated file (it may call ``fn`` by its name); it is part
    of the cache key. Raises :class:`CompileError` when no C compiler is found or compilation fails.
    """
    compiler = _compiler()
    if compiler is None:
        raise CompileError(f"no C compiler found (set CC or install gcc) to compile {fn.name()}")
    directory = Path(directory) if directory is not None else cache_dir()
    graph = _serialized(fn)
    targets = [directory / f"{fn.name()}-{_cache_key(graph, compiler, flags, extra_source)}.so" for flags in flag_sets]
    for target in targets:
        if target.exists():
            return target
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CompileError(f"cannot create the code cache {directory}: {err.strerror or err}; "
                              "set FIELDKIT_CACHE_DIR to a writable directory") from err
    with _build_lock(targets[0]):
        for target in targets:  # built by another thread or process while this one waited
            if target.exists():
                return target
        return _build(fn, directory, compiler, flag_sets, targets, extra_source)


@contextlib.contextmanager
def _build_lock(target: Path) -> Iterator[None]:
    """Hold ``<target>.lock`` (``flock``) while the library is built: one builder per library at a time, across
    threads and processes. Without ``fcntl`` (or on a file system without locks) the build goes unlocked: the
    atomic rename alone keeps the cache sound, a second builder merely compiles the same library again."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    try:
        fh = open(target.with_name(target.name + ".lock"), "a")
    except OSError:
        yield
        return
    with fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX)
        except OSError:
            pass
        yield  # closing the file releases the lock


def _build(fn: Any, directory: Path, compiler: str, flag_sets: tuple[tuple[str, ...], ...], targets: list[Path],
           extra_source: str) -> Path:
    """Generate ``fn``'s C and compile it with the first flag set the compiler accepts, into its target."""
    import casadi as ca

    errors = []
    with tempfile.TemporaryDirectory(dir=directory, prefix=".build-") as tmp:
        stem = f"fk_{fn.name()}"
        gen = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
        gen.add(fn)
        gen.generate(tmp + os.sep)
        if extra_source:
            with open(Path(tmp) / f"{stem}.c", "a") as fh:
                fh.write("\n" + extra_source)
        lib = Path(tmp) / f"{stem}.so"
        for flags, target in zip(flag_sets, targets):
            cmd = [compiler, *flags, str(Path(tmp) / f"{stem}.c"), "-o", str(lib), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode == 0:
                os.replace(lib, target)  # atomic: concurrent builders cannot leave a half-written library
                return target
            errors.append(proc.stderr.strip()[:300])
    raise CompileError(f"compiling {fn.name()} failed: {' | '.join(errors)}")


def compile_workers() -> int:
    """Builds run at once by :func:`run_parallel` by default: the machine's cores, at most 4 (each is one
    compiler process; ``FIELDKIT_COMPILE_WORKERS`` overrides)."""
    env = os.environ.get("FIELDKIT_COMPILE_WORKERS", "")
    if env.strip().isdigit() and int(env) >= 1:
        return int(env)
    return max(1, min(4, os.cpu_count() or 1))


def run_parallel(tasks: Sequence[Callable[[], T]], workers: int | None = None) -> list[T]:
    """Run ``tasks`` (each builds libraries through :func:`compile_function`) on a pool of ``workers`` threads
    (default :func:`compile_workers`); their results in order. The compiler runs as a subprocess outside the
    interpreter lock, so ``workers`` builds proceed at once; the first task's error is raised after all ran."""
    workers = max(1, min(workers or compile_workers(), len(tasks) or 1))
    if workers == 1:
        return [task() for task in tasks]
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="fieldkit-compile") as pool:
        futures = [pool.submit(task) for task in tasks]
        errors = [f.exception() for f in futures]
    for err in errors:
        if err is not None:
            raise err
    return [f.result() for f in futures]


def _dense_size(sp: Any) -> int:
    if sp.nnz() != sp.numel():
        raise CompileError("compiled functions must have dense inputs and outputs")
    return sp.numel()


class NumericFunction:
    """A casadi function evaluated on bound NumPy buffers.

    ``inputs``/``outputs`` are C-contiguous float arrays whose sizes equal the
    function's input/output sizes; a ``(rows, cols)`` casadi matrix (column
    major) is a NumPy array of shape ``(cols, rows)``. :meth:`__call__`
    reads the inputs and overwrites the outputs in place.
    """

    compiled: bool = False

    def __init__(self, fn: Any, inputs: list[np.ndarray], outputs: list[np.ndarray]) -> None:
        if len(inputs) != fn.n_in() or len(outputs) != fn.n_out():
            raise CompileError(f"{fn.name()}: expected {fn.n_in()} inputs and {fn.n_out()} outputs")
        for i, buf in enumerate(inputs):
            self._check(buf, _dense_size(fn.sparsity_in(i)), f"input {fn.name_in(i)}")
        for i, buf in enumerate(outputs):
            self._check(buf, _dense_size(fn.sparsity_out(i)), f"output {fn.name_out(i)}")
        self.fn, self.inputs, self.outputs = fn, inputs, outputs

    @staticmethod
    def _check(buf: np.ndarray, size: int, what: str) -> None:
        if buf.dtype != np.float64 or not buf.flags.c_contiguous or buf.size != size:
            raise CompileError(f"{what}: need a C-contiguous float64 buffer of {size} values")

    def __call__(self) -> int:  # pragma: no cover - overridden
        raise NotImplementedError


class CompiledFunction(NumericFunction):
    """The compiled library of a casadi function, called through ctypes."""

    compiled = True

    def __init__(self, fn: Any, library: Path, inputs: list[np.ndarray], outputs: list[np.ndarray]) -> None:
        super().__init__(fn, inputs, outputs)
        self._lib = ctypes.CDLL(str(library))
        name = fn.name()
        cint = ctypes.c_longlong
        sizes = [cint() for _ in range(4)]
        getattr(self._lib, f"{name}_work")(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (max(int(s.value), 1) for s in sizes)
        dptr = ctypes.POINTER(ctypes.c_double)
        self._arg = (dptr * n_arg)()
        self._res = (dptr * n_res)()
        self._iw = (cint * n_iw)()
        self._w = (ctypes.c_double * n_w)()
        for i, buf in enumerate(inputs):
            self._arg[i] = buf.ctypes.data_as(dptr)
        for i, buf in enumerate(outputs):
            self._res[i] = buf.ctypes.data_as(dptr)
        entry = getattr(self._lib, name)
        entry.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        entry.restype = ctypes.c_int
        self._entry = entry
        self._ptrs = (ctypes.addressof(self._arg), ctypes.addressof(self._res), ctypes.addressof(self._iw),
                      ctypes.addressof(self._w))

    def __call__(self) -> int:
        a, r, iw, w = self._ptrs
        return self._entry(a, r, iw, w, 0)


class VirtualMachineFunction(NumericFunction):
    """The same interface on casadi's virtual machine (no compiler needed; slower)."""

    def __call__(self) -> int:
        out = self.fn.call([self._as_dm(b, self.fn.sparsity_in(i)) for i, b in enumerate(self.inputs)])
        for buf, value in zip(self.outputs, out):
            buf.reshape(-1)[:] = np.asarray(value).ravel(order="F")
        return 0

    @staticmethod
    def _as_dm(buf: np.ndarray, sp: Any) -> np.ndarray:
        return np.asarray(buf).reshape(-1).reshape((sp.size1(), sp.size2()), order="F")


def numeric_function(fn: Any, inputs: list[np.ndarray], outputs: list[np.ndarray], compile: str = "auto",
                     directory: Path | None = None, extra_source: str = "") -> NumericFunction:
    """Bind ``fn`` to buffers; ``compile`` is ``"auto"`` (compile, else VM), ``"always"`` or ``"never"``;
    ``extra_source`` is compiled into the same library (:func:`compile_function`)."""
    if compile == "never":
        return VirtualMachineFunction(fn, inputs, outputs)
    try:
        return CompiledFunction(fn, compile_function(fn, directory, extra_source=extra_source), inputs, outputs)
    except (CompileError, OSError) as err:
        if compile == "always":
            raise CompileError(f"cannot compile {fn.name()}: {err}") from err
        warnings.warn(f"{fn.name()} runs on casadi's virtual machine (much slower than compiled code): {err}", RuntimeWarning,
                      stacklevel=3)
        return VirtualMachineFunction(fn, inputs, outputs)

