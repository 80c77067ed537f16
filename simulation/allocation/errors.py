"""Errors of the allocation experiments (leaves of `mob.simulation.errors.SimulationError`)."""

from __future__ import annotations

from mob.simulation.errors import SimulationError


class AllocationError(SimulationError):
    """Base class of every error the allocation experiments raise on purpose."""


class AllocationConfigError(AllocationError, ValueError):
    """An experiment parameter is out of range; the message names the field."""


class SolverError(AllocationError, RuntimeError):
    """The centralised solver found no assignment (e.g. a task nobody can do)."""


class ChainUnavailableError(AllocationError, RuntimeError):
    """`--chain` needs the Template contract client and a localnet that are not available."""
