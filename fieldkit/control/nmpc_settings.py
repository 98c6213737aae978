"""NMPC settings (DESIGN §4, paper eqs. 15–19): a frozen, validated, TOML-loadable dataclass.

A settings file holds an ``[nmpc]`` table with any of the fields below, e.g.::

    [nmpc]
    q = [100, 100, 10, 10, 10, 10]
    solver = "converged"

Missing keys keep the defaults (the paper's); unknown keys, wrong lengths,
negative weights and inconsistent values raise :class:`ConfigError`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from fieldkit.config import COMPILE_MODES, SettingsCheck, TomlSettings
from fieldkit.errors import ConfigError

__all__ = ["NMPCSettings", "NMPC_PRESETS", "nmpc_preset", "SOLVERS"]

SOLVERS: tuple[str, ...] = ("rti", "converged")
#: Longest prediction horizon [intervals].
MAX_HORIZON = 1000
#: Largest iteration limit of any solver loop (the converged solver, the active set, the RTI warm-up).
MAX_SOLVER_ITER = 10_000
_NLP_SOLVERS = ("ipopt", "fatrop")


@dataclass(frozen=True)
class NMPCSettings(TomlSettings):
    """Multiple-shooting NMPC over the vessel model of DESIGN §3.

    Attributes:
        horizon: Number of shooting intervals N_c (paper: 40).
        dt: Length of one interval [s] (paper: 0.1, the controller period).
        q: Stage weights Wq on [x, y, psi, u, v, r] (paper: 20, 20, 10, 10, 10, 10).
        q_terminal: Terminal weights WN (paper: 100, 100, 50, 50, 50, 50).
        r: Input weights Wu on f1..f4 (paper: identity). Must be > 0.
        u_ref: Input reference [N] (paper: 0).
        feedforward: Replace ``u_ref`` by the thrust that realises the reference motion (inverse
            model along the reference's body velocities, finite-differenced over the horizon).
            Not in the paper; needs a reference with consistent velocities (``heading="tangent"``).
        f_max: Thrust bound [N]; ``None`` takes the vessel's ``f_max`` (paper: 6).
        solver: ``"rti"`` (one Gauss-Newton QP per step) or ``"converged"`` (IPOPT to tolerance).
        nlp_solver: NLP solver of the converged mode: ``"ipopt"`` or ``"fatrop"``.
        tol: Convergence tolerance of the converged solver.
        max_iter: Iteration limit of the converged solver.
        active_set_iter: Iteration limit of the RTI's active-set loop on the thrust bounds.
        warmup_iter: RTI iterations on the first step (cold start) before the first thrust.
        compile: ``"auto"`` (compile with gcc and cache, else casadi's VM), ``"always"`` or ``"never"``.
    """

    TOML_TABLE: ClassVar[str] = "nmpc"

    horizon: int = 40
    dt: float = 0.1
    q: tuple[float, ...] = (20.0, 20.0, 10.0, 10.0, 10.0, 10.0)
    q_terminal: tuple[float, ...] = (100.0, 100.0, 50.0, 50.0, 50.0, 50.0)
    r: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    u_ref: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    feedforward: bool = False
    f_max: float | None = None
    solver: str = "rti"
    nlp_solver: str = "ipopt"
    tol: float = 1e-8
    max_iter: int = 200
    active_set_iter: int = 20
    warmup_iter: int = 5
    compile: str = "auto"

    def __post_init__(self) -> None:
        check = SettingsCheck(self, "nmpc setting")
        check.vector("q", 6, "non-negative")
        check.vector("q_terminal", 6, "non-negative")
        check.vector("r", 4, "positive")
        check.vector("u_ref", 4)
        check.count(MAX_HORIZON, "horizon")
        check.count(MAX_SOLVER_ITER, "max_iter", "active_set_iter", "warmup_iter")
        check.positive("dt", high=10.0)
        check.positive("tol", high=1.0)
        if self.f_max is not None:
            check.positive("f_max")
            self.thrust_bound(self.f_max)
        check.flag("feedforward")
        check.choice("solver", SOLVERS)
        check.choice("nlp_solver", _NLP_SOLVERS)
        check.choice("compile", COMPILE_MODES)
        if not any(self.q[:2]) and not any(self.q_terminal[:2]):
            raise ConfigError("nmpc weights q and q_terminal are zero on x and y: the controller would not track "
                              "the position")

    def thrust_bound(self, vessel_f_max: float) -> float:
        """The thrust bound the NMPC uses (its ``f_max``, else the vessel's); ``u_ref`` must lie inside it."""
        bound = vessel_f_max if self.f_max is None else self.f_max
        if max(abs(u) for u in self.u_ref) > bound:
            raise ConfigError(f"nmpc u_ref {list(self.u_ref)} lies outside the thrust bound ±{bound} N")
        return bound


#: Names of the NMPC presets, see :func:`nmpc_preset`.
NMPC_PRESETS: tuple[str, ...] = ("mpc", "mpc-stiff")


def nmpc_preset(name: str) -> NMPCSettings:
    """The paper's weights (``"mpc"``) or the stiff-position variant (``"mpc-stiff"``: Wq on x, y = 100).

    The stiff variant keeps every other weight of the paper (the terminal
    position weight is already 100).
    """
    if name == "mpc":
        return NMPCSettings()
    if name == "mpc-stiff":
        return NMPCSettings(q=(100.0, 100.0, 10.0, 10.0, 10.0, 10.0))
    raise ConfigError(f"unknown NMPC preset {name!r}; choose one of: {', '.join(NMPC_PRESETS)}")
