"""Tracking metrics (DESIGN §6) and comparisons between controllers."""

from fieldkit.metrics.compare import RELAXED_FLAG_FRACTION, compare_runs, controller_summary, pct_change
from fieldkit.metrics.tracking import (
                                       RunMetrics,
                                       TrackingMetrics,
                                       control_effort,
                                       cross_track_error,
                                       position_errors,
                                       position_mae,
                                       position_rmse,
                                       run_metrics,
                                       thruster_effort,
                                       tracking_metrics,
)

__all__ = ["TrackingMetrics", "RunMetrics", "tracking_metrics", "run_metrics", "position_mae", "position_rmse",
           "control_effort", "thruster_effort", "cross_track_error", "position_errors", "pct_change",
           "compare_runs", "controller_summary", "RELAXED_FLAG_FRACTION"]
