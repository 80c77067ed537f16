"""Every name the robot daemon writes into its `TxnJournal`, in one place.

The journal is what survives a kill -9: signed groups under idempotency keys (`IntentKeys`,
sent through `Market.send` with a `Purpose`) and facts (`Facts`: the drive result, the minted
or bought asset, the job records, the position...). Each has one constructor or one typed
accessor here, and the call sites use only those, so a key cannot be misspelt and a fact cannot
be read back as the wrong type. The key strings are the ones the daemon always used, so an older
state directory resumes unchanged.
"""

from __future__ import annotations

import json
from enum import StrEnum
from typing import Any, Literal

from mob.engine.task import TaskSpec
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.robot.executor import DriveResult
from mob.robot_client.robot.record import JobRecord, RelayHireState, SubJobState

#: award / claim / liquidate keys carry a bucket of the clock this many seconds wide: the
#: contract refuses them until the chain's clock (the previous block's timestamp) passes the
#: deadline, and a refused group can never commit, so a later bucket may sign again; a second
#: success is impossible by contract (status checks), so nothing is duplicated.
RETRY_BUCKET_S = 3


class Purpose(StrEnum):
    """What a journalled group does (`TxnJournal.intents(purpose=...)` filters on it)."""

    BID = "bid"
    AWARD = "award"
    LIQUIDATE = "liquidate"
    CLAIM = "claim"
    BUY = "buy"
    DELIVER = "deliver"
    WITHDRAW = "withdraw"
    CLOSE_OUT = "close_out"  # out of a bought map's asset after delivering it


class IntentKeys:
    """Idempotency keys of the groups the robot sends: one key, one signed group, ever."""

    @staticmethod
    def bid(job_id: int, price: int, bid_count: int) -> str:
        """Keyed by the auction state it answers: a bid refused because a rival got in first
        is retried under a new key once the state moved on."""
        return f"bid:{job_id}:{price}:{bid_count}"

    @staticmethod
    def once(
        purpose: Literal[Purpose.BUY, Purpose.DELIVER, Purpose.WITHDRAW, Purpose.CLOSE_OUT],
        job_id: int,
    ) -> str:
        """The job's one purchase, one delivery, the refund collected when it ends, and the
        close-out of a bought map's asset after it was delivered."""
        return f"{purpose.value}:{job_id}"

    @staticmethod
    def retried(
        purpose: Literal[Purpose.AWARD, Purpose.CLAIM, Purpose.LIQUIDATE], job_id: int, now: float
    ) -> str:
        """A call the contract refuses until a deadline passed: one key per `RETRY_BUCKET_S`."""
        return f"{purpose.value}:{job_id}:{int(now) // RETRY_BUCKET_S}"

    @staticmethod
    def withdraw_idle(now: float) -> str:
        """A now-and-then withdrawal of what arrived outside our jobs (resale commissions)."""
        return f"{Purpose.WITHDRAW.value}:idle:{int(now)}"


