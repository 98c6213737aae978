"""Simulation: disturbances, references, scenarios and the closed loop."""

from fieldkit.sim.disturbances import (
    CurrentSettings,
    DisturbanceProcess,
    WaveSettings,
    WindSettings,
    realisation_seed,
)
from fieldkit.sim.loop import GeneratedDisturbance, Plant, TableDisturbance, run_closed_loop
from fieldkit.sim.reference import SineReference, TableReference, WaypointReference
from fieldkit.sim.scenarios import SCENARIO_NAMES, Scenario, get_scenario
from fieldkit.sim.simulate import scenario_controller, simulate, simulate_many

__all__ = ["simulate", "simulate_many", "scenario_controller", "Scenario", "get_scenario",
           "SCENARIO_NAMES", "SineReference", "WaypointReference", "TableReference", "WaveSettings",
           "WindSettings", "CurrentSettings", "DisturbanceProcess", "Plant", "GeneratedDisturbance",
           "TableDisturbance", "run_closed_loop", "realisation_seed"]
