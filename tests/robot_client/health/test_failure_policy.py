"""The failure policy: which faults are outages, which cannot heal, and the bounded backoff."""

from __future__ import annotations

import errno
import logging
import sqlite3
import urllib.error

import pytest
from algosdk.error import AlgodHTTPError
from hypothesis import given
from hypothesis import strategies as st

from mob.contracts.errors import ContractsError
from mob.robot_client.errors import JournalError, PublishError
from mob.robot_client.health.failure_policy import (
    BACKOFF_MAX_S,
    Fault,
    Outages,
    Service,
    classify,
)
from mob.robot_client.ipfs.errors import IpfsRpcError, IpfsUnavailableError


def _raised_from(outer: BaseException, inner: BaseException) -> BaseException:
    try:
        try:
            raise inner
        except BaseException as exc:
            raise outer from exc
    except BaseException as got:
        return got


@pytest.mark.parametrize(
    ("exc", "service"),
    [
        (urllib.error.URLError(ConnectionRefusedError(111, "Connection refused")), Service.ALGOD),
        (ConnectionResetError(104, "reset"), Service.ALGOD),
        (TimeoutError("timed out"), Service.ALGOD),
        (AlgodHTTPError("bad gateway", 502), Service.ALGOD),
        (IpfsUnavailableError("IPFS_API: no IPFS RPC"), Service.IPFS),
        # the publish step wraps the node's error; the cause decides
        (_raised_from(PublishError("pin map"), IpfsUnavailableError("down")), Service.IPFS),
        (_raised_from(ContractsError("job"), urllib.error.URLError("refused")), Service.ALGOD),
    ],
)
def test_transient_outages_name_the_service(exc: BaseException, service: Service) -> None:
    fault = classify(exc)
    assert fault is not None and fault.transient and fault.service is service


@pytest.mark.parametrize(
    "exc",
    [
        OSError(errno.ENOSPC, "No space left on device"),
        sqlite3.OperationalError("database or disk is full"),
        sqlite3.DatabaseError("file is not a database"),
        JournalError("journal x: unreadable"),
        # a full disk under a wrapper still cannot heal, even though it is also an OSError
        _raised_from(PublishError("pin"), OSError(errno.ENOSPC, "No space left on device")),
    ],
)
def test_disk_full_and_corrupt_journal_cannot_heal(exc: BaseException) -> None:
    fault = classify(exc)
    assert fault is not None and not fault.transient and fault.reason


@pytest.mark.parametrize(
    "exc",
    [
        ValueError("a bug"),
        AlgodHTTPError("logic eval error: assert failed", 400),  # a refusal, not an outage
        urllib.error.HTTPError("http://x/v2/applications/9", 404, "Not Found", {}, None),  # type: ignore[arg-type]
        IpfsRpcError("add: bad request"),
        ContractsError("rule: bid_price"),
        sqlite3.OperationalError("no such table: intents"),
    ],
)
def test_refusals_and_bugs_are_not_service_faults(exc: BaseException) -> None:
    assert classify(exc) is None


def test_a_cycle_in_the_cause_chain_terminates() -> None:
    a, b = ValueError("a"), ValueError("b")
    a.__cause__, b.__cause__ = b, a
    assert classify(a) is None


@given(st.lists(st.floats(min_value=0.0, max_value=3600.0), min_size=1, max_size=60))
def test_backoff_doubles_and_is_bounded(gaps: list[float]) -> None:
    out = Outages(first_s=0.5, max_s=BACKOFF_MAX_S)
    fault = Fault(Service.IPFS, "down")
    now, waits = 1000.0, []
    for gap in gaps:
        now += gap
        out.failed(fault, now=now)
        waits.append(out.delay(Service.IPFS, now=now))
    assert all(0.0 < w <= BACKOFF_MAX_S for w in waits)
    assert waits == sorted(waits)  # never shorter while the outage lasts
    assert waits[0] == 0.5
    assert not out.due(Service.IPFS, now=now) and out.due(Service.IPFS, now=now + BACKOFF_MAX_S)
    assert out.due(Service.ALGOD, now=now)  # one service down does not hold the others
    out.ok(Service.IPFS)
    assert out.waiting() == [] and out.delay(Service.IPFS) == 0.0


def test_one_warning_per_outage_then_reminders(caplog: pytest.LogCaptureFixture) -> None:
    out = Outages(who="robot r")
    fault = Fault(Service.ALGOD, "URLError: refused")
    with caplog.at_level(logging.INFO, logger="mob.robot_client.health.failure_policy"):
        for i in range(1000):
            out.failed(fault, now=5000.0 + i * 0.01)  # 10 s of failures
        out.ok(Service.ALGOD)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines
    assert "algod unavailable" in lines[0] and "is back" in lines[1]
    waits = out.waiting()
    assert waits == []


def test_waiting_describes_the_outage() -> None:
    out = Outages()
    out.failed(Fault(Service.IPFS, "IpfsUnavailableError: no IPFS RPC"), now=100.0)
    (w,) = out.waiting()
    assert w.service == "ipfs" and w.attempts == 1
    assert (
        w.describe(now=112.0) == "waiting for ipfs since 12 s (IpfsUnavailableError: no IPFS RPC)"
    )
