"""BackPropagation's relay decision on the emulator's DEM: none when the goal is in reach, a
relay point that links both ends when it is not (also around a ridge)."""

from __future__ import annotations

import pytest

from mob.simulation.emulation.radio_link import LinkModel, build_terrain
from mob.simulation.emulation.relay_plan import plan_relays
from mob.simulation.emulation.scenario import HostSpec, MeshScenario, Ridge, TerrainSpec
from mob.simulation.two_ray import RadioParams

HELPERS = [(0.0, 20.0), (0.0, -20.0), (-15.0, 5.0)]


def _links(spec: TerrainSpec, goal: tuple[float, float], relay: tuple[float, float]) -> dict:
    scn = MeshScenario(
        hosts=[HostSpec(name="l", role="lander"), HostSpec(name="g"), HostSpec(name="r")],
        terrain=spec,
    )
    return {(p.a, p.b): p.up for p in LinkModel(scn).losses([(0.0, 0.0), goal, relay])}


def test_a_goal_in_reach_needs_no_relay() -> None:
    t = build_terrain(TerrainSpec(kind="flat", size_m=1000.0))
    p = plan_relays(t, RadioParams(), (20.0, 0.0), (60.0, 0.0), HELPERS)
    assert p.reachable_alone and p.relays == () and not p.aborted
    assert 0 < p.decided_after_s < 5


@pytest.mark.parametrize(
    ("spec", "goal"),
    [
        (TerrainSpec(kind="flat", size_m=1000.0), (200.0, 0.0)),
        (
            TerrainSpec(
                kind="flat",
                size_m=600.0,
                ridges=[Ridge(x0=55.0, y0=-5.0, x1=55.0, y1=90.0, height_m=15.0, width_m=6.0)],
            ),
            (107.4, 32.5),
        ),
    ],
    ids=["too-far", "behind-a-ridge"],
)
def test_a_goal_out_of_reach_gets_a_relay_that_links_both_ends(
    spec: TerrainSpec, goal: tuple[float, float]
) -> None:
    t = build_terrain(spec)
    alone = _links(spec, goal, (0.0, 500.0))
    assert not alone[(0, 1)]  # the lander does not reach the goal by itself
    p = plan_relays(t, RadioParams(), (20.0, 0.0), goal, HELPERS)
    assert not p.reachable_alone and len(p.relays) == 1
    links = _links(spec, goal, p.relays[0])
    assert links[(0, 2)] and links[(1, 2)], (p.relays, links)
    again = plan_relays(t, RadioParams(), (20.0, 0.0), goal, HELPERS)
    assert again == p  # simulated time only: the same plan every time
