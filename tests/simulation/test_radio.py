from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.simulation import shannon, two_ray
from mob.simulation.errors import SimulationParameterError
from mob.simulation.mesh import RadioMesh
from mob.simulation.terrain import Terrain
from mob.simulation.two_ray import Antenna, RadioParams

ANT = Antenna()
distances = st.floats(min_value=0.05, max_value=5000.0, allow_nan=False)
heights = st.floats(min_value=0.05, max_value=5.0)


def p_r(d: float, h_t: float = 0.3, h_r: float = 0.3) -> float:
    return float(two_ray.received_power_w(d, 0.063, 0.519, 0.519, h_t, h_r, 0.125))


def test_eq_6_1_value_and_free_space_below_the_crossover() -> None:
    # Table 6.3 antenna at 100 m: 0.063 * 0.519^2 * 0.3^4 / 100^4.
    assert p_r(100.0) == pytest.approx(0.063 * 0.519**2 * 0.3**4 / 100.0**4)
    dc = float(two_ray.crossover_m(0.3, 0.3, 0.125))
    assert dc == pytest.approx(4 * math.pi * 0.09 / 0.125)
    friis = 0.063 * 0.519**2 * (0.125 / (4 * math.pi * 5.0)) ** 2
    assert p_r(5.0) == pytest.approx(friis)
    # Continuous at the crossover.
    assert p_r(dc * (1 - 1e-9)) == pytest.approx(p_r(dc * (1 + 1e-9)), rel=1e-6)
    assert float(two_ray.validity_bound_m(0.3, 0.3, 0.125)) == pytest.approx(20 * 0.0081 / 0.125)


@settings(max_examples=200, deadline=None)
@given(d1=distances, d2=distances, ht=heights, hr=heights)
def test_power_decreases_with_distance(d1: float, d2: float, ht: float, hr: float) -> None:
    lo, hi = sorted((d1, d2))
    if hi - lo < 1e-6:
        return
    assert p_r(lo, ht, hr) > p_r(hi, ht, hr)


@settings(max_examples=200, deadline=None)
@given(d=distances, ht=heights, hr=heights)
def test_power_is_reciprocal_in_the_antennas(d: float, ht: float, hr: float) -> None:
    assert p_r(d, ht, hr) == pytest.approx(p_r(d, hr, ht), rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    s1=st.floats(min_value=0, max_value=1e9),
    s2=st.floats(min_value=0, max_value=1e9),
    b=st.floats(min_value=1e3, max_value=1e9),
)
def test_capacity_is_monotone_in_snr(s1: float, s2: float, b: float) -> None:
    lo, hi = sorted((s1, s2))
    assert float(shannon.capacity_bps(lo, b)) <= float(shannon.capacity_bps(hi, b))


def test_shannon_values_and_inverse() -> None:
    assert float(shannon.capacity_bps(1.0, 20e6)) == pytest.approx(20e6)
    noise = shannon.noise_power_w(100.0, 40e6)
    assert noise == pytest.approx(1.380649e-23 * 100 * 40e6)
    s = shannon.snr_for_capacity(100e6, 40e6, 0.7)
    assert float(shannon.real_capacity_bps(s, 40e6, 0.7)) == pytest.approx(100e6)
    assert float(shannon.w_to_dbm(shannon.dbm_to_w(-95.0))) == pytest.approx(-95.0)
    with pytest.raises(SimulationParameterError, match="temperature_k"):
        shannon.noise_power_w(0.0, 1e6)
    with pytest.raises(SimulationParameterError, match="theoretical_to_real"):
        shannon.real_capacity_bps(1.0, 1e6, 1.5)


def test_ranges_invert_the_link_budget() -> None:
    radio = RadioParams()
    tr = two_ray.link_range_m(radio, ANT, ANT)
    orr = two_ray.rate_range_m(radio, ANT, ANT)
    assert p_r(tr) == pytest.approx(radio.threshold_w, rel=1e-9)
    cap = shannon.real_capacity_bps(
        p_r(orr) / radio.noise_w, radio.bandwidth_hz, radio.theoretical_to_real
    )
    assert float(cap) == pytest.approx(radio.desired_rate_mbps * 1e6, rel=1e-9)
    assert 100.0 < orr < tr < 200.0  # about four hops reach the protocol's 400 m


@settings(max_examples=40, deadline=None)
@given(pts=st.lists(st.tuples(st.floats(-300, 300), st.floats(-300, 300)), min_size=2, max_size=6))
def test_links_are_symmetric_for_identical_antennas(pts: list[tuple[float, float]]) -> None:
    terrain = Terrain.flat(800.0, 5.0)
    pos = np.array(pts)
    mesh = RadioMesh(terrain, RadioParams(), [ANT] * len(pos))
    flipped = RadioMesh(terrain, RadioParams(), [ANT] * len(pos))
    a = mesh.links(pos).capacity_matrix()
    b = flipped.links(pos[::-1]).capacity_matrix()[::-1, ::-1]
    assert np.allclose(a, a.T)
    assert np.allclose(a, b)
