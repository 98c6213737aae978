"""fieldkit — the day after an autonomous-surface-vessel field trial.

Import ROS bags and MCAP files, audit them, re-identify the vessel's
hydrodynamic parameters, replay NMPC and NMPC + CBF controllers
counterfactually, and report. Subpackages follow the floors of DESIGN §1
(docs/design.md): ``atomic``, ``config`` < ``recording``, ``model`` < ``io``,
``control``, ``metrics``, ``sysid`` < ``sim`` < ``replay``, ``study``, ``viz`` <
``report`` < ``cli``. Nothing heavy is imported here.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
