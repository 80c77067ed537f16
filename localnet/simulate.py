"""`POST /v2/transactions/simulate` placeholder (filled in below)."""

from __future__ import annotations

from typing import Any

from localnet.errors import BadRequestError


def simulate(node: Any, request: dict[str, Any]) -> dict[str, Any]:
    raise BadRequestError("simulate is not available yet")
