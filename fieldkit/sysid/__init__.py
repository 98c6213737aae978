"""System identification: re-identify the vessel's hydrodynamic parameters from a recording.

``identify(recording) -> FitResult``: equation-error start, output-error
trust-region fit with per-segment initial states and biases projected out,
a covariance valid for autocorrelated residuals, identifiability warnings and
validation on a held-back part of the run. See :mod:`fieldkit.sysid.identify`.
"""

from fieldkit.sysid.identify import identify
from fieldkit.sysid.result import FitResult, ParamEstimate
from fieldkit.sysid.validation import Validation

__all__ = ["identify", "FitResult", "ParamEstimate", "Validation"]
