"""`mob grid` commands (thin layer; logic lives in the goldberg package)."""

from __future__ import annotations

import typer

from mob.scripts.common import JsonOpt, cli_errors, emit

app = typer.Typer(
    help="Moon grid: H3 cells on the lunar sphere and Goldberg polyhedra.", no_args_is_help=True
)


def _point_or_cell(text: str) -> tuple[float, float] | str:
    """'LAT,LON' -> point; anything else is taken as an H3 cell id."""
    if "," in text:
        lat_s, lon_s = text.split(",", 1)
        try:
            return float(lat_s), float(lon_s)
        except ValueError:
            from mob.goldberg.errors import CellError

            raise CellError(f"point {text!r} must be 'LAT,LON' in degrees") from None
    return text


@app.command("cell")
def cell(
    lat: float = typer.Option(..., "--lat", help="Selenographic latitude, degrees."),
    lon: float = typer.Option(..., "--lon", help="Selenographic longitude, degrees."),
    res: int = typer.Option(12, "--res", help="H3 resolution (12 is ~2.95 m edge on the Moon)."),
    as_json: bool = JsonOpt,
) -> None:
    """The H3 cell at a lunar position: centre, edge, area, pentagon flag, neighbours."""
    from mob.goldberg.moon_grid import MoonGrid

    with cli_errors():
        grid = MoonGrid()
        info = grid.info(grid.cell(lat, lon, res))
        data = info.model_dump()
        if not as_json:
            data["neighbours"] = ", ".join(info.neighbours)
        emit(data, as_json, title=f"cell {info.cell}")


@app.command("distance")
def distance(
    a: str = typer.Argument(..., help="An H3 cell id or 'LAT,LON' (degrees)."),
    b: str = typer.Argument(..., help="An H3 cell id or 'LAT,LON' (degrees)."),
    as_json: bool = JsonOpt,
) -> None:
    """Great-circle distance on the Moon between two cells (centres) or points."""
    from mob.goldberg.moon_grid import MoonGrid

    with cli_errors():
        grid = MoonGrid()
        pa, pb = _point_or_cell(a), _point_or_cell(b)
        ca = grid.centre(pa) if isinstance(pa, str) else pa
        cb = grid.centre(pb) if isinstance(pb, str) else pb
        emit({"a": a, "b": b, "distance_m": grid.distance_m(ca, cb)}, as_json, title="distance")


@app.command("goldberg")
def goldberg(
    edge_m: float = typer.Option(..., "--edge-m", help="Wanted cell edge, m."),
    radius_m: float = typer.Option(1_737_400.0, "--radius-m", help="Body radius, m (Moon)."),
    polyhedron: str = typer.Option("any", "--class", help="Restrict to class 'I', 'II' or 'any'."),
    as_json: bool = JsonOpt,
) -> None:
    """Pick Goldberg parameters (l, m) for a wanted cell edge on a body."""
    from mob.goldberg.polyhedron import solve_for_edge

    with cli_errors():
        s = solve_for_edge(edge_m, radius_m, polyhedron)
        emit(s, as_json, title=f"GP({s.l},{s.m})")
