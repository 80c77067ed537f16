"""`mob bench market`: what the market's safety layers cost, each against its bare baseline.

* **mesh**: one-way latency and throughput of messages between two Zenoh sessions through a
  router on loopback - signed envelopes published by `MeshTransport` and checked by its
  `Verifier` (schema, ed25519 signature, clock skew, replay) against the same payload bytes put
  raw on a plain Zenoh session (the baseline); plus the CPU cost of signing and of verifying
  one message alone.
* **journal**: a payment sent through `TxnJournal.submit` (signed bytes recorded in SQLite with
  WAL and `synchronous=FULL` before sending, confirmation recorded after) against the same
  payment sent and awaited directly (the baseline), on a fresh embedded localnet.

Every row reports a ratio to its baseline measured in the same run (this machine is noisy).
"""

from __future__ import annotations

import logging
import random
import statistics
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

from pydantic import BaseModel

log = logging.getLogger(__name__)

Progress = Callable[[str], None]


class BenchRow(BaseModel):
    case: str
    n: int
    p50_ms: float
    p95_ms: float
    per_s: float
    ratio: float  # p50 / the baseline's p50
    baseline: str


class MarketBench(BaseModel):
    seed: int
    messages: int
    payments: int
    rows: list[BenchRow]


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * (len(s) - 1) + 0.5))]


def _row(case: str, lat_s: list[float], wall_s: float, base_p50: float, baseline: str) -> BenchRow:
    p50 = statistics.median(lat_s)
    return BenchRow(
        case=case,
        n=len(lat_s),
        p50_ms=p50 * 1e3,
        p95_ms=_pct(lat_s, 0.95) * 1e3,
        per_s=len(lat_s) / wall_s if wall_s > 0 else 0.0,
        ratio=p50 / base_p50 if base_p50 > 0 else 0.0,
        baseline=baseline,
    )


def bench_mesh(messages: int, seed: int) -> list[BenchRow]:
    """Signed vs raw Zenoh messages between two sessions through a router."""
    from algosdk import account

    from mob.core.net import free_port
    from mob.robot_client.mesh.transport import (
        BidNotice,
        MeshConfig,
        MeshTransport,
        Verifier,
        key_expr,
        run_router,
        sign_message,
    )

    rng = random.Random(seed)
    sk, _ = account.generate_account()  # type: ignore[no-untyped-call]
    router = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    t = threading.Thread(target=run_router, args=([router], stop), daemon=True)
    t.start()
    time.sleep(0.3)
    bodies = [
        BidNotice(market=1001, job_id=i, price_microalgo=rng.randint(1, 10**9), txid="T" * 52)
        for i in range(messages)
    ]
    rows: list[BenchRow] = []
    try:
        with (
            MeshTransport(MeshConfig(connect=[router]), sk) as pub,
            # one sender at ~1000 messages/s: no rate limit on the measuring side
            MeshTransport(MeshConfig(connect=[router], sender_rate_per_s=None)) as sub,
        ):
            # baseline: the same bytes as raw Zenoh puts, received without any check
            raw_key, signed_key = "mob/bench/raw", key_expr(1001, "bid", "bench")
            payloads = [sign_message("bid", b, sk) for b in bodies]
            got: dict[int, float] = {}
            done = threading.Event()

            def on_raw(sample: object) -> None:
                i = int.from_bytes(bytes(sample.attachment.to_bytes()), "big")  # type: ignore[attr-defined]
                got[i] = time.perf_counter()
                if len(got) == messages:
                    done.set()

            raw_sub = sub.session.declare_subscriber(raw_key, on_raw)
            time.sleep(0.3)
            sent: dict[int, float] = {}
            t0 = time.perf_counter()
            for i, data in enumerate(payloads):
                sent[i] = time.perf_counter()
                pub.session.put(raw_key, data, attachment=i.to_bytes(4, "big"))
                time.sleep(0.001)  # latency, not queueing: one message in flight at a time
            done.wait(10)
            raw_wall = time.perf_counter() - t0
            raw_sub.undeclare()
            raw_lat = [got[i] - sent[i] for i in got]
            base = statistics.median(raw_lat)
            rows.append(_row("raw Zenoh put (baseline)", raw_lat, raw_wall, base, "-"))

            got_s: dict[int, float] = {}
            done_s = threading.Event()

            def on_signed(env: object, body: BidNotice) -> None:
                got_s[body.job_id] = time.perf_counter()
                if len(got_s) == messages:
                    done_s.set()

            sub.subscribe(signed_key, "bid", on_signed)
            time.sleep(0.3)
            sent_s: dict[int, float] = {}
            t0 = time.perf_counter()
            for b in bodies:
                sent_s[b.job_id] = time.perf_counter()
                pub.publish(signed_key, "bid", b)  # signs here
                time.sleep(0.001)
            done_s.wait(10)
            signed_wall = time.perf_counter() - t0
            signed_lat = [got_s[i] - sent_s[i] for i in got_s]
            rows.append(
                _row("signed + verified message", signed_lat, signed_wall, base, "raw Zenoh put")
            )
            if sub.dropped:
                log.warning("bench: %d messages dropped: %s", len(sub.dropped), sub.dropped[:3])
    finally:
        stop.set()
        t.join(timeout=5)

    # CPU alone, no network: sign one message / verify one message
    sign_t, verify_t = [], []
    verifier = Verifier()
    for b in bodies:
        t0 = time.perf_counter()
        data = sign_message("bid", b, sk)
        sign_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        verifier.verify(data, "bid")
        verify_t.append(time.perf_counter() - t0)
    rows.append(_row("sign one envelope (CPU)", sign_t, sum(sign_t), base, "raw Zenoh put"))
    rows.append(_row("verify one envelope (CPU)", verify_t, sum(verify_t), base, "raw Zenoh put"))
    return rows


