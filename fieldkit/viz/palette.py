"""One colour and line style per run, the same in every output: report figures (PNG, SVG, PDF) and ``.rrd`` maps.

A run is named by what it is — ``logged`` (the log itself), ``closure`` (the
logged controller replayed in the reconstructed water), a registered
controller (``mpc``, ``mpc-cbf`` ...) — and :func:`run_style` gives it the
same look wherever it is drawn, whatever order the runs come in. The closure
replay is dashed and drawn over the log, so it stays visible where the two
coincide (a good closure is exactly that). Colours are the Okabe-Ito set,
distinct for colour-blind readers and in grey-scale print.

Pure data and functions: no plotting library is imported here.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

__all__ = ["RunStyle", "run_style", "REFERENCE", "TUBE", "THRUSTER_COLORS", "hex_to_rgb"]


def hex_to_rgb(color: str) -> tuple[int, int, int]:
    """``"#d55e00"`` → ``(213, 94, 0)``."""
    c = color.lstrip("#")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)


@dataclass(frozen=True)
class RunStyle:
    """How a run is drawn: colour, matplotlib dash pattern, line width [pt] and drawing order (higher on top)."""

    color: str
    dash: str = "-"
    width: float = 1.4
    zorder: int = 3

    @property
    def rgb(self) -> tuple[int, int, int]:
        return hex_to_rgb(self.color)

    @property
    def rerun_radius_m(self) -> float:
        """Line radius on the Rerun map [m]: thinner for dashed runs, so they show over a solid one."""
        return 0.007 if self.dash != "-" else 0.012


_NAMED: dict[str, RunStyle] = {
    "logged": RunStyle("#000000", "-", 2.2, 2),
    "closure": RunStyle("#e69f00", "--", 1.5, 4),
    "mpc": RunStyle("#0072b2", "-", 1.4, 3),
    "mpc-cbf": RunStyle("#d55e00", "-", 1.4, 3),
    "baseline": RunStyle("#009e73", "-", 1.4, 3),
    "mpc-stiff": RunStyle("#56b4e9", "-.", 1.4, 3),
    "mpc-cbf-weighted": RunStyle("#cc79a7", "-.", 1.4, 3),
}
#: Runs with other names: picked by a stable hash of the name, never by their position in a list.
_OTHERS = (RunStyle("#7f7f7f", ":", 1.4, 3), RunStyle("#8c564b", "-", 1.4, 3), RunStyle("#9467bd", "-", 1.4, 3),
           RunStyle("#bcbd22", "-", 1.4, 3), RunStyle("#17becf", "-", 1.4, 3))

#: The reference path and the CBF tube around it.
REFERENCE = RunStyle("#555555", ":", 1.1, 1)
TUBE = "#d9d9d9"
#: The four thrusters f1..f4 in per-run thrust plots.
THRUSTER_COLORS = ("#0072b2", "#e69f00", "#009e73", "#cc79a7")


def run_style(name: str) -> RunStyle:
    """The style of the run called ``name`` (the same in every figure and recording)."""
    if name in _NAMED:
        return _NAMED[name]
    return _OTHERS[zlib.crc32(name.encode("utf-8")) % len(_OTHERS)]
