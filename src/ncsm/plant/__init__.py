"""The true world: cart kinematics and dynamics, DC motors and drives, the arm (paper §4).

``Plant`` is the surface the simulation loop uses; ``BuiltinPlant`` implements it
with exact discretisation of the linear electro-mechanical part. Derivation and
assumptions: docs/dynamics.md.
"""

import numpy as np
from numpy.typing import ArrayLike

from ncsm.plant.builtin import BuiltinPlant, Traction
from ncsm.plant.interface import EnergyLedger, Plant
from ncsm.plant.terrain import Terrain
from ncsm.scenario import Scenario


def make_plant(scenario: Scenario, dt: float, pose0: ArrayLike, theta3_0: float) -> Plant:
    """The plant ``[plant] engine`` selects, at rest at ``pose0`` (x, y, φ in W) with the arm at θ3_0 (rad)."""
    if scenario.plant.engine == "mujoco":
        from ncsm.plant.mujoco_plant import MujocoPlant  # MuJoCo (and its GL) only when asked for

        return MujocoPlant(scenario, dt, pose0, theta3_0, terrain=make_terrain(scenario))
    traction = None
    if scenario.plant.slips:  # the slip bursts' own stream of the run's seed (model, vision, faults come first)
        rng = np.random.default_rng(np.random.SeedSequence(scenario.run.seed).spawn(4)[3])
        traction = Traction.from_config(scenario.plant, scenario.run.duration_s, rng)
    return BuiltinPlant(scenario.platform, scenario.motors, scenario.arm, dt, pose0, theta3_0, traction,
                        make_terrain(scenario))


def make_terrain(scenario: Scenario) -> Terrain | None:
    """The ground ``[plant] terrain_*`` asks for, drawn from its own stream of the run's seed (child 4: model,
    vision, faults and slip come first); None for flat ground."""
    p = scenario.plant
    if p.terrain_amplitude_m <= 0.0:
        return None
    rng = np.random.default_rng(np.random.SeedSequence(scenario.run.seed).spawn(5)[4])
    return Terrain.draw(p.terrain_amplitude_m, p.terrain_wavelength_m, scenario.platform.track,
                        scenario.platform.caster_x, rng)


__all__ = ["BuiltinPlant", "EnergyLedger", "Plant", "Terrain", "Traction", "make_plant", "make_terrain"]
