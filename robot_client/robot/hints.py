"""Whether a Zenoh job announcement is true: the job exists on chain as announced.

Any key signs a valid announcement, so the daemon only lets one wake its loop (and count as
heard) when the job id is within the Template's job counter and the job box, if still there,
has the announced kind and cell. The check runs on the Zenoh thread and its chain reads are
bounded: the job counter is read at most once per `counter_every_s` (a job beyond the last
counter read is refused until then - the tick finds it anyway), and each job box at most once
(kind and cell never change; the answers are kept for the last `memory` job ids).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable

import h3

from mob.contracts.clients.template_client import TemplateClient
from mob.contracts.constants import TaskKind as ChainKind
from mob.contracts.errors import NotFoundError
from mob.robot_client.chain.market import KINDS
from mob.robot_client.mesh.transport import JobAnnouncement

COUNTER_EVERY_S = 0.5
MEMORY = 256

_Job = tuple[str, str] | None  # (kind, cell) of the job box; None: no box (expired, closed)


class AnnouncementCheck:
    """`why_false(body)`: None when the announced job is on chain as announced, else why not."""

    def __init__(
        self,
        tc: TemplateClient,
        known_counter: Callable[[], int],
        counter_every_s: float = COUNTER_EVERY_S,
        memory: int = MEMORY,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.tc = tc
        self._known = known_counter  # the daemon's last counter read (no chain read)
        self._counter = 0
        self._counter_at = -float("inf")
        self._every = counter_every_s
        self._jobs: OrderedDict[int, _Job] = OrderedDict()
        self._memory = memory
        self._clock = clock
        self._lock = threading.Lock()  # one Zenoh thread per subscription, but be safe

    def why_false(self, body: JobAnnouncement) -> str | None:
        if body.market != self.tc.app_id:
            return f"market {body.market} is not Template {self.tc.app_id}"
        with self._lock:
            counter = max(self._counter, self._known())
            if body.job_id > counter:
                now = self._clock()
                if now - self._counter_at >= self._every:
                    self._counter_at = now
                    self._counter = counter = max(counter, self.tc.job_counter())
            if not 1 <= body.job_id <= counter:
                return f"job {body.job_id} is not on chain (job counter {counter})"
            job = self._job(body.job_id)
        if job is None:
            return f"job {body.job_id} has no box (expired, cancelled or closed)"
        kind, cell = job
        if (body.kind, body.cell) != (kind, cell):
            return f"job {body.job_id} is {kind} on {cell}, not {body.kind} on {body.cell}"
        return None

    def _job(self, job_id: int) -> _Job:
        if job_id in self._jobs:
            self._jobs.move_to_end(job_id)
            return self._jobs[job_id]
        try:
            info = self.tc.job(job_id)
            job: _Job = (KINDS[ChainKind(info.kind)].value, h3.int_to_str(info.cell))
        except NotFoundError:
            job = None
        self._jobs[job_id] = job
        while len(self._jobs) > self._memory:
            self._jobs.popitem(last=False)
        return job
