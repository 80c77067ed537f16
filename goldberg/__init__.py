"""Moon grid: Goldberg polyhedra, H3 cells on the lunar sphere, local frames and coverage."""

from mob.goldberg.constants import MOON_RADIUS_M
from mob.goldberg.coverage import CoveragePlan, cell_coverage, coverage_plan, hexagon_coverage
from mob.goldberg.encoding import (
    asset_name_to_cell,
    cell_asset_name,
    cell_unit_name,
    unit_name_to_cell,
)
from mob.goldberg.local_frame import FlatteningError, LocalTangentPlane, flattening_error
from mob.goldberg.moon_grid import CellInfo, MoonGrid
from mob.goldberg.polyhedron import GoldbergPolyhedron, GoldbergSummary, solve_for_edge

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
