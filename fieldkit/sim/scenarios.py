"""Named scenarios: disturbance settings, default scale, reference and duration."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

from fieldkit.config import is_number
from fieldkit.errors import ConfigError
from fieldkit.sim.disturbances import CurrentSettings, DisturbanceProcess, WaveSettings, WindSettings
from fieldkit.sim.reference import SineReference
from fieldkit.validate import MAX_DISTURBANCE_SCALE

__all__ = ["Scenario", "SCENARIO_NAMES", "get_scenario"]


@dataclass(frozen=True)
class Scenario:
    """What the water does and what the boat is asked to do.

    Attributes:
        name: Scenario name.
        waves, wind, current: Disturbance settings (``None`` = absent).
        scale: Non-dimensional disturbance scale (the paper sweeps 0.7–2.5).
        duration_s: Default run length.
        reference: The reference trajectory.
        x0: Initial state.
        controller: The registered controller this scenario always runs, whatever controller
            is asked for (``"excitation"``: open-loop identification excitation instead of
            tracking); ``None`` for a tracking scenario.
    """

    name: str
    waves: WaveSettings | None = None
    wind: WindSettings | None = None
    current: CurrentSettings | None = None
    scale: float = 1.0
    duration_s: float = 100.0
    reference: SineReference = field(default_factory=SineReference)
    x0: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    controller: str | None = None

    @property
    def excitation(self) -> bool:
        """Whether the scenario plays the open-loop identification excitation."""
        return self.controller == "excitation"

    def with_scale(self, scale: float | None) -> Scenario:
        if scale is None:
            return self
        if not (is_number(scale) and 0 <= scale <= MAX_DISTURBANCE_SCALE):
            raise ConfigError(f"the disturbance scale must be a number in [0, {MAX_DISTURBANCE_SCALE:g}] "
                              f"(the paper's river is 1), got {scale}")
        return replace(self, scale=float(scale))

    def disturbance(self, seed: int | Sequence[int]) -> DisturbanceProcess:
        """A fresh seeded realisation of this scenario's disturbances (a sequence of seeds: one per run)."""
        return DisturbanceProcess(self.waves, self.wind, self.current, self.scale, seed)


def _paper() -> Scenario:
    # beam-on: waves, wind and current all push to +y (starboard of a boat heading along x)
    return Scenario("paper", WaveSettings(), WindSettings(), CurrentSettings(), scale=1.0, duration_s=100.0)


def _excitation() -> Scenario:
    return Scenario("excitation", WaveSettings(), WindSettings(), CurrentSettings(), scale=0.3,
                    duration_s=600.0, controller="excitation")


def _calm() -> Scenario:
    return Scenario("calm", scale=0.0, duration_s=100.0)


_FACTORIES = {"paper": _paper, "excitation": _excitation, "calm": _calm}
SCENARIO_NAMES: tuple[str, ...] = tuple(_FACTORIES)


def get_scenario(name: str, scale: float | None = None) -> Scenario:
    """The named scenario, optionally with another disturbance scale."""
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; choose one of: {', '.join(SCENARIO_NAMES)}") from None
    return factory().with_scale(scale)
