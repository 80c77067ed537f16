"""Errors raised by the `simulation` package: one base class, leaves mix in stdlib types."""

from __future__ import annotations

from mob.core.errors import MobError


class SimulationError(MobError):
    """Base class of every error the `simulation` package raises on purpose."""


class SimulationParameterError(SimulationError, ValueError):
    """A simulation parameter is out of range; the message names the field."""


class TerrainError(SimulationError, ValueError):
    """A DEM cannot be built, loaded or queried as asked."""


class OutOfTerrainError(TerrainError):
    """A position lies outside the loaded terrain."""


class OptionalDependencyError(SimulationError, ImportError):
    """A feature needs an optional extra that is not installed."""


class PlanningError(SimulationError, RuntimeError):
    """No traversable path exists between two positions."""


class EmulationError(SimulationError, RuntimeError):
    """The mesh emulator could not build, run or tear down a mesh as asked."""


class EmulationUnavailable(EmulationError):
    """This machine cannot emulate a mesh (not root, no /dev/net/tun, no ns-3): the reason."""
