"""The disturbance sources of the closed loop (:mod:`fieldkit.sim.loop`): what the water does to the boat.

A source is stepped once per plant step with the simulated heading and
velocity (floats for one run, arrays of one entry per run for a batch) and
returns the body-frame current and force to hold over that step:

- :class:`GeneratedDisturbance`: a seeded
  :class:`~fieldkit.sim.disturbances.DisturbanceProcess` (waves, wind, current);
- :class:`TableDisturbance`: a force table in the inertial frame (e.g. the
  disturbance reconstructed from a log), interpolated in time and turned into
  the body frame of the *simulated* heading, with an optional current table.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from fieldkit.errors import SimulationError
from fieldkit.sim.disturbances import DisturbanceProcess

__all__ = ["DisturbanceSource", "GeneratedDisturbance", "TableDisturbance"]


class DisturbanceSource(Protocol):
    """What the water does to the boat, one plant step at a time (floats, or arrays of one entry per run)."""

    def step(self, k: int, dt: float, psi: Any, u: Any, v: Any) -> tuple[tuple, tuple]:
        """Body-frame current ``nu_c`` and force ``tau`` to hold over plant step ``k``, then advance."""
        ...

    def record(self, tau: tuple) -> tuple:
        """The row of the disturbance table for this step: ``(X, Y, N, uc, vc)``."""
        ...


class GeneratedDisturbance:
    """A seeded :class:`DisturbanceProcess` (waves, wind, current) as a disturbance source."""

    def __init__(self, process: DisturbanceProcess) -> None:
        self.process = process
        self.batch = process.batch

    def step(self, k: int, dt: float, psi: Any, u: Any, v: Any) -> tuple[tuple, tuple]:
        return self.process.step(dt, psi, u, v)

    def record(self, tau: tuple) -> tuple:
        return (*tau, *self.process.current_inertial())


class TableDisturbance:
    """A disturbance force given in the inertial frame, re-applied in the body frame of the simulated heading.

    The table (e.g. the reconstruction of :func:`fieldkit.replay.reconstruct_disturbance`)
    is interpolated linearly at the plant times and held past its ends. With
    ``currents`` (an inertial current velocity ``uc, vc`` per sample, e.g. from
    :func:`fieldkit.replay.current.split_current`) the current acts through the
    current-relative velocity, as in the plant's water; without, no current is
    applied (the force then lumps its effect in).

    Args:
        t_s: Sample times [s], increasing.
        forces: Inertial ``X, Y, N`` of shape ``(n, 3)``, or ``(runs, n, 3)`` (one table per run).
        dt_plant: Plant step the source will be stepped with.
        n_steps: Number of plant steps.
        currents: Inertial ``uc, vc`` of shape ``(n, 2)`` or ``(runs, n, 2)``, or None.
    """

    def __init__(self, t_s: np.ndarray, forces: np.ndarray, dt_plant: float, n_steps: int,
                 currents: np.ndarray | None = None) -> None:
        t_s = np.asarray(t_s, float)
        forces = np.asarray(forces, float)
        if forces.ndim not in (2, 3) or forces.shape[-2:] != (t_s.size, 3):
            raise SimulationError(f"disturbance table must have shape (n, 3) or (runs, n, 3) for {t_s.size} "
                                  f"times, got {forces.shape}")
        if not np.all(np.isfinite(forces)):
            raise SimulationError("disturbance table contains NaN or Inf")
        self.batch = forces.ndim == 3
        t = np.arange(n_steps) * dt_plant
        f = forces if self.batch else forces[None]
        grid = np.stack([[np.interp(t, t_s, f[j, :, c]) for c in range(3)] for j in range(f.shape[0])])
        self._grid = grid if self.batch else grid[0]  # (runs, 3, steps) or (3, steps)
        self._rows: list[list[float]] = [] if self.batch else grid[0].T.tolist()
        self._zero: Any = np.zeros(f.shape[0]) if self.batch else 0.0
        self._current: np.ndarray | None = None
        self._current_rows: list[list[float]] = []
        self._last: tuple = (self._zero, self._zero)
        if currents is not None:
            cur = np.asarray(currents, float)
            if cur.shape != forces.shape[:-1] + (2,):
                raise SimulationError(f"current table must have shape {forces.shape[:-1] + (2,)}, got {cur.shape}")
            if not np.all(np.isfinite(cur)):
                raise SimulationError("current table contains NaN or Inf")
            cur = cur if self.batch else cur[None]
            cgrid = np.stack([[np.interp(t, t_s, cur[j, :, c]) for c in range(2)] for j in range(cur.shape[0])])
            self._current = cgrid if self.batch else cgrid[0]
            self._current_rows = [] if self.batch else cgrid[0].T.tolist()

    def forces_grid(self) -> np.ndarray:
        """The inertial ``X, Y, N`` at every plant step: ``(runs, 3, steps)``, or ``(3, steps)`` for one table."""
        return self._grid

    def current_grid(self) -> np.ndarray | None:
        """The inertial current ``uc, vc`` at every plant step (shaped as :meth:`forces_grid`), or None."""
        return self._current

    def step(self, k: int, dt: float, psi: Any, u: Any, v: Any) -> tuple[tuple, tuple]:
        if self.batch:
            X, Y, N = self._grid[:, 0, k], self._grid[:, 1, k], self._grid[:, 2, k]
            c, s = np.cos(psi), np.sin(psi)
        else:
            X, Y, N = self._rows[k]
            c, s = math.cos(psi), math.sin(psi)
        z = self._zero
        if self._current is None:
            return (z, z, z), (c * X + s * Y, -s * X + c * Y, N)
        uc: Any
        vc: Any
        if self.batch:
            uc, vc = self._current[:, 0, k], self._current[:, 1, k]
        else:
            uc, vc = self._current_rows[k]
        self._last = (uc, vc)
        return (c * uc + s * vc, -s * uc + c * vc, z), (c * X + s * Y, -s * X + c * Y, N)

    def record(self, tau: tuple) -> tuple:
        if self._current is None:
            return (*tau, self._zero, self._zero)
        return (*tau, *self._last)
