"""The campaign's value types: an estimate with its 95 % interval, and the comparison's error.

Below :mod:`fieldkit.catalog.campaign` (the comparison) and :mod:`fieldkit.catalog.paired` (the paired
differences from the counterfactual replays), which both hand out :class:`Interval`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from fieldkit.errors import FieldkitError

__all__ = ["CampaignError", "Interval"]


class CampaignError(FieldkitError):
    """A comparison that cannot be made: a controller without runs, too few runs for an interval."""


@dataclass(frozen=True)
class Interval:
    """An estimate with its 95 % interval and what it rests on."""

    estimate: float
    lo: float
    hi: float
    n: int
    method: str

    @property
    def excludes_zero(self) -> bool:
        return self.lo > 0 or self.hi < 0

    def holds(self, value: float) -> bool:
        return self.lo <= value <= self.hi

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "excludes_zero": self.excludes_zero}
