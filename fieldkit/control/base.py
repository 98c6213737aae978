"""The one controller interface, ``step(t, x, ref) -> (f, info)``, and thrust allocation."""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from fieldkit.errors import ControllerError
from fieldkit.model.dynamics import thrust_matrix
from fieldkit.model.params import VesselParams

__all__ = ["Controller", "allocate", "check_state", "HeldController"]


@runtime_checkable
class Controller(Protocol):
    """Every controller: NMPC, the CBF filter around any controller, logged-command replay.

    ``step`` is called at the controller rate with the time ``t`` [s], the
    sampled state ``x = [x, y, psi, u, v, r]`` (internal frame) and the
    reference object (see :mod:`fieldkit.sim.reference`). It returns the four
    thruster forces [N] and an ``info`` dict with at least ``status`` ("ok" or
    a reason) and ``solve_ms``. ``reset`` clears warm starts between runs.
    """

    name: str

    def step(self, t: float, x: np.ndarray, ref: Any) -> tuple[np.ndarray, dict[str, Any]]: ...

    def reset(self) -> None: ...


def check_state(x: ArrayLike) -> np.ndarray:
    """The state as a float array of 6, or a :class:`ControllerError` for a bad one."""
    x = np.asarray(x, dtype=float).ravel()
    if x.size != 6:
        raise ControllerError(f"state must have 6 entries [x, y, psi, u, v, r], got {x.size}")
    if not all(map(math.isfinite, x.tolist())):  # on a list: NumPy's per-call cost outweighs six entries
        raise ControllerError(f"state contains NaN or Inf: {x.tolist()}")
    return x


def allocate(tau: ArrayLike, params: VesselParams) -> np.ndarray:
    """Thrust that realises the body force/moment ``tau`` (least-norm), saturated to ±f_max.

    Saturation is applied by scaling the whole vector, which keeps the
    direction of the generalised force.
    """
    f = np.linalg.pinv(thrust_matrix(params)) @ np.asarray(tau, float)
    peak = np.max(np.abs(f))
    if peak > params.f_max:
        f *= params.f_max / peak
    return f


class HeldController:
    """Replays a fixed thrust table (zero-order hold), e.g. logged commands or an excitation signal."""

    def __init__(self, t_s: ArrayLike, thrust: ArrayLike, name: str = "held") -> None:
        self.name = name
        self._t = np.asarray(t_s, float)
        self._f = np.asarray(thrust, float)
        if self._f.shape != (self._t.size, 4):
            raise ControllerError("held thrust table must have shape (n, 4) matching its times")

    def step(self, t: float, x: np.ndarray, ref: Any) -> tuple[np.ndarray, dict[str, Any]]:
        k = int(np.clip(np.searchsorted(self._t, t + 1e-9, side="right") - 1, 0, self._t.size - 1))
        return self._f[k].copy(), {"status": "ok", "solve_ms": 0.0}

    def reset(self) -> None:
        pass
