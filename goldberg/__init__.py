"""Moon grid: Goldberg polyhedra, H3 cells on the lunar sphere, local frames and coverage."""

from goldberg.constants import MOON_RADIUS_M
from goldberg.coverage import CoveragePlan, cell_coverage, coverage_plan, hexagon_coverage
from goldberg.encoding import asset_name_to_cell, cell_asset_name, cell_unit_name, unit_name_to_cell
from goldberg.local_frame import FlatteningError, LocalTangentPlane, flattening_error
from goldberg.moon_grid import CellInfo, MoonGrid
from goldberg.polyhedron import GoldbergPolyhedron, GoldbergSummary, solve_for_edge

__all__ = [
    "MOON_RADIUS_M",
    "CellInfo",
    "CoveragePlan",
    "FlatteningError",
    "GoldbergPolyhedron",
    "GoldbergSummary",
    "LocalTangentPlane",
    "MoonGrid",
    "asset_name_to_cell",
    "cell_asset_name",
    "cell_coverage",
    "cell_unit_name",
    "coverage_plan",
    "flattening_error",
    "hexagon_coverage",
    "solve_for_edge",
    "unit_name_to_cell",
]
