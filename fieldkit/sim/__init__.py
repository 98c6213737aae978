"""Simulation: disturbances, references, scenarios and the closed loop."""

from fieldkit.sim.disturbances import CurrentSettings, DisturbanceProcess, WaveSettings, WindSettings
from fieldkit.sim.reference import SineReference, TableReference, WaypointReference
from fieldkit.sim.scenarios import SCENARIO_NAMES, Scenario, get_scenario
from fieldkit.sim.simulate import simulate

__all__ = ["simulate", "Scenario", "get_scenario", "SCENARIO_NAMES", "SineReference", "WaypointReference",
           "TableReference", "WaveSettings", "WindSettings", "CurrentSettings", "DisturbanceProcess"]
