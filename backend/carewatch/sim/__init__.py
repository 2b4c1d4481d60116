"""Physical movement and two-accelerometer board simulator.

>>> from carewatch.sim import simulate, SCENARIOS
>>> sim = simulate("pacing", seed=1)          # doctest: +SKIP
>>> sim.recording, sim.calibration, sim.truth  # doctest: +SKIP
"""

from carewatch.sim.scenarios import SCENARIOS
from carewatch.sim.simulation import Simulation, simulate

__all__ = ["SCENARIOS", "Simulation", "simulate"]
