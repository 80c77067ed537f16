"""`mob bench mesh`'s pure parts: the jitter it reports, and the demo topology its Table 5.1
rows are measured on (the relay sees both ends; the far robot does not see the lander)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mob.simulation.emulation.bench import _jitter_ms, ridge_scenario
from mob.simulation.emulation.radio_link import LinkModel


def _rows(rtts_s: list[float | None]) -> list[dict[str, float | None]]:
    return [{"rtt_s": r} for r in rtts_s]


def test_jitter_is_half_the_mean_change_between_consecutive_round_trips() -> None:
    assert _jitter_ms(_rows([0.001, 0.003, 0.002])) == pytest.approx((2 + 1) / 2 / 2)
    assert _jitter_ms(_rows([0.001, None, 0.002])) == pytest.approx(0.5)  # lost pings skipped
    assert _jitter_ms(_rows([0.001])) is None and _jitter_ms([]) is None


@given(st.lists(st.floats(0.0, 1.0), min_size=2, max_size=50), st.floats(0.0, 1.0))
def test_jitter_ignores_a_constant_delay_and_is_never_negative(rtts: list[float], c: float) -> None:
    j = _jitter_ms(_rows(list(rtts)))
    assert j is not None and j >= 0
    shifted = _jitter_ms(_rows([r + c for r in rtts]))
    assert shifted == pytest.approx(j, abs=1e-6)


def test_the_ridge_topology_needs_the_relay() -> None:
    scn = ridge_scenario(seed=3)
    assert scn.seed == 3 and [h.name for h in scn.hosts] == ["lander", "relay", "far"]
    pos = [(h.x, h.y) for h in scn.hosts]
    links = {(p.a, p.b): (p.up, p.los) for p in LinkModel(scn).losses(pos)}
    assert links[(0, 1)] == (True, True)  # lander - relay: line of sight
    assert links[(1, 2)] == (True, True)  # relay - far: line of sight past the ridge's end
    assert links[(0, 2)] == (False, False)  # lander - far: behind the ridge
