"""Rerun recordings (``.rrd``) of runs; the only part of fieldkit that imports rerun (lazily)."""

from fieldkit.viz.rrd import TIMELINE, blueprint, log_disturbance, log_reference, log_run, write_rrd

__all__ = ["TIMELINE", "write_rrd", "log_run", "log_reference", "log_disturbance", "blueprint"]
