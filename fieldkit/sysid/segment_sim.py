"""Batched simulation of recording segments with forward sensitivities.

The output-error fit simulates every segment from its own initial state
under the logged thrust and its own *environment*: a constant body-frame
bias ``b`` (force, force, moment: mean wind and wave load) and a constant
inertial current ``c = (c_x, c_y)``, which enters the model through the
current-relative velocity ``ν_r = ν − R(ψ)ᵀ c`` exactly as in the plant
(DESIGN §3). The simulated state is ``z = [ψ, u, v, r]`` (heading is needed
to rotate the current into the body frame; its start is the logged heading,
and any offset is absorbed by the direction of ``c``). The fit needs the
sensitivities ``S = dz/d[u0, v0, r0, b, c, theta]`` for the Jacobian.

Everything derives from the one model definition
(:func:`fieldkit.model.dynamics.casadi_ode`): an RK4 step whose stages
hold the current rotated by the mid-step heading ``ψ_k + h r_k / 2`` is
differentiated by casadi (exact AD), the sensitivity recursion
``S_{k+1} = (dz_{k+1}/dz_k) S_k + [0, dz_{k+1}/d(b, c, theta)]`` is built
symbolically, accumulated over ``CHUNK`` steps (``mapaccum``) and mapped over
``LANES`` segments at once.

Speed: the same function generated as C and compiled runs an order of
magnitude faster than casadi's interpreter, and DM conversions cost more than
the arithmetic, so arguments go through a zero-copy
:meth:`casadi.Function.buffer` (``scripts/bench_sysid.py`` times a fit). The compiled
library lives in the code cache the controllers use
(:mod:`fieldkit.compile.codecache`), keyed by a hash of the expression graph,
compiler flags and CPU, so only the first fit on a machine pays the compile;
without a C compiler the interpreter is used (slower, same numbers).

Parameter vector ``p`` (:data:`FULL_NAMES`): the six hydrodynamic parameters,
the thruster geometry and the four thrust gains (delivered = gain x commanded).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

__all__ = ["FULL_NAMES", "SegmentSimulator", "SegmentBatch", "N_ENV", "N_NUISANCE", "LANES", "CHUNK"]

#: Order of the full parameter vector the segment simulator takes.
FULL_NAMES: tuple[str, ...] = ("m11", "m22", "m33", "d11", "d22", "d33", "a_d", "b_d", "g1", "g2", "g3", "g4")
#: Environment inputs per segment: body-frame bias (X, Y, N) and inertial current (c_x, c_y).
N_ENV = 5
#: Nuisance unknowns per segment: initial u, v, r and the environment.
N_NUISANCE = 3 + N_ENV
#: Segments simulated per compiled call.
LANES = 8
#: Time steps accumulated per compiled call.
CHUNK = 25


@dataclass(frozen=True)
class _Spec:
    free: tuple[int, ...]  # indices into FULL_NAMES with sensitivities
    substeps: int
    sensitivities: bool
    pose: bool = False

    @property
    def ncol(self) -> int:
        return N_NUISANCE + len(self.free) if self.sensitivities else 0

    @property
    def nz(self) -> int:
        return 6 if self.pose else 4

    @property
    def nx(self) -> int:
        return self.nz + self.nz * self.ncol


def _build(spec: _Spec) -> Any:
    """The casadi function ``(zs0[nx x K], F[4 x T K], H[1 x T K], p[12], env[5 x K]) -> zs[nx x T K]``."""
    import casadi as ca

    from fieldkit.model.dynamics import casadi_ode

    ode = casadi_ode()
    z, f, h = ca.SX.sym("z", spec.nz), ca.SX.sym("f", 4), ca.SX.sym("h")
    p, env = ca.SX.sym("p", 12), ca.SX.sym("env", N_ENV)
    f_delivered = f * p[8:12]
    p9 = ca.vertcat(p[0:8], 1.0)  # f_max is not used by the ode (thrust is clipped before)
    bias, cx, cy = env[0:3], env[3], env[4]

    x = z if spec.pose else ca.vertcat(0, 0, z)
    hs = h / spec.substeps
    for _ in range(spec.substeps):
        # current rotated into the body frame at the mid-step heading, held over the step
        psi = x[2] + hs / 2 * x[5]
        nu_c = ca.vertcat(cx * ca.cos(psi) + cy * ca.sin(psi), -cx * ca.sin(psi) + cy * ca.cos(psi), 0)

        def xdot(xs: Any, nu_c: Any = nu_c) -> Any:
            return ode(xs, f_delivered, p9, nu_c, bias)

        k1 = xdot(x)
        k2 = xdot(x + hs / 2 * k1)
        k3 = xdot(x + hs / 2 * k2)
        k4 = xdot(x + hs * k3)
        x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    z_next = x if spec.pose else x[2:6]
    if spec.sensitivities:
        q = ca.vertcat(env, *[p[i] for i in spec.free])
        S = ca.SX.sym("S", spec.nz, spec.ncol)
        S_next = ca.jacobian(z_next, z) @ S + ca.horzcat(ca.SX.zeros(spec.nz, 3), ca.jacobian(z_next, q))
        zs, zs_next = ca.vertcat(z, ca.vec(S)), ca.vertcat(z_next, ca.vec(S_next))
    else:
        zs, zs_next = z, z_next
    free = "".join(f"{i:x}" for i in spec.free) or "none"
    tag = f"sysid_seg_{free}_{spec.substeps}_{'pose' if spec.pose else int(spec.sensitivities)}"
    step = ca.Function(f"{tag}_step", [zs, f, h, p, env], [zs_next])
    zs0, Fk, Hk = ca.MX.sym("zs0", spec.nx), ca.MX.sym("F", 4, CHUNK), ca.MX.sym("H", 1, CHUNK)
    P, E = ca.MX.sym("p", 12), ca.MX.sym("env", N_ENV)
    out = step.mapaccum(f"{tag}_acc", CHUNK)(zs0, Fk, Hk, ca.repmat(P, 1, CHUNK), ca.repmat(E, 1, CHUNK))
    chunk = ca.Function(f"{tag}_chunk", [zs0, Fk, Hk, P, E], [out])
    return chunk.map(tag, "serial", LANES, [3], [])


def _compile(fn: Any) -> tuple[Any, str]:
    """Compile ``fn`` to a shared library (the shared on-disk cache); fall back to the interpreter."""
    import casadi as ca

    from fieldkit.compile.codecache import QUICK_FLAGS, compile_function
    from fieldkit.errors import CompileError

    try:
        return ca.external(fn.name(), str(compile_function(fn, flag_sets=QUICK_FLAGS))), "compiled C"
    except CompileError as err:
        return fn, f"casadi interpreter ({err})"
    except RuntimeError:
        return fn, "casadi interpreter (loading the compiled library failed)"


def _function(spec: _Spec) -> tuple[Any, str]:
    """The segment function of ``spec``, loaded once per process and code-cache folder.

    Keyed by the folder too, so a process that points ``FIELDKIT_CACHE_DIR`` elsewhere (``fieldkit compile``
    into a fresh cache, as the demo's test does) builds there instead of reusing a library of the old one.
    """
    from fieldkit.compile.codecache import cache_dir

    return _function_in(spec, str(cache_dir()))


@cache
def _function_in(spec: _Spec, folder: str) -> tuple[Any, str]:
    return _compile(_build(spec))


class SegmentBatch:
    """Thrust and step lengths of ``nseg`` segments, padded and chunked once for repeated simulation."""

    def __init__(self, F: np.ndarray, H: np.ndarray) -> None:
        nseg, L = H.shape
        self.nseg, self.L = nseg, L
        self.groups = -(-nseg // LANES)
        self.chunks = -(-L // CHUNK)
        n_lanes, n_steps = self.groups * LANES, self.chunks * CHUNK
        Fp = np.zeros((n_lanes, n_steps, 4))
        Fp[:nseg, :L] = F
        Hp = np.zeros((n_lanes, n_steps))
        Hp[:nseg, :L] = H
        # [group][chunk] -> contiguous (LANES, CHUNK, ...) blocks, casadi's column-major layout
        self.F = np.ascontiguousarray(Fp.reshape(self.groups, LANES, self.chunks, CHUNK, 4).transpose(0, 2, 1, 3, 4))
        self.H = np.ascontiguousarray(Hp.reshape(self.groups, LANES, self.chunks, CHUNK).transpose(0, 2, 1, 3))


class SegmentSimulator:
    """Simulate ``nseg`` segments at once.

    Args:
        free: Indices into :data:`FULL_NAMES` of the parameters whose
            sensitivities are wanted.
        substeps: RK4 steps per sample interval.
        sensitivities: Also propagate ``dz/d[u0, v0, r0, b, c, theta_free]``.
        pose: Simulate the full state ``[x, y, psi, u, v, r]`` (no
            sensitivities) instead of the velocities only.
    """

    def __init__(self, free: tuple[int, ...] = (0, 1, 2, 3, 4, 5), substeps: int = 1,
                 sensitivities: bool = True, pose: bool = False) -> None:
        self.spec = _Spec(tuple(int(i) for i in free), int(substeps), bool(sensitivities) and not pose, bool(pose))
        self._fn, self.backend = _function(self.spec)
        self._buf, self._eval = self._fn.buffer()

    @property
    def ncol(self) -> int:
        """Sensitivity columns: ``[u0, v0, r0, b (3), c (2), theta_free]``."""
        return self.spec.ncol

    def run(self, z0: np.ndarray, env: np.ndarray, batch: SegmentBatch, p: np.ndarray
            ) -> Any:
        """Simulate.

        Args:
            z0: Initial states ``(nseg, 4)``: ψ, u, v, r (``(nseg, 6)`` with ``pose``).
            env: Environment per segment ``(nseg, 5)``: body-frame bias X, Y, N
                and inertial current c_x, c_y.
            batch: Thrust (clipped, commanded) and step lengths (0 = padding,
                state held) of the segments, see :class:`SegmentBatch`.
            p: Full parameter vector (:data:`FULL_NAMES`), ``(12,)``.

        Returns:
            ``Z`` of shape ``(nseg, L + 1, nz)`` (``Z[:, 0] = z0``) and, with
            sensitivities, ``S`` of shape ``(nseg, L + 1, ncol, nz)``.
        """
        spec = self.spec
        nx, nz, ncol = spec.nx, spec.nz, spec.ncol
        G, C, nseg, L = batch.groups, batch.chunks, batch.nseg, batch.L
        x0 = np.zeros((G * LANES, nx))
        x0[:nseg, :nz] = z0
        if ncol:
            S0 = np.zeros((ncol, nz))
            S0[0, nz - 3], S0[1, nz - 2], S0[2, nz - 1] = 1.0, 1.0, 1.0  # d(u, v, r)/d(u0, v0, r0)
            x0[:, nz:] = S0.ravel()
        ep = np.zeros((G * LANES, N_ENV))
        ep[:nseg] = env
        x0, ep = x0.reshape(G, LANES, nx), ep.reshape(G, LANES, N_ENV)
        pp = np.ascontiguousarray(p, dtype=float)
        out = np.empty((G, C, LANES, CHUNK, nx))
        buf = self._buf
        buf.set_arg(3, memoryview(pp))  # type: ignore[arg-type]  # numpy arrays are buffers
        for g in range(G):
            start = np.ascontiguousarray(x0[g])
            eg = np.ascontiguousarray(ep[g])
            buf.set_arg(4, memoryview(eg))  # type: ignore[arg-type]
            for c in range(C):
                buf.set_arg(0, memoryview(start))  # type: ignore[arg-type]
                buf.set_arg(1, memoryview(batch.F[g, c]))
                buf.set_arg(2, memoryview(batch.H[g, c]))
                buf.set_res(0, memoryview(out[g, c]))
                self._eval()
                start = np.ascontiguousarray(out[g, c, :, -1])
        full = np.empty((G, LANES, C * CHUNK + 1, nx))
        full[:, :, 0] = x0
        full[:, :, 1:].reshape(G, LANES, C, CHUNK, nx)[...] = out.transpose(0, 2, 1, 3, 4)  # one copy
        full = full.reshape(G * LANES, C * CHUNK + 1, nx)[:nseg, :L + 1]
        Z = full[..., :nz]
        if not ncol:
            return Z
        return Z, full[..., nz:].reshape(nseg, L + 1, ncol, nz)
