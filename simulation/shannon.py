"""Shannon-Hartley capacity of a link (thesis eq. 6.2-6.3).

    C = B log2(1 + SNR),  SNR = P_r / (k T B)

The thesis multiplies the ideal capacity by an empirical theoretical-to-real factor in (0, 1]
(Table 6.1) to account for protocol overhead; `real_capacity` applies it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mob.simulation.errors import SimulationParameterError

BOLTZMANN_J_K = 1.380649e-23


def noise_power_w(temperature_k: float, bandwidth_hz: float) -> float:
    """Thermal noise power k T B in watts."""
    if temperature_k <= 0:
        raise SimulationParameterError(f"temperature_k must be > 0 K, got {temperature_k}")
    if bandwidth_hz <= 0:
        raise SimulationParameterError(f"bandwidth_hz must be > 0, got {bandwidth_hz}")
    return BOLTZMANN_J_K * temperature_k * bandwidth_hz


def snr(
    received_power_w: ArrayLike, temperature_k: float, bandwidth_hz: float
) -> NDArray[np.float64]:
    """Linear signal-to-noise ratio P_r / (k T B)."""
    return np.asarray(received_power_w, dtype=np.float64) / noise_power_w(
        temperature_k, bandwidth_hz
    )


def capacity_bps(snr_linear: ArrayLike, bandwidth_hz: float) -> NDArray[np.float64]:
    """Ideal capacity B log2(1 + SNR) in bit/s; negative SNR is refused."""
    s = np.asarray(snr_linear, dtype=np.float64)
    if np.any(s < 0):
        raise SimulationParameterError("snr_linear must be >= 0")
    return bandwidth_hz * np.log2(1.0 + s)


def real_capacity_bps(
    snr_linear: ArrayLike, bandwidth_hz: float, theoretical_to_real: float
) -> NDArray[np.float64]:
    """Capacity scaled by the thesis's theoretical-to-real factor (Table 6.1)."""
    if not 0.0 < theoretical_to_real <= 1.0:
        raise SimulationParameterError(
            f"theoretical_to_real must be in (0, 1], got {theoretical_to_real}"
        )
    return theoretical_to_real * capacity_bps(snr_linear, bandwidth_hz)


def snr_for_capacity(capacity: float, bandwidth_hz: float, theoretical_to_real: float) -> float:
    """Inverse of `real_capacity_bps`: the linear SNR giving `capacity` bit/s."""
    return float(2.0 ** (capacity / (theoretical_to_real * bandwidth_hz)) - 1.0)


def dbm_to_w(dbm: ArrayLike) -> NDArray[np.float64]:
    return 10.0 ** ((np.asarray(dbm, dtype=np.float64) - 30.0) / 10.0)


def w_to_dbm(watts: ArrayLike) -> NDArray[np.float64]:
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.asarray(watts, dtype=np.float64)) + 30.0