class Facts:
    """The daemon's facts in its journal, typed: read with a default, written as JSON."""

    POS = "pos"
    TRACKED = "tracked"
    SCANNED = "scanned"
    DISTANCE_M = "distance_m"
    BIDS_PLACED = "bids_placed"
    JOBS = "jobs"  # every record in one fact: journals written before per-record facts
    JOB = "job:"  # one record per fact, written only when it changed
    FOLLOW_ROUND = "follow_round"
    RELAYS = "relays"  # the jobs with a relay decision

    def __init__(self, journal: TxnJournal) -> None:
        self.journal = journal
        # what this process last wrote per key: an unchanged fact is not written again (a
        # robot saves its records every tick; at a hundred agents per process, unchanged
        # writes were the fleet's busiest code)
        self._written: dict[str, str] = {}

    def _get(self, key: str, default: Any = None) -> Any:
        return self.journal.fact(key, default)

    def _set(self, key: str, value: Any) -> None:
        text = json.dumps(value, sort_keys=True)
        if self._written.get(key) == text:
            return
        self.journal.set_fact(key, value)
        self._written[key] = text

    # -- the robot ---------------------------------------------------------------------------
    def pos(self) -> tuple[float, float] | None:
        pos = self._get(self.POS)
        return None if pos is None else (float(pos[0]), float(pos[1]))

    def set_pos(self, pos: tuple[float, float]) -> None:
        self._set(self.POS, [pos[0], pos[1]])

    def distance_m(self) -> float:
        return float(self._get(self.DISTANCE_M, 0.0))

    def set_distance_m(self, distance_m: float) -> None:
        self._set(self.DISTANCE_M, distance_m)

    def bids_placed(self) -> int:
        return int(self._get(self.BIDS_PLACED, 0))

    def set_bids_placed(self, n: int) -> None:
        self._set(self.BIDS_PLACED, n)

    # -- following the market -----------------------------------------------------------------
    def tracked(self) -> set[int]:
        return {int(j) for j in self._get(self.TRACKED, [])}

    def scanned(self) -> int:
        return int(self._get(self.SCANNED, 0))

    def set_tracking(self, tracked: set[int], scanned: int) -> None:
        self._set(self.TRACKED, sorted(tracked))
        self._set(self.SCANNED, scanned)

    def follow_round(self) -> int | None:
        r = self._get(self.FOLLOW_ROUND)
        return None if r is None else int(r)

    def set_follow_round(self, r: int) -> None:
        self._set(self.FOLLOW_ROUND, r)

    def jobs(self) -> dict[int, JobRecord]:
        """Every record: the one-fact form of older journals, then the per-record facts."""
        raw: dict[int, Any] = {int(k): v for k, v in self._get(self.JOBS, {}).items()}
        for key, v in self.journal.facts_under(self.JOB).items():
            raw[int(key.removeprefix(self.JOB))] = v
        return {k: JobRecord.model_validate(v) for k, v in sorted(raw.items())}

    def set_job(self, rec: JobRecord) -> None:
        self._set(f"{self.JOB}{rec.job_id}", rec.model_dump(mode="json"))

    # -- per job --------------------------------------------------------------------------------
    def spec(self, job_id: int) -> TaskSpec | None:
        """The client's job spec as read (and checked) once."""
        d = self._get(f"spec:{job_id}")
        return None if d is None else TaskSpec.model_validate(d)

    def set_spec(self, job_id: int, spec: TaskSpec) -> None:
        self._set(f"spec:{job_id}", spec.model_dump(mode="json"))

    def drive(self, job_id: int) -> DriveResult | None:
        """The simulated drive + coverage of the job's cell, done once."""
        d = self._get(f"exec:{job_id}")
        return None if d is None else DriveResult.model_validate(d)

    def set_drive(self, job_id: int, result: DriveResult) -> None:
        self._set(f"exec:{job_id}", result.model_dump(mode="json"))

    def asset(self, job_id: int) -> int:
        """The NFT the job delivers (minted or bought), 0 while there is none."""
        return int(self._get(f"asset:{job_id}", 0) or 0)

    def set_asset(self, job_id: int, asset_id: int) -> None:
        self._set(f"asset:{job_id}", asset_id)

    def minted(self, job_id: int) -> int:
        """The NFT minted for this very job (its publish journal entry), 0 while there is none."""
        return int(self._get(f"minted:{job_id}", 0) or 0)

    def set_minted(self, job_id: int, asset_id: int) -> None:
        self._set(f"minted:{job_id}", asset_id)

    def gave_up(self, job_id: int) -> str:
        """Why the robot stopped trying to deliver the job ('' while it still tries)."""
        return str(self._get(f"gave_up:{job_id}", "") or "")

    def set_gave_up(self, job_id: int, reason: str) -> None:
        self._set(f"gave_up:{job_id}", reason)

    def relay(self, job_id: int) -> RelayHireState | None:
        """Whether the job's goal needed a relay, and the RELAY order hired for it."""
        d = self._get(f"relay:{job_id}")
        return None if d is None else RelayHireState.model_validate(d)

    def set_relay(self, job_id: int, st: RelayHireState) -> None:
        self._set(f"relay:{job_id}", st.model_dump(mode="json"))
        known = set(self._get(self.RELAYS, []))
        if job_id not in known:
            self._set(self.RELAYS, sorted(known | {job_id}))

    def relays(self) -> dict[int, RelayHireState]:
        out = {}
        for j in self._get(self.RELAYS, []):
            st = self.relay(int(j))
            if st is not None:
                out[int(j)] = st
        return out

    # -- sub-jobs (`sub_jobs`) -----------------------------------------------------------------
    def quote(self, client: str, cell: str, kind: str) -> dict[str, Any] | None:
        """The last quote we sent `client` for a `kind` part on `cell` (a `SubJobQuote` body):
        the price we bid when it requests that sub-job from us."""
        d = self._get(f"quote:{client}:{cell}:{kind}")
        return None if d is None else dict(d)

    def set_quote(self, client: str, cell: str, kind: str, body: dict[str, Any]) -> None:
        self._set(f"quote:{client}:{cell}:{kind}", body)

    def sub_job(self, job_id: int, kind: str) -> SubJobState | None:
        """A part of won job `job_id` bought as a sub-job, and how its order goes."""
        d = self._get(f"sub_job:{job_id}:{kind}")
        return None if d is None else SubJobState.model_validate(d)

    def set_sub_job(self, job_id: int, st: SubJobState) -> None:
        self._set(f"sub_job:{job_id}:{st.kind}", st.model_dump(mode="json"))

    # -- fault injection ----------------------------------------------------------------------
    def failpoint_fired(self, once_key: str) -> bool:
        return bool(self._get(f"fault:{once_key}"))

    def set_failpoint_fired(self, once_key: str) -> None:
        self._set(f"fault:{once_key}", True)
