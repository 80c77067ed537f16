"""Two-ray ground-reflection received power (thesis eq. 6.1) and the radio parameters.

    P_r(d) = P_t G_t G_r h_t^2 h_r^2 / d^4          valid for d >> 20 h_t^2 h_r^2 / lambda

Below the crossover distance d_c = 4 pi h_t h_r / lambda the direct and reflected rays do not
yet cancel and the two-ray formula over-predicts the power (it diverges as d -> 0), so we use
free-space Friis there: P_t G_t G_r (lambda / (4 pi d))^2. The two expressions are equal at
d_c, so the model is continuous and strictly decreasing in d.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

from mob.simulation import shannon
from mob.simulation.errors import SimulationParameterError


class Antenna(BaseModel):
    """One robot's antenna (thesis Table 6.1 / 6.3; same field names as robot datasheets)."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    transmit_power_w: float = Field(default=0.063, gt=0, description="P_t, W")
    gain: float = Field(default=0.519, gt=0, description="linear gain G")
    height_m: float = Field(default=0.3, gt=0, description="antenna height above ground, m")
    wavelength_m: float = Field(default=0.125, gt=0, description="lambda, m (2.4 GHz: 0.125)")


class RadioParams(BaseModel):
    """Link budget shared by the whole mesh (thesis Table 6.1).

    The thesis prints T = -273.15 (garbled) and no bandwidth; we take a 40 MHz 802.11n channel
    and 100 K (lunar night / polar surface, Diviner), which with the Table 6.3 antenna gives a
    ~123 m sufficient-rate radius and ~144 m sensitivity range, i.e. the "four antennas reach
    about 400 m" of protocol 6.4.4.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    threshold_dbm: float = Field(default=-95.0, lt=0, description="sensitivity P_th, dBm")
    desired_rate_mbps: float = Field(default=100.0, gt=0, description="required rate, Mb/s")
    theoretical_to_real: float = Field(default=0.7, gt=0, le=1, description="capacity factor")
    bandwidth_hz: float = Field(default=40e6, gt=0, description="channel bandwidth B, Hz")
    temperature_k: float = Field(default=100.0, gt=0, description="noise temperature T, K")

    @property
    def threshold_w(self) -> float:
        return float(shannon.dbm_to_w(self.threshold_dbm))

    @property
    def noise_w(self) -> float:
        return shannon.noise_power_w(self.temperature_k, self.bandwidth_hz)

    @property
    def rate_power_w(self) -> float:
        """Received power that yields exactly the desired real rate."""
        s = shannon.snr_for_capacity(
            self.desired_rate_mbps * 1e6, self.bandwidth_hz, self.theoretical_to_real
        )
        return s * self.noise_w


def crossover_m(h_t: ArrayLike, h_r: ArrayLike, wavelength: float) -> NDArray[np.float64]:
    """d_c = 4 pi h_t h_r / lambda, where Friis and two-ray meet."""
    return 4.0 * math.pi * np.asarray(h_t) * np.asarray(h_r) / wavelength


def validity_bound_m(h_t: ArrayLike, h_r: ArrayLike, wavelength: float) -> NDArray[np.float64]:
    """The thesis's bound: eq. 6.1 holds for d >> 20 h_t^2 h_r^2 / lambda."""
    return 20.0 * np.asarray(h_t) ** 2 * np.asarray(h_r) ** 2 / wavelength


def received_power_w(
    d: ArrayLike,
    p_t: ArrayLike,
    g_t: ArrayLike,
    g_r: ArrayLike,
    h_t: ArrayLike,
    h_r: ArrayLike,
    wavelength: float,
) -> NDArray[np.float64]:
    """Received power in W (two-ray above the crossover, Friis below); vectorised."""
    dd = np.asarray(d, dtype=np.float64)
    if np.any(dd < 0):
        raise SimulationParameterError("distance d must be >= 0")
    ht = np.asarray(h_t, dtype=np.float64)
    hr = np.asarray(h_r, dtype=np.float64)
    base = np.asarray(p_t, dtype=np.float64) * np.asarray(g_t) * np.asarray(g_r)
    dc = 4.0 * math.pi * ht * hr / wavelength
    # Tiny floor: co-located antennas get the Friis power at 1 cm rather than infinity.
    ds = np.maximum(dd, 1e-2)
    two_ray = base * ht**2 * hr**2 / ds**4
    friis = base * (wavelength / (4.0 * math.pi * ds)) ** 2
    return np.where(ds >= dc, two_ray, friis)


def range_for_power_m(power_w: float, tx: Antenna, rx: Antenna) -> float:
    """Largest distance at which the received power is still >= `power_w`."""
    if power_w <= 0:
        raise SimulationParameterError(f"power_w must be > 0, got {power_w}")
    base = tx.transmit_power_w * tx.gain * rx.gain
    d2 = (base * tx.height_m**2 * rx.height_m**2 / power_w) ** 0.25
    dc = 4.0 * math.pi * tx.height_m * rx.height_m / tx.wavelength_m
    if d2 >= dc:
        return float(d2)
    return float(math.sqrt(base / power_w) * tx.wavelength_m / (4.0 * math.pi))


def link_range_m(radio: RadioParams, tx: Antenna, rx: Antenna) -> float:
    """TR: the distance where the received power falls to the sensitivity threshold."""
    return range_for_power_m(radio.threshold_w, tx, rx)


def rate_range_m(radio: RadioParams, tx: Antenna, rx: Antenna) -> float:
    """Radius of the sufficient-rate circle (used by the goal updater and as FBA's OR)."""
    return min(range_for_power_m(radio.rate_power_w, tx, rx), link_range_m(radio, tx, rx))
