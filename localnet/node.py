"""The localnet node: accepts signed groups, turns them into blocks, answers state queries.

Dev mode (default): every accepted group becomes one block before the POST returns, like algod's
DevMode. Batching mode (`block_interval_s > 0`): groups arriving within an interval share one
block; a group go-algorand refuses is taken out and the others still commit.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import json
import logging
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, InvalidStateError
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
from algosdk import encoding, transaction

from mob.core.sqlite_check import database_problem
from mob.localnet import convert
from mob.localnet.accounts import GENESIS_ACCOUNTS, GenesisAccount, genesis_accounts
from mob.localnet.errors import BadRequestError, NodeStateError, NotFoundError, RejectedError
from mob.localnet.evaluator import (
    BINARY_GENESIS_ID,
    CONSENSUS_VERSION,
    GENESIS_HASH,
    GENESIS_ID,
    STATUS_NOT_PARTICIPATING,
    EvalResult,
    Evaluator,
    canonical,
    pack,
    unpack,
)
from mob.localnet.httpapi import MAX_REQUEST_BYTES
from mob.localnet.phases import PhaseClock
from mob.localnet.state import LedgerIndex, addresses_in, configured_assets

log = logging.getLogger(__name__)

MAX_GROUP_SIZE = 16
CONFIG_FILE = "node.json"
# Notes of the 0-µAlgo dispenser payments that make the evaluator report app accounts.
PROBE_NOTE = "mob-localnet:probe:"
# AlgoKit LocalNet's well-known API token for algod, KMD and the indexer. New data directories use
# it so AlgoKit tooling works unchanged; every service listens on loopback only.
ALGOKIT_TOKEN = "a" * 64
# Top-level transaction fields naming accounts a transaction changes that the evaluator does not
# report by itself (freeze target, clawback source, close-to targets): probed in the same block.
_UNREPORTED_FIELDS = ("fadd", "asnd", "close", "aclose")
# algod's texts where clients match on them.
REMEMBER_PREFIX = "TransactionPool.Remember: "
SUBMIT_TIMEOUT_S = 120.0  # a batched group not in a block by then: the node has stalled
TXN_NOT_FOUND = (
    "could not find the transaction in the transaction pool or in the last 1000 confirmed rounds"
)
LEDGER_LOOKUP_FAILED = "failed to retrieve information from the ledger"


@dataclass
class NodeConfig:
    """What a data directory remembers about its localnet (created on first start)."""

    seed: str
    token: str
    genesis_timestamp: int
    accounts: int = GENESIS_ACCOUNTS

    @classmethod
    def load_or_create(cls, data_dir: Path, seed: str | None = None) -> NodeConfig:
        path = data_dir / CONFIG_FILE
        if path.exists():
            raw = json.loads(path.read_text())
            return cls(**raw)
        cfg = cls(
            seed=seed if seed is not None else "mob-localnet",
            token=os.environ.get("MOB_LOCALNET_TOKEN") or ALGOKIT_TOKEN,
            genesis_timestamp=int(time.time()),
        )
        data_dir.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(cfg.__dict__, indent=2))
        tmp.chmod(0o600)
        tmp.replace(path)
        return cfg


@dataclass
class _Pending:
    stxns: list[bytes]
    txid: str
    #: its round once in a block, or its refusal; every sender of the group waits on it
    done: Future[int] = field(default_factory=Future)
    error: RejectedError | None = None
    round: int = 0
    queued: float = 0.0  # perf_counter when it joined the queue

    def finish(self) -> None:
        if self.done.done():
            return
        if self.error is not None:
            self.done.set_exception(self.error)
        else:
            self.done.set_result(self.round)


class LocalnetNode:
    """One embedded Algorand node over one data directory."""

    def __init__(
        self,
        data_dir: Path,
        *,
        seed: str | None = None,
        block_interval_s: float = 0.0,
        max_timestamp_lag_s: float = 5.0,
    ) -> None:
        self.data_dir = Path(data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.config = NodeConfig.load_or_create(self.data_dir, seed)
        self.evaluator = Evaluator(self.data_dir)
        # a damaged ledger would start "running" and fail on the first call with a bare Go
        # stack line from the evaluator: refuse it here, naming the file
        for db in (
            self.evaluator.tracker_db,
            self.evaluator.block_db,
            self.data_dir / "index.sqlite",
        ):
            why = database_problem(db)
            if why is not None:
                raise NodeStateError(
                    f"ledger file {db} {why}; restore a backup or start afresh with "
                    f"`mob localnet reset`"
                )
        self.index = LedgerIndex(self.data_dir / "index.sqlite")
        self.block_interval_s = block_interval_s
        self.max_timestamp_lag_s = max_timestamp_lag_s
        self._lock = threading.RLock()
        self._waiters_lock = threading.Lock()
        self._block_waiters: list[tuple[int, Future[int]]] = []  # `block_after`
        self._queue: list[_Pending] = []
        self._waiting: dict[str, _Pending] = {}  # first txid -> its group, until it is done
        self._queue_cv = threading.Condition()
        self._stop = threading.Event()
        self._batcher: threading.Thread | None = None
        self._last_block_time = time.time()
        self._committed_at: float | None = None  # wall time of this process's last block
        self._dirty: set[bytes] = set()
        self._probe_counter = 0
        self.phases = PhaseClock()  # where the time goes: /metrics, `mob bench localnet`
        self._depth = 0  # nesting of `_evaluate` (probe blocks), under `_lock`
        self._open()

    # -- start-up ------------------------------------------------------------------------------
    @property
    def genesis(self) -> list[GenesisAccount]:
        return genesis_accounts(self.config.seed, self.config.accounts)

    @property
    def dispenser(self) -> GenesisAccount:
        return self.genesis[0]

    def _open(self) -> None:
        if not self.evaluator.exists():
            log.info("creating a new ledger in %s", self.data_dir)
            self.evaluator.init(
                self.config.genesis_timestamp,
                [(a.public_key, a.balance) for a in self.genesis],
            )
            with self.index.transaction() as db:
                for acct in self.genesis:
                    db.execute(
                        "INSERT OR REPLACE INTO accounts (address, data) VALUES (?, ?)",
                        [
                            acct.public_key,
                            pack({"algo": acct.balance, "onl": STATUS_NOT_PARTICIPATING}),
                        ],
                    )
                self.index.set_meta("round", "1", db)
        self.evaluator.install_binary()
        if self.evaluator.genesis_id() == BINARY_GENESIS_ID:
            raise NodeStateError(
                f"the ledger in {self.data_dir} was created with genesis id "
                f"{BINARY_GENESIS_ID!r} by an older mob; its blocks cannot be served as "
                f"{GENESIS_ID!r}: run `mob localnet reset`"
            )
        self._recover()

    def _recover(self) -> None:
        """Bring our index level with the Go ledger after a crash between block and index."""
        ledger_round = self.evaluator.latest_round()
        index_round = self.index.round
        if index_round > ledger_round:
            raise NodeStateError(
                f"index at round {index_round} is ahead of the ledger at {ledger_round}: "
                "the data directory was modified by hand; run `mob localnet reset`"
            )
        if index_round == ledger_round:
            return
        log.warning("index at round %d, ledger at %d: recovering", index_round, ledger_round)
        touched: set[bytes] = set()
        for rnd in range(index_round + 1, ledger_round + 1):
            raw = self.evaluator.block_raw(rnd)
            block = unpack(raw) if raw else {}
            for stib in block.get("txns") or []:
                touched.update(addresses_in(stib))
                touched.update(self._asset_creators(stib))
                app = int(stib.get("txn", {}).get("apid", 0) or 0)
                creator = self.index.app_creator(app) if app else None
                if creator:
                    touched.add(creator)
            self.index.index_block_txns(block, rnd)
        # The evaluator reports every account a block names: a block of 0-µAlgo payments from the
        # dispenser to each touched address makes it report their current data.
        touched.discard(bytes(32))
        self._dirty.update(touched)
        self._evaluate([])

    def _probe_txns(self, addresses: list[bytes]) -> list[bytes]:
        sp = self._suggested_params()
        out = []
        for raw in addresses:
            self._probe_counter += 1
            txn = transaction.PaymentTxn(
                self.dispenser.address,
                sp,
                str(encoding.encode_address(raw)),
                0,
                note=f"{PROBE_NOTE}{sp.first}:{self._probe_counter}:".encode() + os.urandom(4),
            )
            signed = txn.sign(self.dispenser.private_key)  # type: ignore[no-untyped-call]
            out.append(base64.b64decode(encoding.msgpack_encode(signed)))
        return out

    # -- blocks --------------------------------------------------------------------------------
    @property
    def offset_s(self) -> int:
        return int(self.index.get_meta("offset", "0") or 0)

    def set_offset(self, seconds: int) -> None:
        """Dev-mode timestamp offset, as algod's `/v2/devmode/blocks/offset/{offset}`.

        Unlike algod, the node stamps one empty block at once, so the very next transaction
        already sees the new `Global.latest_timestamp`.
        """
        with self._lock:
            self.index.set_meta("offset", str(int(seconds)))
            self._evaluate([])

    def _now(self) -> int:
        return int(time.time()) + self.offset_s

    def latest_round(self) -> int:
        return self.index.round

    def latest_timestamp(self) -> int:
        hdr = self.evaluator.header(self.latest_round()) or {}
        return int(hdr.get("ts", 0))

    def _evaluate(self, stxns: list[bytes], proposed: int | None = None) -> tuple[int, EvalResult]:
        """Evaluate and commit one block of `stxns`, stamped `proposed` (a batch's start) or
        now, and never before the previous block."""
        with self._lock:
            # one `block` measure per outermost call: the probe blocks it makes count in it
            self._depth += 1
            t0 = time.perf_counter()
            try:
                rnd, result = self._evaluate_locked(stxns, proposed)
            finally:
                self._depth -= 1
                if not self._depth:
                    self.phases.add("block", time.perf_counter() - t0)
        self._wake_block_waiters()
        log.debug("round %d: %d txns in %.0f ms", rnd, len(stxns), result.elapsed_s * 1000)
        return rnd, result

    def _stamp_if_quiet(self) -> None:
        """Programs read the previous block's timestamp; after a quiet spell (no block for
        `max_timestamp_lag_s`) stamp a fresh empty block first so time-based rules see (almost)
        the present. A node busy committing is not quiet, however old its last stamp."""
        lag = self.max_timestamp_lag_s
        if not lag or self._now() - self.latest_timestamp() <= lag:
            return
        if self._committed_at is not None and time.time() - self._committed_at <= lag:
            return
        self._evaluate([])

    def _evaluate_locked(
        self, stxns: list[bytes], proposed: int | None = None
    ) -> tuple[int, EvalResult]:
        if stxns and proposed is None:
            self._stamp_if_quiet()  # a batch did so once, before its first run
        prev_ts = self.latest_timestamp()
        # The block's time is when it was proposed - as an Algorand proposer stamps the block
        # it assembles - not when its evaluation ended: a batch whose refusals took 20 s of
        # reruns would otherwise stamp the 20 s on, and the groups queued meanwhile, sent
        # before their deadlines, would all be refused in the next block (issue 19: 105 bids
        # in one batch, 30 s of reruns).
        stamp = self._now() if proposed is None else proposed
        probes = self._probe_targets(stxns)
        t0 = time.perf_counter()
        try:
            with self.phases.timed("evaluate"):
                result = self.evaluator.eval(stxns + self._probe_txns(sorted(probes)))
        except RejectedError:
            self.phases.add("rejected", time.perf_counter() - t0)
            raise
        self.phases.add_txns(len(stxns))
        rnd = int(result.block.get("rnd", 0))
        ts = max(prev_ts, stamp)
        self.evaluator.set_block_timestamp(rnd, ts)
        result.block["ts"] = ts
        with self.phases.timed("index"):
            self.index.apply_block(result, rnd)
        self._dirty.clear()
        self._last_block_time = self._committed_at = time.time()
        created = _inner_created_apps(result.block)
        if stxns:
            # Every account a transaction can change must read current: any party of the
            # block's (inner) transactions the evaluator did not report gets a probe block.
            for stib in result.block.get("txns") or []:
                created.update(addresses_in(stib))
                created.update(self._asset_creators(stib))
            created -= set(result.accounts)
            created.discard(bytes(32))
        if created:
            # Apps created by inner transactions may have been funded in the same group, but
            # nothing named their accounts: report them with a probe block right away.
            self._dirty.update(created)
            self._evaluate([])
        return rnd, result

    def _asset_creators(self, stib: dict[str, Any]) -> set[bytes]:
        """Creators of the assets a (possibly inner) asset config changes: the evaluator binary
        reports no asset creators (evaluator._CREATOR_SCAN), and a manager need not be one."""
        found = (self.index.asset_creator(a) for a in configured_assets(stib))
        return {c for c in found if c}

    def _probe_targets(self, stxns: list[bytes]) -> set[bytes]:
        """Accounts a block may change without naming them, which the evaluator would not
        report: the called apps' and foreign apps' accounts (inner transactions spend from and
        pay to them), freeze targets, clawback sources, close-to targets, the creators of
        reconfigured or destroyed assets, plus accounts marked dirty by the previous block."""
        targets = set(self._dirty)
        for raw in stxns:
            stxn = unpack(raw)
            txn = stxn.get("txn", {})
            for key in _UNREPORTED_FIELDS:
                if txn.get(key):
                    targets.add(convert.as_bytes(txn[key]))
            sender = convert.as_bytes(txn["snd"]) if txn.get("snd") else None
            targets.update(c for c in self._asset_creators(stxn) if c != sender)
            if txn.get("type") != "appl":
                continue
            for app in [txn.get("apid", 0), *(txn.get("apfa") or [])]:
                if app:
                    targets.add(_app_address(int(app)))
        return targets

    # -- submission ----------------------------------------------------------------------------
    def submit(self, body: bytes) -> str:
        """Validate one signed group (concatenated msgpack) and commit it; returns the first txid
        once it is in a block (blocking; `submit_deferred` is the batching mode's own)."""
        if self.block_interval_s > 0:
            try:
                return self.submit_deferred(body).result(timeout=SUBMIT_TIMEOUT_S)
            except TimeoutError:
                raise stalled() from None
        with self.phases.timed("submit"):
            with self.phases.timed("decode"):
                stxns, first_txid = self._decode_group(body)
            try:
                self._evaluate(stxns)
            except RejectedError as exc:
                raise _remembered(exc) from None
            return first_txid

    def submit_deferred(self, body: bytes) -> Future[str]:
        """Batching mode: validate one signed group now (BadRequestError, RejectedError raise
        here) and queue it; the future gives its first txid once its block is committed, or
        its refusal. Waiting costs the caller no thread (the HTTP server awaits it)."""
        if self.block_interval_s <= 0:
            raise NodeStateError("submit_deferred needs batching mode (block_interval_s > 0)")
        t0 = time.perf_counter()
        try:
            with self.phases.timed("decode"):
                stxns, first_txid = self._decode_group(body)
        except BaseException:
            self.phases.add("submit", time.perf_counter() - t0)
            raise
        out: Future[str] = Future()

        def answer(done: Future[int]) -> None:
            self.phases.add("submit", time.perf_counter() - t0)
            if out.cancelled():  # the sender gave up waiting
                return
            exc = done.exception()
            if exc is None:
                out.set_result(first_txid)
            else:
                out.set_exception(_remembered(exc) if isinstance(exc, RejectedError) else exc)

        self._enqueue(stxns, first_txid).done.add_done_callback(answer)
        return out

    def block_after(self, rnd: int) -> Future[int]:
        """A future that completes with the latest round once it is past `rnd` (the long poll
        of `/v2/status/wait-for-block-after`, without a thread)."""
        fut: Future[int] = Future()
        with self._waiters_lock:
            latest = self.latest_round()
            if latest > rnd:
                fut.set_result(latest)
            else:
                self._block_waiters.append((rnd, fut))
        return fut

    def _wake_block_waiters(self) -> None:
        with self._waiters_lock:
            latest = self.latest_round()
            ready = [f for r, f in self._block_waiters if latest > r]
            # the rest keep waiting, less those whose long poll timed out
            self._block_waiters = [
                (r, f) for r, f in self._block_waiters if latest <= r and not f.done()
            ]
        for f in ready:
            with contextlib.suppress(InvalidStateError):  # cancelled by its timeout meanwhile
                f.set_result(latest)

    def _decode_group(self, body: bytes) -> tuple[list[bytes], str]:
        if not body:
            raise BadRequestError(
                "empty request body: expected msgpack-encoded signed transactions"
            )
        if len(body) > MAX_REQUEST_BYTES:
            raise BadRequestError(f"request body of {len(body)} bytes exceeds {MAX_REQUEST_BYTES}")
        unpacker = msgpack.Unpacker(
            raw=False, strict_map_key=False, unicode_errors="surrogateescape"
        )
        unpacker.feed(body)
        objects: list[dict[str, Any]] = []
        try:
            for obj in unpacker:
                objects.append(obj)
        except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError) as exc:
            raise BadRequestError(f"malformed msgpack: {exc}") from None
        if unpacker.tell() != len(body):
            raise BadRequestError("malformed msgpack: trailing bytes after the last transaction")
        if not objects:
            raise BadRequestError("no transactions in request body")
        if len(objects) > MAX_GROUP_SIZE:
            raise BadRequestError(f"transaction group size {len(objects)} exceeds {MAX_GROUP_SIZE}")
        groups = set()
        for i, obj in enumerate(objects):
            if not isinstance(obj, dict) or not isinstance(obj.get("txn"), dict):
                raise BadRequestError(f"transaction {i}: not a signed transaction (no 'txn' map)")
            txn = obj["txn"]
            if convert.as_bytes(txn.get("gh")) != GENESIS_HASH:
                raise BadRequestError(
                    f"transaction {i}: genesis hash mismatch (this localnet's is "
                    f"{base64.b64encode(GENESIS_HASH).decode()})"
                )
            if txn.get("gen") not in (None, GENESIS_ID):
                raise BadRequestError(
                    f"transaction {i}: genesis id {txn.get('gen')!r} is not {GENESIS_ID!r}"
                )
            groups.add(convert.as_bytes(txn.get("grp")))
        if len(groups) > 1 or (len(objects) > 1 and groups == {b""}):
            raise BadRequestError("transactions in one request must form one group (same group id)")
        canon = [canonical(o) for o in objects]
        stxns = [pack(c) for c in canon]
        first = convert.txid(canon[0].get("txn", {}), is_canonical=True)
        if self.index.txn_location(first) is not None:
            raise RejectedError(
                f"TransactionPool.Remember: transaction already in ledger: {first}", first
            )
        return stxns, first

    def _enqueue(self, stxns: list[bytes], first_txid: str) -> _Pending:
        with self._queue_cv:
            # The same group sent again while it waits for its block (a client that timed out
            # and resends, as algosdk users do) joins the first copy instead of a second one in
            # the same block: that copy would be refused, at the cost of a whole evaluator run.
            pending = self._waiting.get(first_txid)
            if pending is None or pending.stxns != stxns:
                pending = _Pending(stxns=stxns, txid=first_txid, queued=time.perf_counter())
                self._waiting[first_txid] = pending
                self._queue.append(pending)
                self._queue_cv.notify()
        self._ensure_batcher()
        return pending

    def _ensure_batcher(self) -> None:
        if self._batcher is None or not self._batcher.is_alive():
            self._batcher = threading.Thread(target=self._batch_loop, name="batcher", daemon=True)
            self._batcher.start()

    def _batch_loop(self) -> None:
        last_start = 0.0
        while not self._stop.is_set():
            with self._queue_cv:
                while not self._queue and not self._stop.is_set():
                    self._queue_cv.wait(0.5)
            # One block per interval at most: groups that arrived while the previous block was
            # being evaluated go straight in; otherwise wait out the rest of the interval.
            time.sleep(max(0.0, self.block_interval_s - (time.monotonic() - last_start)))
            last_start = time.monotonic()
            with self._queue_cv:
                batch, self._queue = self._queue, []
            if batch:
                started = time.perf_counter()
                for p in batch:
                    self.phases.add("queue", started - p.queued)
                try:
                    self._commit_batch(batch)
                except Exception as exc:  # the loop must outlive a failed batch
                    log.exception("batch of %d groups failed", len(batch))
                    _fail_all(batch, exc)
                finally:
                    with self._queue_cv:
                        for p in batch:
                            if self._waiting.get(p.txid) is p:
                                del self._waiting[p.txid]
                    took = time.perf_counter() - started
                    if took > 1.0:  # what a loaded node's groups wait for (issue 19)
                        log.info(
                            "batch of %d groups: committed in %.2f s, %d refused; its "
                            "oldest group waited %.2f s for it",
                            len(batch),
                            took,
                            sum(p.error is not None for p in batch),
                            started - min(p.queued for p in batch),
                        )

    def _commit_batch(self, batch: list[_Pending]) -> None:
        remaining = list(batch)
        refused: list[_Pending] = []
        with self._lock:
            self._stamp_if_quiet()
            proposed = self._now()  # every run of this batch proposes the same block
        try:
            while remaining:
                stxns = [s for p in remaining for s in p.stxns]
                try:
                    rnd, _ = self._evaluate(stxns, proposed)
                except RejectedError as exc:
                    culprit = self._culprit(remaining, exc)
                    if culprit is None:
                        # Cannot tell which group failed: fall back to one block per group.
                        for p in remaining:
                            self._commit_single(p)
                        return
                    log.info("batch of %d groups: %s refused: %s", len(remaining), culprit.txid,
                             exc.message[-200:])  # fmt: skip
                    culprit.error = exc
                    refused.append(culprit)
                    remaining.remove(culprit)
                    continue
                except Exception as exc:  # evaluator crash: fail every waiter, keep serving
                    _fail_all(remaining, exc)
                    return
                for p in remaining:
                    p.round = rnd
                    p.finish()
                return
        finally:
            # A refused group is answered only once the rest of its batch is in a block: a
            # group is often refused because another one of the batch got there first (an
            # award, a lower bid), and its sender's next read must show that winner, not the
            # state the refusal contradicts (a client then took its award's refusal for a
            # real error: issue 19).
            for p in refused:
                p.finish()

    def _commit_single(self, p: _Pending) -> None:
        try:
            p.round, _ = self._evaluate(p.stxns)
        except RejectedError as exc:
            p.error = exc
        p.finish()

    @staticmethod
    def _culprit(batch: list[_Pending], exc: RejectedError) -> _Pending | None:
        if not exc.txid:
            return None
        for p in batch:
            for raw in p.stxns:
                if convert.txid(unpack(raw)["txn"]) == exc.txid:
                    return p
        return None

    def close(self) -> None:
        self._stop.set()
        with self._queue_cv:
            self._queue_cv.notify_all()
        if self._batcher is not None:
            self._batcher.join(timeout=5)

    # -- dispenser -----------------------------------------------------------------------------
    def _suggested_params(self) -> transaction.SuggestedParams:
        rnd = self.latest_round()
        return transaction.SuggestedParams(
            fee=convert.MIN_TXN_FEE,
            first=rnd,
            last=rnd + 1000,
            gh=base64.b64encode(GENESIS_HASH).decode(),
            gen=GENESIS_ID,
            flat_fee=True,
            min_fee=convert.MIN_TXN_FEE,
        )

    def fund(self, address: str, amount: int) -> str:
        """Pay `amount` µAlgo from the dispenser to `address`; returns the txid."""
        if not encoding.is_valid_address(address):
            raise BadRequestError(f"address: {address!r} is not a valid Algorand address")
        if amount <= 0:
            raise BadRequestError(f"amount: must be a positive number of µAlgo, got {amount}")
        txn = transaction.PaymentTxn(
            self.dispenser.address, self._suggested_params(), address, amount
        )
        signed = txn.sign(self.dispenser.private_key)  # type: ignore[no-untyped-call]
        return self.submit(base64.b64decode(encoding.msgpack_encode(signed)))

    # -- queries -------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        rnd = self.latest_round()
        return {
            "catchup-time": 0,
            "last-round": rnd,
            "last-version": CONSENSUS_VERSION,
            "next-version": CONSENSUS_VERSION,
            "next-version-round": rnd + 1,
            "next-version-supported": True,
            "stopped-at-unsupported-round": False,
            "time-since-last-round": int((time.time() - self._last_block_time) * 1e9),
            "last-catchpoint": "",
        }

    def params(self) -> dict[str, Any]:
        return {
            "consensus-version": CONSENSUS_VERSION,
            "fee": 0,
            "genesis-hash": base64.b64encode(GENESIS_HASH).decode(),
            "genesis-id": GENESIS_ID,
            "last-round": self.latest_round(),
            "min-fee": convert.MIN_TXN_FEE,
        }

    def account(self, address: str, exclude: str = "") -> dict[str, Any]:
        raw = _decode_address(address)
        return convert.account(raw, self.index.account_data(raw), self.latest_round(), exclude)

    def account_asset(self, address: str, asset_id: int) -> dict[str, Any]:
        raw = _decode_address(address)
        data = self.index.account_data(raw)
        out: dict[str, Any] = {"round": self.latest_round()}
        holding = (data.get("asset") or {}).get(asset_id)
        params = (data.get("apar") or {}).get(asset_id)
        if holding is None and params is None:
            raise NotFoundError("account asset info not found")
        if holding is not None:
            out["asset-holding"] = convert.asset_holding(asset_id, holding)
        if params is not None:
            out["created-asset"] = convert.asset_params(params, raw)
        return out

    def account_application(self, address: str, app_id: int) -> dict[str, Any]:
        raw = _decode_address(address)
        data = self.index.account_data(raw)
        out: dict[str, Any] = {"round": self.latest_round()}
        local = (data.get("appl") or {}).get(app_id)
        params = (data.get("appp") or {}).get(app_id)
        if local is None and params is None:
            raise NotFoundError("account application info not found")
        if local is not None:
            out["app-local-state"] = convert.app_local_state(app_id, local)
        if params is not None:
            out["created-app"] = convert.app_params(params, raw)
        return out

    def application(self, app_id: int) -> dict[str, Any]:
        creator = self.index.app_creator(app_id)
        params = (
            (self.index.account_data(creator).get("appp") or {}).get(app_id) if creator else None
        )
        if creator is None or params is None:
            raise NotFoundError("application does not exist")
        return {"id": app_id, "params": convert.app_params(params, creator)}

    def asset(self, asset_id: int) -> dict[str, Any]:
        creator = self.index.asset_creator(asset_id)
        params = (
            (self.index.account_data(creator).get("apar") or {}).get(asset_id) if creator else None
        )
        if creator is None or params is None:
            raise NotFoundError("asset does not exist")
        return {"index": asset_id, "params": convert.asset_params(params, creator)}

    def boxes(self, app_id: int, limit: int | None = None) -> dict[str, Any]:
        self.application(app_id)
        return {"boxes": [{"name": convert.b64(n)} for n in self.index.box_names(app_id, limit)]}

    def box(self, app_id: int, name: bytes) -> dict[str, Any]:
        value = self.index.box(app_id, name)
        if value is None:
            raise NotFoundError("box not found")
        return {
            "name": convert.b64(name),
            "value": convert.b64(value),
            "round": self.latest_round(),
        }

    def pending(self, tx: str) -> dict[str, Any]:
        loc = self.index.txn_location(tx)
        if loc is None:
            raise NotFoundError(TXN_NOT_FOUND)
        rnd, idx = loc
        block = self.block(rnd)
        stib = dict(block["txns"][idx])
        stib["txn"] = convert.restore_genesis(stib["txn"], bool(stib.get("hgi")))
        return convert.apply_data_to_pending(stib, rnd, [])

    def pending_msgpack(self, tx: str) -> bytes:
        """The pending response as algod's msgpack: `txn` is the raw signed transaction map."""

        loc = self.index.txn_location(tx)
        if loc is None:
            raise NotFoundError(TXN_NOT_FOUND)
        rnd, idx = loc
        stib = dict(self.block(rnd)["txns"][idx])
        stib["txn"] = convert.restore_genesis(stib["txn"], bool(stib.get("hgi")))
        shaped = convert.b64_to_bytes(convert.apply_data_to_pending(stib, rnd, []))

        def raw_txns(resp: dict[str, Any], ad: dict[str, Any]) -> None:
            resp["txn"] = {k: ad[k] for k in ("sig", "msig", "lsig", "sgnr", "txn") if k in ad}
            for r, inner in zip(
                resp.get("inner-txns", []), (ad.get("dt") or {}).get("itx") or [], strict=False
            ):
                raw_txns(r, inner)

        raw_txns(shaped, stib)
        return msgpack.packb(canonical(shaped) | {"pool-error": ""}, use_bin_type=True)

    def block(self, rnd: int) -> dict[str, Any]:
        raw = self.evaluator.block_raw(rnd)
        if raw is None:
            raise NotFoundError(LEDGER_LOOKUP_FAILED)
        return dict(unpack(raw))

    def block_msgpack(self, rnd: int) -> bytes:
        """algod's `GET /v2/blocks/{round}?format=msgpack`: {"block": Block, "cert": {}}."""
        raw = self.evaluator.block_raw(rnd)
        if raw is None:
            raise NotFoundError(LEDGER_LOOKUP_FAILED)
        # Splice the stored bytes in unchanged so hashes computed by clients stay valid.
        return b"\x82" + msgpack.packb("block") + raw + msgpack.packb("cert") + b"\x80"

    def block_hash(self, rnd: int) -> dict[str, Any]:
        """algod's `GET /v2/blocks/{round}/hash`: SHA-512/256 of "BH" | the header's msgpack."""
        hdr = self.evaluator.header_raw(rnd)
        if hdr is None:
            raise NotFoundError(LEDGER_LOOKUP_FAILED)
        digest = hashlib.new("sha512_256", b"BH" + hdr).digest()
        return {"blockHash": base64.b32encode(digest).decode().rstrip("=")}

    def genesis_json(self) -> dict[str, Any]:
        """The genesis file as algod's `GET /genesis` prints it (fields of bookkeeping.Genesis)."""
        from mob.localnet.evaluator import FEE_SINK, NETWORK, REWARDS_POOL

        alloc = [
            {
                "addr": a.address,
                "comment": f"mob-localnet genesis account {a.index}",
                "state": {"algo": a.balance, "onl": STATUS_NOT_PARTICIPATING},
            }
            for a in self.genesis
        ]
        return {
            "alloc": alloc,
            "devmode": True,
            "fees": str(encoding.encode_address(FEE_SINK)),
            "id": "v1",
            "network": NETWORK,
            "proto": CONSENSUS_VERSION,
            "rwd": str(encoding.encode_address(REWARDS_POOL)),
            "timestamp": self.config.genesis_timestamp,
        }

    def supply(self) -> dict[str, Any]:
        """algod's `GET /v2/ledger/supply` from the tracker's totals (no account is Online)."""
        online, offline, notpart = self.evaluator.totals()
        return {
            "current_round": self.latest_round(),
            "online-money": online,
            "total-money": online + offline + notpart,
        }

    def compile(self, source: bytes) -> dict[str, Any]:
        program, sourcemap = self.evaluator.compile(source)
        from algosdk import logic

        return {
            "hash": logic.address(program),
            "result": base64.b64encode(program).decode(),
            "sourcemap": sourcemap,
        }


