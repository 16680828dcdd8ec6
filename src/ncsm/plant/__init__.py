"""The true world: cart kinematics and dynamics, DC motors and drives, the arm (paper §4).

``Plant`` is the surface the simulation loop uses; ``BuiltinPlant`` implements it
with exact discretisation of the linear electro-mechanical part. Derivation and
assumptions: docs/dynamics.md.
"""

from ncsm.plant.builtin import BuiltinPlant
from ncsm.plant.interface import EnergyLedger, Plant

__all__ = ["BuiltinPlant", "EnergyLedger", "Plant"]
