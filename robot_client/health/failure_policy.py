"""One failure policy for every external service a participant uses (algod, IPFS, the Zenoh
router).

`classify` sorts an exception into one of three:

- a **transient outage** of a named service (connection refused or reset, a timeout, an HTTP
  5xx): the caller retries with bounded exponential backoff, for as long as the job's deadlines
  allow, and shows it (`Outages.waiting`: "waiting for ipfs since 12 s");
- **unhealable** (the disk is full, the journal is corrupt or unreadable): retrying cannot help
  and carrying on would report "running" while nothing can be recorded, so the process exits
  with a one-line reason and `EXIT_UNHEALABLE`, for a supervisor to restart it once a person
  has fixed the cause;
- anything else: a bug or a refusal the caller handles itself (None).

The policy keeps no thread and sleeps nowhere: callers ask `Outages.delay()` how long to wait.
"""

from __future__ import annotations

import errno
import http.client
import logging
import socket
import sqlite3
import time
import urllib.error
from dataclasses import dataclass, field
from enum import StrEnum

from algosdk.error import AlgodHTTPError
from pydantic import BaseModel, ConfigDict

from mob.robot_client.errors import JournalError, RobotClientError
from mob.robot_client.ipfs.errors import IpfsNotFoundError, IpfsUnavailableError

log = logging.getLogger(__name__)

#: Exit code of a daemon or client that stopped on a fault it cannot heal (2 is bad input).
EXIT_UNHEALABLE = 3

BACKOFF_FIRST_S = 0.5
BACKOFF_MAX_S = 8.0  # a restarted service is noticed within this long
REMIND_EVERY_S = 30.0  # one "still waiting" line per service per this long, not one per try


class Service(StrEnum):
    ALGOD = "algod"
    IPFS = "ipfs"
    ZENOH = "zenoh"


class Unhealable(RobotClientError, RuntimeError):
    """A fault retrying cannot fix (disk full, corrupt journal): the process exits."""


@dataclass(frozen=True)
class Fault:
    """What `classify` made of an exception."""

    service: Service | None  # the service that is down (transient), or None (unhealable)
    reason: str  # one line, for the log and the status

    @property
    def transient(self) -> bool:
        return self.service is not None


_NO_SPACE = {errno.ENOSPC, errno.EDQUOT, errno.EROFS}


def _chain(exc: BaseException) -> list[BaseException]:
    """`exc` and the exceptions it was raised from, outermost first (cycle-safe)."""
    out: list[BaseException] = []
    cur: BaseException | None = exc
    while cur is not None and cur not in out and len(out) < 16:
        out.append(cur)
        cur = cur.__cause__ or cur.__context__
    return out


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".strip().rstrip(":")[:300]


def classify(exc: BaseException) -> Fault | None:
    """Transient outage of a service, unhealable, or None (not a service fault)."""
    chain = _chain(exc)
    for e in chain:  # unhealable first: a full disk also surfaces as an OSError
        if isinstance(e, OSError) and e.errno in _NO_SPACE:
            return Fault(None, f"disk full or read-only: {_one_line(e)}")
        if isinstance(e, sqlite3.OperationalError) and any(
            s in str(e) for s in ("disk is full", "disk I/O error", "readonly database")
        ):
            return Fault(None, f"journal cannot be written: {_one_line(e)}")
        if isinstance(e, sqlite3.DatabaseError) and not isinstance(e, sqlite3.OperationalError):
            return Fault(None, f"journal is corrupt: {_one_line(e)}")
        if isinstance(e, JournalError) and "unreadable" in str(e):
            return Fault(None, f"journal is corrupt: {_one_line(e)}")
    for e in chain:
        if isinstance(e, IpfsUnavailableError | IpfsNotFoundError):
            return Fault(Service.IPFS, _one_line(e))
    for e in chain:
        if isinstance(e, AlgodHTTPError | urllib.error.HTTPError):
            if e.code is None or e.code >= 500:
                return Fault(Service.ALGOD, _one_line(e))
            return None  # the service answered: a 4xx is a refusal, not an outage
        if isinstance(
            e,
            urllib.error.URLError
            | ConnectionError
            | socket.timeout
            | TimeoutError
            | http.client.HTTPException,
        ):
            return Fault(Service.ALGOD, _one_line(e))
    return None


class ServiceWait(BaseModel):
    """One service that is down, as `mob robot status` and `mob order list` show it."""

    model_config = ConfigDict(frozen=True)

    service: str
    since: float  # unix time of the first failure of this outage
    attempts: int
    last_error: str

    def describe(self, now: float | None = None) -> str:
        waited = (now or time.time()) - self.since
        return f"waiting for {self.service} since {waited:.0f} s ({self.last_error})"


@dataclass
class _Outage:
    since: float
    attempts: int = 0
    last_error: str = ""
    reminded: float = 0.0
    next_try: float = 0.0


@dataclass
class Outages:
    """The services that are down right now, each with its own bounded exponential backoff.

    `failed(fault)` after a transient fault, `ok(service)` after a success that needed it;
    `due(service)` says whether to try that service again yet, so one service's outage never
    slows the work that does not need it (an IPFS outage does not stop the bidding)."""

    who: str = "participant"
    first_s: float = BACKOFF_FIRST_S
    max_s: float = BACKOFF_MAX_S
    _down: dict[Service, _Outage] = field(default_factory=dict)

    def backoff(self, attempts: int) -> float:
        """Wait after the `attempts`-th failure in a row: doubling, at most `max_s`."""
        return float(min(self.max_s, self.first_s * 2 ** max(0, attempts - 1)))

    def failed(self, fault: Fault, now: float | None = None) -> None:
        assert fault.service is not None, "unhealable faults are raised, not waited out"
        now = time.time() if now is None else now
        o = self._down.get(fault.service)
        if o is None:
            o = self._down[fault.service] = _Outage(since=now, reminded=now)
            log.warning(
                "%s: %s unavailable (%s): retrying with backoff up to %.0f s",
                self.who,
                fault.service,
                fault.reason,
                self.max_s,
            )
        elif now - o.reminded >= REMIND_EVERY_S:
            o.reminded = now
            log.warning(
                "%s: still waiting for %s since %.0f s (%d attempts; %s)",
                self.who,
                fault.service,
                now - o.since,
                o.attempts + 1,
                fault.reason,
            )
        o.attempts += 1
        o.last_error = fault.reason
        o.next_try = now + self.backoff(o.attempts)

    def ok(self, *services: Service) -> None:
        """These services answered (none given: all of them)."""
        for s in services or tuple(self._down):
            o = self._down.pop(s, None)
            if o is not None:
                log.info(
                    "%s: %s is back after %.1f s (%d failed attempts)",
                    self.who,
                    s,
                    time.time() - o.since,
                    o.attempts,
                )

    def down(self, service: Service) -> bool:
        return service in self._down

    def due(self, service: Service, now: float | None = None) -> bool:
        """Whether to try `service` now: it is up, or its backoff has passed."""
        o = self._down.get(service)
        return o is None or (time.time() if now is None else now) >= o.next_try

    def delay(self, service: Service, now: float | None = None) -> float:
        """Seconds until `service` is due again (0 when it is up)."""
        o = self._down.get(service)
        if o is None:
            return 0.0
        return max(0.0, o.next_try - (time.time() if now is None else now))

    def waiting(self) -> list[ServiceWait]:
        return [
            ServiceWait(
                service=s.value, since=o.since, attempts=o.attempts, last_error=o.last_error
            )
            for s, o in sorted(self._down.items())
        ]
