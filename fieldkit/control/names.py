"""The names of the registered controllers (:mod:`fieldkit.control.registry` builds them).

A module of its own, without the controllers or the vessel model, so that an import's capability
table can list the controllers a replay takes.
"""

from __future__ import annotations

__all__ = ["CONTROLLER_NAMES", "OPEN_LOOP_NAMES", "CBF_NAMES"]

#: The tracking controllers, in the order a comparison runs them.
CONTROLLER_NAMES: tuple[str, ...] = ("baseline", "mpc", "mpc-stiff", "mpc-cbf", "mpc-cbf-weighted")
#: Registered controllers that ignore the state: thrust programs played open loop.
OPEN_LOOP_NAMES: tuple[str, ...] = ("excitation",)
#: The controllers with the robust CBF filter: the ones that take a scenario's disturbance bound w̄.
CBF_NAMES: tuple[str, ...] = ("mpc-cbf", "mpc-cbf-weighted")
