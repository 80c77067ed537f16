"""Kinematic simulation: lunar terrain, robots, two-ray radio mesh, connectivity, allocation."""

from __future__ import annotations

from mob.core.lazy import lazy_exports

# public name -> the module that defines it; imported on first use so that
# importing one module of the package does not load all of them
_EXPORTS = {
    "Antenna": "mob.simulation.two_ray",
    "BPAgent": "mob.simulation.backpropagation",
    "BPConfig": "mob.simulation.backpropagation",
    "BackPropagation": "mob.simulation.backpropagation",
    "ConnectivityConfig": "mob.simulation.connectivity_experiment",
    "FBAConfig": "mob.simulation.force_based",
    "Fleet": "mob.simulation.kinematics",
    "ForceBased": "mob.simulation.force_based",
    "LinkTable": "mob.simulation.mesh",
    "ProceduralTerrain": "mob.simulation.terrain",
    "RadioMesh": "mob.simulation.mesh",
    "RadioParams": "mob.simulation.two_ray",
    "RobotSpec": "mob.simulation.kinematics",
    "SimulationError": "mob.simulation.errors",
    "Terrain": "mob.simulation.terrain",
    "TerrainParams": "mob.simulation.terrain",
    "World": "mob.simulation.world",
    "capacity_bps": "mob.simulation.shannon",
    "drive_latlon": "mob.simulation.kinematics",
    "drive_waypoints": "mob.simulation.kinematics",
    "line_of_sight": "mob.simulation.line_of_sight",
    "link_range_m": "mob.simulation.two_ray",
    "load_dem": "mob.simulation.terrain",
    "run_once": "mob.simulation.connectivity_experiment",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
