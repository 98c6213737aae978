"""Rerun recordings (``.rrd``) of runs; the only part of fieldkit that imports rerun (lazily)."""

from fieldkit.viz.rrd import RELATIVE_TIMELINE, TIMELINE, blueprint, log_disturbance, log_reference, log_run, write_rrd

__all__ = ["TIMELINE", "RELATIVE_TIMELINE", "write_rrd", "log_run", "log_reference", "log_disturbance", "blueprint"]
