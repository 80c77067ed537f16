"""Deliberate misbehaviour for the fault tests, behind the one switch `DaemonConfig.fault`.

The daemon's code names the places where a fault may act (`Failpoint`) and asks `hit(name)`;
nothing else in the robot reads `cfg.fault`. With the default `none` every `hit` is False, so the
production paths are the test paths minus these few branches:

    never-deliver       `hit`: the adversary underbids its own cost, then never executes
    crash-after-funded  `crash`: exit hard (as a kill -9 would) when its job is funded
    crash-after-buy     `crash(once=...)`: exit hard right after a purchase confirmed, once per
                        job (a journal fact), so the restarted daemon must finish the job
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from enum import StrEnum
from typing import Protocol

from mob.robot_client.robot.config import Fault

log = logging.getLogger(__name__)

#: the exit status of a process killed by SIGKILL, which the crash failpoints imitate
CRASH_STATUS = 137


class Failpoint(StrEnum):
    """A named place where a configured fault acts (values: the `DaemonConfig.fault` names)."""

    NEVER_DELIVER = "never-deliver"
    CRASH_AFTER_FUNDED = "crash-after-funded"
    CRASH_AFTER_BUY = "crash-after-buy"


class OnceStore(Protocol):
    """Where a once-only failpoint remembers it fired (the journal's facts: kill -9 safe)."""

    def failpoint_fired(self, once_key: str) -> bool: ...

    def set_failpoint_fired(self, once_key: str) -> None: ...


class Failpoints:
    """The configured fault, if any, and the checks of it."""

    def __init__(
        self,
        fault: Fault,
        store: OnceStore | None = None,
        exit: Callable[[int], object] = os._exit,
    ) -> None:
        self.armed: Failpoint | None = None if fault == "none" else Failpoint(fault)
        self.store = store
        self._exit = exit

    def hit(self, name: Failpoint) -> bool:
        """True when the configured fault is `name`."""
        return self.armed is name

    def crash(self, name: Failpoint, why: str, *, once: str | None = None) -> None:
        """Exit hard, journal left as it is, when `name` is armed - at most once per `once` key
        (remembered in the store before exiting) when one is given."""
        if not self.hit(name):
            return
        if once is not None:
            if self.store is None:
                raise ValueError(f"failpoint {name}: a once-only crash needs a store")
            if self.store.failpoint_fired(once):
                return
            self.store.set_failpoint_fired(once)
        log.error("fault injection (%s): crashing %s", name.value, why)
        self._exit(CRASH_STATUS)