def bench_journal(payments: int, seed: int) -> list[BenchRow]:
    """Journalled vs direct payments on a fresh embedded localnet."""
    from algosdk import account, transaction

    from mob.localnet.testing import embedded
    from mob.robot_client.chain.journal import TxnJournal

    rng = random.Random(seed)
    rows: list[BenchRow] = []
    with embedded() as ln, tempfile.TemporaryDirectory(prefix="mob-bench-journal-") as tmp:
        algod = ln.algod()
        sk, a = ln.new_account(100_000_000)
        _, b = account.generate_account()  # type: ignore[no-untyped-call]
        ln.fund(b, 1_000_000)

        def pay() -> transaction.SignedTransaction:
            sp = algod.suggested_params()
            note = rng.randbytes(8)  # distinct txids
            return transaction.PaymentTxn(a, sp, b, 1_000, note=note).sign(sk)  # type: ignore[no-untyped-call]

        direct = []
        t0 = time.perf_counter()
        for _ in range(payments):
            s = time.perf_counter()
            txid = algod.send_transaction(pay())  # type: ignore[no-untyped-call]
            transaction.wait_for_confirmation(algod, txid, 10)
            direct.append(time.perf_counter() - s)
        direct_wall = time.perf_counter() - t0
        base = statistics.median(direct)
        rows.append(_row("payment, send + wait (baseline)", direct, direct_wall, base, "-"))

        journal = TxnJournal(Path(tmp) / "journal.sqlite")
        journalled = []
        t0 = time.perf_counter()
        for i in range(payments):
            s = time.perf_counter()
            intent = journal.submit(algod, f"pay:{i}", "payment", [pay()])
            journalled.append(time.perf_counter() - s)
            if intent.state != "confirmed":
                log.warning("bench: intent %s %s", intent.key, intent.state)
        journal_wall = time.perf_counter() - t0
        journal.close()
        rows.append(
            _row("journalled payment (WAL, FULL)", journalled, journal_wall, base, "send + wait")
        )
    return rows


def run_market_bench(
    seed: int = 0, messages: int = 300, payments: int = 30, progress: Progress | None = None
) -> MarketBench:
    say = progress or (lambda _m: None)
    say("mesh")
    rows = bench_mesh(messages, seed)
    say("journal")
    rows += bench_journal(payments, seed)
    return MarketBench(seed=seed, messages=messages, payments=payments, rows=rows)
