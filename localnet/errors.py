"""Errors raised by the `localnet` package: one base class, leaves mix in stdlib types."""

from __future__ import annotations

from mob.core.errors import MobError
from mob.core.errors import NotFoundError as CoreNotFoundError


class LocalnetError(MobError):
    """Base class of every error the `localnet` package raises on purpose."""


class EvaluatorError(LocalnetError, RuntimeError):
    """The go-algorand evaluator binary failed for a reason other than a rejected group."""


class RejectedError(LocalnetError, ValueError):
    """The evaluator rejected a transaction group; `message` reads like algod's."""

    def __init__(self, message: str, txid: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.txid = txid


class BadRequestError(LocalnetError, ValueError):
    """A request the node refuses before evaluation (malformed, oversized, incomplete group)."""


class NotFoundError(LocalnetError, CoreNotFoundError):
    """An id (account resource, app, asset, box, txid, round) the ledger does not know."""


class NodeStateError(LocalnetError, RuntimeError):
    """The localnet is not running, already running, or its data directory is unusable."""


class UnauthorizedError(LocalnetError, PermissionError):
    """A wallet password or handle token a KMD request gave is wrong or expired."""
