"""Errors raised by the `robot_client` package: one base class, leaves mix in stdlib types."""

from __future__ import annotations


class RobotClientError(Exception):
    """Base class of every error the `robot_client` package raises on purpose."""
