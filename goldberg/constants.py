"""Physical constants of the bodies the grid is laid on."""

from __future__ import annotations

# IAU mean radius of the Moon (thesis 4.3.3 uses 1737.4 km).
MOON_RADIUS_M = 1_737_400.0
# Mean radius H3 uses internally for its Earth units (km / m); only for documentation/tests.
H3_EARTH_RADIUS_M = 6_371_007.180918475
