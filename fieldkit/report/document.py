"""What a report is made of: sections of text, numbers, tables and figures (frozen values).

A report is built once (:class:`ReportBuilder`) and rendered three ways —
HTML, Markdown, JSON — from the same values, so the numbers on the page are
the numbers in the JSON: every number shown is a :class:`Number` with a key
(``"runs.mpc.mae_m"``) under which the JSON holds its full-precision value.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Number", "Table", "Figure", "Section", "Report", "ReportBuilder", "Cell", "FIGURE_FORMATS", "DAY_AFTER",
           "day_after_order"]


@dataclass(frozen=True)
class Number:
    """A number as shown (``digits`` after the point) and stored (full precision) under ``key``."""

    key: str
    value: float | None
    digits: int = 3
    unit: str = ""
    signed: bool = False

    @property
    def text(self) -> str:
        if self.value is None or (isinstance(self.value, float) and not math.isfinite(self.value)):
            return "–"
        if isinstance(self.value, bool):
            return "yes" if self.value else "no"
        if isinstance(self.value, int):
            return f"{self.value:+d}" if self.signed else str(self.value)
        return f"{self.value:+.{self.digits}f}" if self.signed else f"{self.value:.{self.digits}f}"


Cell = str | Number | None


@dataclass(frozen=True)
class Table:
    """A table; cells are plain strings (escaped when rendered) or :class:`Number`."""

    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[Cell, ...], ...]
    note: str = ""


#: The figure file formats a report can write (``report --figures png,svg,pdf``).
FIGURE_FORMATS = ("png", "svg", "pdf")


@dataclass(frozen=True)
class Figure:
    """A rendered figure: PNG bytes (what the page embeds) plus the file name it gets beside the Markdown.

    ``render`` (when the figure was drawn by :mod:`fieldkit.report.figures`) draws it again as
    ``"png"``, ``"svg"`` or ``"pdf"``; without it only the PNG exists.
    """

    name: str
    title: str
    png: bytes
    caption: str = ""
    render: Callable[[str], bytes] | None = field(default=None, compare=False, repr=False)

    @property
    def stem(self) -> str:
        return self.name.rsplit(".", 1)[0]

    def file(self, fmt: str) -> tuple[str, bytes]:
        """The file name and bytes of this figure as ``fmt`` (one of :data:`FIGURE_FORMATS`)."""
        if fmt not in FIGURE_FORMATS:
            raise ValueError(f"figure format {fmt!r}: choose among {', '.join(FIGURE_FORMATS)}")
        if fmt == "png":
            return self.name, self.png
        if self.render is None:
            raise ValueError(f"figure {self.name} exists only as PNG")
        return f"{self.stem}.{fmt}", self.render(fmt)


@dataclass(frozen=True)
class Section:
    """A titled block: paragraphs (each a sequence of strings and numbers), tables, figures."""

    title: str
    paragraphs: tuple[tuple[Cell, ...], ...] = ()
    tables: tuple[Table, ...] = ()
    figures: tuple[Figure, ...] = ()
    items: tuple[tuple[Cell, ...], ...] = ()   # a bullet list (warnings, findings)
    role: str = ""   # its place in the day-after order (:data:`DAY_AFTER`); "" sorts with "study"


#: The order a report's sections take, the order a lab reads them the day after a trial: the answer first,
#: then what the runs did, then where the data and the model came from.
DAY_AFTER = ("answer", "trajectories", "errors", "thrust", "disturbance", "study", "audit", "controller",
             "identification", "validation", "provenance")


def day_after_order(sections: list[Section] | tuple[Section, ...]) -> tuple[Section, ...]:
    """``sections`` in :data:`DAY_AFTER` order (stable: sections of one role keep their order)."""
    rank = {r: i for i, r in enumerate(DAY_AFTER)}
    return tuple(sorted(sections, key=lambda s: rank.get(s.role or "study", rank["study"])))


@dataclass(frozen=True)
class Report:
    """A whole report: what it is about and its sections; ``numbers`` maps every shown key to its value."""

    title: str
    kind: str
    source: str
    sections: tuple[Section, ...]
    numbers: dict[str, Any] = field(default_factory=dict)
    data: dict[str, Any] = field(default_factory=dict)

    @property
    def figures(self) -> tuple[Figure, ...]:
        return tuple(f for s in self.sections for f in s.figures)

    def to_json(self) -> dict[str, Any]:
        """The JSON form: the shown numbers by key, the result's own data, and each section's tables."""
        def cell(c: Cell) -> Any:
            return c.value if isinstance(c, Number) else c

        return {"title": self.title, "kind": self.kind, "source": self.source, "numbers": dict(self.numbers),
                "data": self.data,
                "sections": [{"title": s.title,
                              "tables": [{"title": t.title, "columns": list(t.columns),
                                          "rows": [[cell(c) for c in r] for r in t.rows]} for t in s.tables],
                              "figures": [f"figures/{f.name}" for f in s.figures]} for s in self.sections]}


class ReportBuilder:
    """Collects sections and registers every :class:`Number` so the JSON holds what the page shows."""

    def __init__(self, title: str, kind: str, source: str) -> None:
        self.title, self.kind, self.source = title, kind, source
        self.sections: list[Section] = []
        self.numbers: dict[str, Any] = {}
        self.data: dict[str, Any] = {}

    def num(self, key: str, value: Any, digits: int = 3, unit: str = "", signed: bool = False) -> Number:
        """A number to show; the same key must always carry the same value."""
        if value is not None and not isinstance(value, (bool, int)):
            value = float(value)
        if key in self.numbers and not _same(self.numbers[key], value):
            raise ValueError(f"report number {key!r} registered twice with different values")
        self.numbers[key] = value
        return Number(key, value, digits, unit, signed)

    def add(self, section: Section) -> None:
        self.sections.append(section)

    def build(self) -> Report:
        return Report(self.title, self.kind, self.source, day_after_order(self.sections), dict(self.numbers),
                      dict(self.data))


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b
