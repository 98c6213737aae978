"""The identification excitation, now in :mod:`fieldkit.control.excitation` (a controller like any other).

Kept so that ``from fieldkit.sim.excitation import ExcitationController`` still works.
"""

from fieldkit.control.excitation import ExcitationController, ExcitationSettings, excitation_signal

__all__ = ["ExcitationSettings", "excitation_signal", "ExcitationController"]
