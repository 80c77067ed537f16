"""The node's own throughput ceiling: pre-signed groups posted asynchronously, many in flight.

`mob bench localnet`'s threaded senders sign and post one group at a time from Python threads on
the same two cores, so they measure the client as much as the node. Here every group is signed
before the clock starts, and `in_flight` asyncio connections post the bytes, one request at a
time each: what remains is the node. The node's `/metrics` phase sums
(`localnet/phases.py`), read before and after, say where its time went.
"""

from __future__ import annotations

import asyncio
import base64
import random
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast
from urllib.parse import urlsplit

from algosdk import account, encoding, transaction
from algosdk.v2client.algod import AlgodClient

from mob.localnet.phases import fetch_phases
from mob.localnet.testing import LocalnetHandle

#: a group's validity window: the node refuses `last - first` above 1000 rounds
_VALID_ROUNDS = 1000


@dataclass(frozen=True)
class PhaseRow:
    phase: str
    count: int
    seconds: float
    ms_per_call: float
    ms_per_txn: float


@dataclass(frozen=True)
class AsyncRun:
    name: str
    groups: int
    txns: int
    in_flight: int
    wall_s: float
    tx_per_s: float
    p50_ms: float
    p95_ms: float
    #: the benchmark process's CPU while posting: well under `wall_s` = not the limit
    client_cpu_s: float
    blocks: int
    txns_per_block: float
    phases: list[PhaseRow] = field(default_factory=list)


@contextmanager
def background(**kw: float) -> Iterator[LocalnetHandle]:
    """A localnet in its own process (as users run it), so the benchmark's client threads do not
    share a GIL with the server."""
    from mob.localnet import process
    from mob.localnet.funding import dispenser_key

    with tempfile.TemporaryDirectory(prefix="mob-bench-") as tmp:
        st = process.start(
            Path(tmp), port=0, block_interval_s=float(kw.get("block_interval_s", 0.0))
        )
        try:
            yield LocalnetHandle(st.algod_server, st.token, dispenser_key(Path(tmp)), Path(tmp))
        finally:
            process.stop(Path(tmp))


def percentile(values: list[float], q: float) -> float:
    """The `q` quantile of `values`, nearest rank (the benchmarks' p50/p95)."""
    values = sorted(values)
    return values[min(len(values) - 1, round(q * (len(values) - 1)))]


def presign(
    algod: AlgodClient,
    fund: Callable[[str, int], object],
    groups: int,
    group_size: int,
    senders: int,
    seed: int,
) -> list[bytes]:
    """`groups` request bodies of `group_size` payments each, from `senders` funded accounts to
    one target, every note distinct: signed now, posted later."""
    rng = random.Random(seed)
    keys = [account.generate_account() for _ in range(senders)]  # type: ignore[no-untyped-call]
    for _sk, addr in keys:
        fund(addr, 2_000_000 + groups * group_size * 2_000 // senders)
    _, target = account.generate_account()  # type: ignore[no-untyped-call]
    fund(target, 1_000_000)
    sp = algod.suggested_params()
    sp.last = sp.first + _VALID_ROUNDS
    tag = rng.randbytes(4)
    bodies = []
    for g in range(groups):
        sk, addr = keys[g % senders]
        txns = [
            transaction.PaymentTxn(
                addr, sp, target, 1, note=tag + g.to_bytes(4, "big") + bytes([j])
            )
            for j in range(group_size)
        ]
        if group_size > 1:
            transaction.assign_group_id(txns)
        bodies.append(
            b"".join(base64.b64decode(encoding.msgpack_encode(t.sign(sk))) for t in txns)  # type: ignore[no-untyped-call]
        )
    return bodies


async def _post_all(
    server: str, token: str, bodies: list[bytes], in_flight: int
) -> tuple[list[float], list[str], float]:
    """POST every body to `/v2/transactions` over `in_flight` kept-alive connections, one
    request at a time on each. The client is a few lines of HTTP/1.1 on asyncio streams: a
    general client (httpx measured 11-15 ms of CPU per request here) would be the bottleneck
    this benchmark exists to remove."""
    url = urlsplit(server)
    host, port = url.hostname or "127.0.0.1", url.port or 80
    latencies: list[float] = []
    errors: list[str] = []
    queue = iter(bodies)

    async def worker() -> None:
        reader, writer = await asyncio.open_connection(host, port)
        try:
            for body in queue:
                head = (
                    f"POST /v2/transactions HTTP/1.1\r\nHost: {host}\r\n"
                    f"X-Algo-API-Token: {token}\r\nContent-Type: application/x-binary\r\n"
                    f"Content-Length: {len(body)}\r\n\r\n"
                ).encode()
                t0 = time.perf_counter()
                writer.write(head + body)
                status_line = await reader.readline()
                length = 0
                while (line := await reader.readline()) not in (b"\r\n", b""):
                    name, _, value = line.decode("latin-1").partition(":")
                    if name.strip().lower() == "content-length":
                        length = int(value)
                answer = await reader.readexactly(length) if length else b""
                latencies.append((time.perf_counter() - t0) * 1000)
                status = status_line.split(b" ", 2)
                if len(status) < 2 or status[1] != b"200":
                    errors.append(
                        f"{status_line.decode(errors='replace').strip()} {answer[:200]!r}"
                    )
        finally:
            writer.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(worker() for _ in range(min(in_flight, len(bodies)))))
    return latencies, errors, time.perf_counter() - t0


def async_throughput(
    group_size: int,
    groups: int,
    in_flight: int,
    interval_s: float = 0.05,
    senders: int = 16,
    seed: int = 0,
) -> AsyncRun:
    """Post `groups` pre-signed groups of `group_size` payments, `in_flight` at a time, to a
    fresh localnet in batching mode (`interval_s` blocks) in its own process."""
    with background(block_interval_s=interval_s) as h:
        algod = h.algod()
        bodies = presign(algod, h.fund, groups, group_size, min(senders, groups), seed)
        before = fetch_phases(h.algod_server, h.token)
        rnd0 = int(cast(dict[str, Any], algod.status())["last-round"])
        cpu0 = time.process_time()
        lat, errors, wall = asyncio.run(_post_all(h.algod_server, h.token, bodies, in_flight))
        cpu = time.process_time() - cpu0
        after = fetch_phases(h.algod_server, h.token)
        blocks = int(cast(dict[str, Any], algod.status())["last-round"]) - rnd0
    if errors:
        raise RuntimeError(f"{len(errors)} of {groups} groups refused; first: {errors[0]}")
    txns = groups * group_size
    in_blocks = after["txns"][0] - before["txns"][0]
    if in_blocks != txns:
        raise RuntimeError(f"{txns} transactions posted but {in_blocks} reached a block")
    rows = []
    for phase, (count, secs) in after.items():
        if phase == "txns":
            continue
        c0, s0 = before.get(phase, (0, 0.0))
        n, s = count - c0, secs - s0
        rows.append(PhaseRow(phase, n, s, 1000 * s / n if n else 0.0, 1000 * s / txns))
    return AsyncRun(
        name=f"batching {interval_s * 1000:.0f} ms, async {in_flight} in flight x "
        f"{group_size}-txn groups, pre-signed",
        groups=groups,
        txns=txns,
        in_flight=in_flight,
        wall_s=wall,
        tx_per_s=txns / wall,
        p50_ms=statistics.median(lat),
        p95_ms=percentile(lat, 0.95),
        client_cpu_s=cpu,
        blocks=blocks,
        txns_per_block=txns / max(1, blocks),
        phases=rows,
    )
