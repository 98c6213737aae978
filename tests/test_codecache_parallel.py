"""The code cache built by several threads at once: the same libraries, each compiled once.

The functions are the plant's RK4 step mapped over a few boats (small, a
fraction of a second of gcc each), compiled into a fresh folder per test;
the libraries are loaded and evaluated, not only found on disk.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from fieldkit.compile import codecache
from fieldkit.compile.codecache import CompiledFunction, compile_function, run_parallel
from fieldkit.model.dynamics import casadi_rk4
from fieldkit.model.params import VesselParams


def _rk4_step(fn: object, library: Path, runs: int) -> np.ndarray:
    """One RK4 step of ``runs`` boats, each from its own state under its own thrust (the compiled library,
    through ctypes), checked against casadi's own evaluation of the one-boat step (its virtual machine)."""
    rng = np.random.default_rng(7)
    x, f = rng.uniform(-1, 1, (runs, 6)), rng.uniform(-10, 10, (runs, 4))
    p = np.tile(VesselParams().to_vector(), (runs, 1))
    nu, tau, h, out = np.zeros((runs, 3)), rng.uniform(-1, 1, (runs, 3)), np.full((runs, 1), 0.1), np.zeros((runs, 6))
    CompiledFunction(fn, library, [x, f, p, nu, tau, h], [out])()
    one = casadi_rk4()
    for j in range(runs):
        want = np.asarray(one(x[j], f[j], p[j], nu[j], tau[j], 0.1)).ravel()
        np.testing.assert_allclose(out[j], want, rtol=1e-12, atol=1e-12)
    assert np.ptp(out[:, 0]) > 0  # the boats differ: each lane computed its own step
    return out


def test_parallel_builds_give_the_libraries_a_serial_build_gives(tmp_path):
    fns = [casadi_rk4().map(3), casadi_rk4().map(5)]
    serial = [compile_function(fn, tmp_path / "serial") for fn in fns]
    parallel = run_parallel([lambda fn=fn: compile_function(fn, tmp_path / "parallel") for fn in fns], workers=2)
    assert [p.name for p in parallel] == [s.name for s in serial]  # the same cache keys, in the tasks' order
    assert [p.read_bytes() for p in parallel] == [s.read_bytes() for s in serial]  # byte for byte
    for fn, lib, runs in zip(fns, parallel, (3, 5)):
        _rk4_step(fn, lib, runs)


def test_threads_building_one_library_compile_it_once(tmp_path, monkeypatch):
    fn = casadi_rk4().map(4)
    calls: list[list[str]] = []
    real_run = subprocess.run

    def counting_run(cmd, *args, **kwargs):  # the real compiler runs; the calls are counted
        calls.append(list(cmd))
        return real_run(cmd, *args, **kwargs)

    monkeypatch.setattr(codecache.subprocess, "run", counting_run)
    paths = run_parallel([lambda: compile_function(fn, tmp_path)] * 4, workers=4)
    assert len(set(paths)) == 1 and paths[0].exists()
    assert len(calls) == 1  # one gcc: the others waited on the library's lock and loaded its result
    assert sorted(p.name for p in tmp_path.glob("*.so")) == [paths[0].name]
    assert not list(tmp_path.glob(".build-*"))  # no half-built folder left behind
    _rk4_step(fn, paths[0], 4)


def test_a_failing_task_is_raised_after_the_others_ran(tmp_path):
    ran: list[int] = []

    def fails() -> None:
        raise ValueError("task 0 failed")

    def works(i: int) -> int:
        ran.append(i)
        return i

    with pytest.raises(ValueError, match="task 0 failed"):
        run_parallel([fails, lambda: works(1), lambda: works(2)], workers=2)
    assert sorted(ran) == [1, 2]
    assert run_parallel([lambda: works(3), lambda: works(4)], workers=1) == [3, 4]
    assert run_parallel([], workers=2) == []
