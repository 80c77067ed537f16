"""The emulation tests that need root, /dev/net/tun and ns-3 are marked with `needs_mesh`:
they are skipped, with the reason printed, only where one of those is missing."""

from __future__ import annotations

import pytest

from mob.simulation.emulation.emulator import check_machine
from mob.simulation.errors import EmulationUnavailable


def _why_not() -> str:
    try:
        check_machine()
    except EmulationUnavailable as exc:
        return str(exc)
    return ""


WHY_NOT = _why_not()
needs_mesh = pytest.mark.skipif(bool(WHY_NOT), reason=f"mesh emulation unavailable: {WHY_NOT}")