def _app_address(app: int) -> bytes:
    from algosdk import logic

    return bytes(encoding.decode_address(logic.get_application_address(app)))


def _inner_created_apps(block: dict[str, Any]) -> set[bytes]:
    found: set[bytes] = set()

    def walk(ad: dict[str, Any], top: bool) -> None:
        if not top and ad.get("apid"):
            found.add(_app_address(int(ad["apid"])))
        for inner in (ad.get("dt") or {}).get("itx") or []:
            walk(inner, False)

    for stib in block.get("txns") or []:
        walk(stib, True)
    return found


def _fail_all(pendings: list[_Pending], exc: Exception) -> None:
    """Answer every group not answered yet with the evaluator's failure."""
    for p in pendings:
        if not p.done.done():
            p.error = RejectedError(f"evaluator failure: {exc}")
            p.finish()


def stalled() -> NodeStateError:
    """What a submission waiting longer than SUBMIT_TIMEOUT_S for its block answers."""
    return NodeStateError(
        f"block production stalled: group not evaluated within {SUBMIT_TIMEOUT_S:.0f} s"
    )


def _remembered(exc: RejectedError) -> RejectedError:
    """algod answers a refused group with the pool's error wrapped by Remember."""
    if exc.message.startswith(REMEMBER_PREFIX):
        return exc
    return RejectedError(REMEMBER_PREFIX + exc.message, exc.txid)


def _decode_address(address: str) -> bytes:
    if not encoding.is_valid_address(address):
        raise BadRequestError(f"failed to parse the address: {address!r}")
    return bytes(encoding.decode_address(address))


Clock = Callable[[], float]
