"""Polls with a deadline, for tests: wait for a condition instead of sleeping a fixed time."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any


def wait_until(
    pred: Any,
    timeout_s: float,
    what: str,
    every: float = 0.05,
    detail: Callable[[], str] | None = None,
) -> Any:
    """Poll `pred()` until it is truthy (returned) or `timeout_s` passes (AssertionError, with
    `detail()` appended: a log tail, say, so a failure on CI can be read without a re-run)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(every)
    more = f"\n{detail()}" if detail is not None else ""
    raise AssertionError(f"timed out after {timeout_s}s waiting for {what}{more}")


def port_open(endpoint: str) -> bool:
    """True once something accepts TCP connections on `tcp/host:port` or `host:port`."""
    host, _, port = endpoint.removeprefix("tcp/").rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=0.2):
            return True
    except OSError:
        return False
