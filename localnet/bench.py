"""`mob bench localnet`: latency and throughput of the embedded node against its own evaluator.

Baseline: the raw evaluator's time per block (one `eval` process, no HTTP, no index), measured in
the same run on a scratch ledger, so ratios stay meaningful on a noisy machine.
"""

from __future__ import annotations

import base64
import random
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from algosdk import account, encoding, transaction
from algosdk.v2client.algod import AlgodClient

from mob.localnet.accounts import genesis_accounts
from mob.localnet.bench_async import AsyncRun, background, percentile
from mob.localnet.evaluator import GENESIS_ID, Evaluator, binary_bytes
from mob.localnet.testing import LocalnetHandle


@dataclass(frozen=True)
class BenchRow:
    name: str
    n: int
    p50_ms: float
    p95_ms: float
    tx_per_s: float
    ratio_to_raw: float
    goal: str


class RawEvaluator:
    """The bare evaluator binary on a scratch ledger: one payment per block, no HTTP, no index."""

    def __init__(self, tmp: Path, seed: int) -> None:
        self.rng = random.Random(seed)
        self.ev = Evaluator(tmp)
        self.disp = genesis_accounts(f"bench-{seed}", 1)[0]
        self.ev.init(int(time.time()), [(self.disp.public_key, self.disp.balance)])
        self.target = account.generate_account()[1]
        self.sp = transaction.SuggestedParams(
            fee=1000,
            first=1,
            last=1000,
            gh=base64.b64encode(_gh()).decode(),
            gen=GENESIS_ID,
            flat_fee=True,
        )
        self.i = 0

    def one_block_ms(self) -> float:
        self.i += 1
        txn = transaction.PaymentTxn(
            self.disp.address, self.sp, self.target, 100_000 + self.i, note=self.rng.randbytes(8)
        )
        raw = base64.b64decode(encoding.msgpack_encode(txn.sign(self.disp.private_key)))  # type: ignore[no-untyped-call]
        t0 = time.perf_counter()
        self.ev.eval([raw])
        return (time.perf_counter() - t0) * 1000


def _gh() -> bytes:
    from mob.localnet.evaluator import GENESIS_HASH

    return GENESIS_HASH


def _confirm_latency(client: AlgodClient, stxns: list[transaction.SignedTransaction]) -> float:
    t0 = time.perf_counter()
    if len(stxns) == 1:
        txid = client.send_transaction(stxns[0])
    else:
        txid = client.send_transactions(stxns)
    transaction.wait_for_confirmation(client, txid, 10)
    return (time.perf_counter() - t0) * 1000


def single_payment_ms(
    h: LocalnetHandle,
    samples: int,
    rng: random.Random,
    raw: RawEvaluator | None = None,
    raw_out: list[float] | None = None,
) -> list[float]:
    """Submit->confirmed of one payment; with `raw`, one raw block is timed before each sample
    so baseline and measurement see the same machine load."""
    client = h.algod()
    _, target = account.generate_account()
    out = []
    for i in range(samples):
        if raw is not None and raw_out is not None:
            raw_out.append(raw.one_block_ms())
        txn = transaction.PaymentTxn(
            h.dispenser_address,
            client.suggested_params(),
            target,
            100_000 + i,
            note=rng.randbytes(8),
        )
        out.append(_confirm_latency(client, [txn.sign(h.dispenser_key)]))  # type: ignore[no-untyped-call]
    return out


def group16_ms(h: LocalnetHandle, samples: int, rng: random.Random) -> list[float]:
    client = h.algod()
    targets = [account.generate_account()[1] for _ in range(16)]
    out = []
    for _ in range(samples):
        sp = client.suggested_params()
        txns = [
            transaction.PaymentTxn(h.dispenser_address, sp, t, 100_000, note=rng.randbytes(8))
            for t in targets
        ]
        transaction.assign_group_id(txns)
        out.append(_confirm_latency(client, [t.sign(h.dispenser_key) for t in txns]))  # type: ignore[no-untyped-call]
    return out


def batching_throughput(
    senders: int, duration_s: float, group_size: int, interval_s: float, seed: int
) -> tuple[float, int, list[float]]:
    """Sustained transactions/s with `senders` threads each sending groups back to back."""
    rng = random.Random(seed)
    with background(block_interval_s=interval_s) as h:
        client = h.algod()
        keys = [account.generate_account() for _ in range(senders)]
        for _sk, addr in keys:
            h.fund(addr, 100_000_000)
        _, target = account.generate_account()
        h.fund(target, 1_000_000)
        count = [0] * senders
        lat: list[float] = []
        lock = threading.Lock()
        errors: list[int] = []
        stop = time.monotonic() + duration_s
        notes = [rng.randbytes(4) for _ in range(senders)]

        def run(i: int) -> None:
            sk, addr = keys[i]
            n = 0
            while time.monotonic() < stop:
                try:
                    sp = client.suggested_params()
                except Exception:
                    errors.append(1)
                    continue
                txns = [
                    transaction.PaymentTxn(
                        addr, sp, target, 1, note=notes[i] + n.to_bytes(4, "big") + bytes([j])
                    )
                    for j in range(group_size)
                ]
                if group_size > 1:
                    transaction.assign_group_id(txns)
                t0 = time.perf_counter()
                stx = [t.sign(sk) for t in txns]  # type: ignore[no-untyped-call]
                try:
                    if group_size == 1:
                        client.send_transaction(stx[0])
                    else:
                        client.send_transactions(stx)
                except Exception:
                    errors.append(1)
                    continue
                with lock:
                    lat.append((time.perf_counter() - t0) * 1000)
                n += 1
                count[i] += group_size

        t0 = time.perf_counter()
        threads = [threading.Thread(target=run, args=(i,)) for i in range(senders)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        elapsed = time.perf_counter() - t0
        total = sum(count)
        if errors:
            raise RuntimeError(f"{len(errors)} requests failed during the throughput run")
        return total / elapsed, total, lat


@dataclass(frozen=True)
class CounterRow:
    """An empty block's cost at one txn counter, for the wheel's binary and ours."""

    txn_counter: int
    wheel_ms: float
    ours_ms: float

    @property
    def ratio(self) -> float:
        return self.wheel_ms / self.ours_ms if self.ours_ms else 0.0


def block_cost_by_txn_counter(
    counters: tuple[int, ...] = (1_000, 10_000, 30_000), reps: int = 3
) -> list[CounterRow]:
    """Best of `reps` empty blocks per counter, on two copies of one scratch ledger: the wheel's
    binary (only its ledger path changed) against the node's, whose driver skips the
    creator scan (evaluator._CREATOR_SCAN). The counter is written into the latest header, as if
    that many transactions had been made."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="mob-bench-counter-") as tmp:
        ours = Evaluator(Path(tmp) / "ours")
        ours.init(int(time.time()), [])
        wheel = binary_bytes(skip_creator_scan=False)
        if wheel == ours.install_binary().read_bytes():
            raise RuntimeError("the wheel's binary has no creator scan to compare against")
        wheel_bin = Path(tmp) / "wheel-evaluator"
        wheel_bin.write_bytes(wheel)
        wheel_bin.chmod(0o755)
        scanning = Evaluator(Path(tmp) / "wheel", binary=wheel_bin)
        ours.snapshot(scanning.ledger_dir)
        for counter in counters:
            row = []
            for ev in (scanning, ours):
                ev._patch_header(ev.latest_round(), {"tc": counter})
                row.append(min(ev.eval([]).elapsed_s for _ in range(reps)) * 1000)
            rows.append(CounterRow(counter, row[0], row[1]))
    return rows


def run_bench(
    samples: int = 30,
    senders: int = 16,
    duration_s: float = 8.0,
    seed: int = 0,
    in_flight: int = 2048,
    async_txns: int = 16384,
    async_runs: list[AsyncRun] | None = None,
) -> list[BenchRow]:
    """Every row against the raw evaluator's p50 of this run. `in_flight` > 0 adds the async
    pre-signed rows (`bench_async`, `async_txns` transactions each, as 1-txn and 16-txn
    groups); their node-side phase sums are appended to `async_runs` when given."""
    rng = random.Random(seed)
    raw: list[float] = []
    with tempfile.TemporaryDirectory(prefix="mob-bench-raw-") as tmp, background() as h:
        single = single_payment_ms(h, samples, rng, RawEvaluator(Path(tmp), seed), raw)
        group = group16_ms(h, max(5, samples // 3), rng)
    raw_p50 = statistics.median(raw)
    rows = [
        BenchRow(
            "raw evaluator, 1 payment/block (baseline)",
            len(raw),
            raw_p50,
            percentile(raw, 0.95),
            1000 / raw_p50,
            1.0,
            "-",
        ),
    ]
    p50 = statistics.median(single)
    rows.append(
        BenchRow(
            "dev mode: 1 payment submit->confirmed",
            len(single),
            p50,
            percentile(single, 0.95),
            1000 / p50,
            p50 / raw_p50,
            "p50 within 15 % of raw",
        )
    )
    g50 = statistics.median(group)
    rows.append(
        BenchRow(
            "dev mode: 16-txn group submit->confirmed",
            len(group),
            g50,
            percentile(group, 0.95),
            16000 / g50,
            g50 / raw_p50,
            "-",
        )
    )
    for gsize, n_senders in ((1, senders * 4), (16, senders)):
        tps, total, lat = batching_throughput(n_senders, duration_s, gsize, 0.05, seed)
        rows.append(
            BenchRow(
                f"batching 50 ms, {n_senders} senders x {gsize}-txn groups",
                total,
                statistics.median(lat),
                percentile(lat, 0.95),
                tps,
                statistics.median(lat) / raw_p50,
                ">= 150 tx/s",
            )
        )
    if in_flight > 0:
        from mob.localnet.bench_async import async_throughput

        for gsize, goal in ((1, ">= 1000 tx/s"), (16, "-")):
            run = async_throughput(
                gsize, max(1, async_txns // gsize), in_flight, 0.05, senders, seed
            )
            if async_runs is not None:
                async_runs.append(run)
            rows.append(
                BenchRow(
                    run.name,
                    run.txns,
                    run.p50_ms,
                    run.p95_ms,
                    run.tx_per_s,
                    run.p50_ms / raw_p50,
                    goal,
                )
            )
    return rows
