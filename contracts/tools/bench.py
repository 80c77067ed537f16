"""`mob bench contracts`: cost of each market flow on the embedded localnet.

For each flow: groups and transactions sent (inner included), total fees, minimum balance
locked by the contracts and the escrow, opcode budget used (measured by simulation with a
burner app, `mob.contracts.tools.budget`, +-7 opcodes; not part of the wall times) and wall time. The baseline, measured
in the same run, is one plain payment round trip (one block); ratios are flow time / baseline.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import random
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from algosdk import transaction
from algosdk.account import generate_account
from algosdk.atomic_transaction_composer import AtomicTransactionComposer
from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel

from mob.contracts.clients.client_base import (
    Signer,
    budget_probe,
    execute,
    metered,
    suggested,
    twsig,
)
from mob.contracts.clients.job_client import JobClient
from mob.contracts.clients.nft import cell_unit_name, mint_map_nft
from mob.contracts.clients.template_client import JobRequest, TemplateClient, TemplateParams
from mob.contracts.constants import TaskKind
from mob.contracts.tools.budget import Burner

log = logging.getLogger(__name__)

LIFECYCLE_GOAL_S = 5.0


class FlowResult(BaseModel):
    flow: str
    groups: int
    txns: int
    fees: int
    mbr_locked: int
    opcode_budget: int | None
    wall_s: float
    ratio: float = 0.0


class BenchReport(BaseModel):
    seed: int
    bids: int
    baseline_s: float
    lifecycle_s: float
    lifecycle_goal_s: float = LIFECYCLE_GOAL_S
    flows: list[FlowResult]


@dataclass
class _Env:
    algod: AlgodClient
    funder: Signer
    advance: Callable[[int], None]
    now: Callable[[], int]

    def accounts(self, n: int, amount: int = 50_000_000) -> list[Signer]:
        out: list[Signer] = []
        for start in range(0, n, 16):
            atc = AtomicTransactionComposer()
            for _ in range(min(16, n - start)):
                sk, addr = generate_account()  # type: ignore[no-untyped-call]
                out.append(Signer(addr, sk))
                pay = transaction.PaymentTxn(
                    self.funder.address, suggested(self.algod), addr, amount
                )
                atc.add_transaction(twsig(pay, self.funder))
            execute(self.algod, atc)
        return out

    def min_balance(self, *addresses: str) -> int:
        total = 0
        for a in addresses:
            total += int(self.algod.account_info(a).get("min-balance", 0))  # type: ignore[union-attr]
        return total


def _measure(
    env: _Env, name: str, fn: Callable[[], Any], watch: Callable[[], list[str]]
) -> tuple[FlowResult, Any]:
    before = env.min_balance(*watch())
    t0 = time.perf_counter()
    with metered() as m:
        out = fn()
    wall = time.perf_counter() - t0 - m.probe_s
    after = env.min_balance(*watch())
    return (
        FlowResult(
            flow=name,
            groups=m.groups,
            txns=m.txns,
            fees=m.fees,
            mbr_locked=after - before,
            opcode_budget=m.opcodes,
            wall_s=wall,
        ),
        out,
    )


def run(env: _Env, seed: int, bids: int = 10) -> BenchReport:
    """Every flow once, then the full lifecycle (request, `bids` bids, award, fund, deliver,
    confirm) timed end to end."""
    if bids < 2:  # the withdraw flow needs an outbid bidder's collateral to pull
        raise ValueError(f"bids must be at least 2 (got {bids})")
    rng = random.Random(seed)
    people = env.accounts(bids + 3)
    admin, client, outsider = people[0], people[1], people[2]
    bidders = people[3:]
    results: list[FlowResult] = []

    # baseline: one plain payment, one block
    def payment() -> None:
        atc = AtomicTransactionComposer()
        atc.add_transaction(
            twsig(
                transaction.PaymentTxn(
                    outsider.address, suggested(env.algod), outsider.address, 0, note=b"base"
                ),
                outsider,
            )
        )
        execute(env.algod, atc)

    base_times = []
    for _ in range(3):
        t0 = time.perf_counter()
        payment()
        base_times.append(time.perf_counter() - t0)
    baseline = sorted(base_times)[1]

    r, tc = _measure(
        env, "deploy", lambda: TemplateClient.deploy(env.algod, admin, TemplateParams()), lambda: []
    )
    tc_addr = tc.address
    r.mbr_locked = env.min_balance(tc_addr)  # the app account did not exist before
    results.append(r)

    def lifecycle(instrument: bool) -> dict[str, Any]:
        """request, bids, award, fund, deliver, confirm. The NFT is minted beforehand (the
        robot's publishing step, benchmarked by `mob bench ipfs`)."""
        cell = _cell(rng)
        winner = bidders[-1]
        nft = mint_map_nft(
            env.algod, winner, cid="QmBenchMap" + "y" * 36, unit_name=cell_unit_name(cell)
        )

        def step(name: str, fn: Callable[[], Any], watch: Callable[[], list[str]]) -> Any:
            if not instrument:
                return fn()
            r, out = _measure(env, name, fn, watch)
            flows.append(r)
            return out

        flows: list[FlowResult] = []
        t0 = time.perf_counter()
        req = _request(env, cell, f"spec {seed} {cell}")
        job_id, _ = step("request_job", lambda: tc.request_job(client, req), lambda: [tc_addr])
        price = 9_000_000
        for b in bidders:
            price -= rng.randint(100_000, 300_000)
            step("bid", functools.partial(tc.bid, b, job_id, price), lambda: [tc_addr])
        env.advance(65)
        app_id, _ = step("award", lambda: tc.award(client, job_id), lambda: [tc_addr])
        jc = JobClient(env.algod, app_id)
        sk, ea = generate_account()  # type: ignore[no-untyped-call]
        escrow = Signer(ea, sk)
        step("fund", lambda: jc.fund(client, escrow), lambda: [jc.address, ea])
        step("deliver", lambda: jc.deliver(winner, nft), lambda: [jc.address])
        step("confirm", lambda: jc.confirm(client, 5), lambda: [jc.address, ea, tc_addr])
        wall = time.perf_counter() - t0
        bid_rows = [f for f in flows if f.flow == "bid"]
        if bid_rows:
            i = flows.index(bid_rows[0])
            flows[i : i + len(bid_rows)] = [_merge(f"bid (mean of {len(bid_rows)})", bid_rows)]
        results.extend(flows)
        return {
            "job_id": job_id,
            "nft": nft,
            "cell": cell,
            "job": jc.address,
            "escrow": ea,
            "wall": wall,
        }

    burner = Burner.deploy(env.algod, outsider)
    n_before = len(results)
    with budget_probe(burner.used):
        lifecycle(instrument=True)  # per-flow rows (reads between steps are not timed)
    ops = [
        (f.opcode_budget or 0) * (bids if f.flow.startswith("bid") else 1)
        for f in results[n_before:]
    ]
    tc_before = env.min_balance(tc_addr)
    with metered() as total:
        holder = lifecycle(instrument=False)  # the end-to-end time, nothing else in the loop
    lifecycle_s = float(holder["wall"])
    locked = env.min_balance(tc_addr, holder["job"], holder["escrow"]) - tc_before
    results.append(
        FlowResult(
            flow=f"full lifecycle ({bids} bids)",
            groups=total.groups,
            txns=total.txns,
            fees=total.fees,
            mbr_locked=locked,
            opcode_budget=sum(ops),
            wall_s=lifecycle_s,
        )
    )
    # outbid collateral is withdrawn (pull) - one refund flow
    with budget_probe(burner.used):
        r, _ = _measure(env, "withdraw", lambda: tc.withdraw(bidders[0]), lambda: [tc_addr])
        results.append(r)
        r, _ = _measure(
            env, "close_job", lambda: tc.close_job(outsider, holder["job_id"]), lambda: [tc_addr]
        )
        results.append(r)
        r, _ = _measure(
            env,
            "resale (list + buy)",
            lambda: (
                tc.list_nft(client, holder["nft"], holder["cell"], 0, 2_000_000),
                tc.buy(outsider, holder["nft"]),
            ),
            lambda: [tc_addr],
        )
        results.append(r)
        # buy instead of make: the buyer wins a job on the same cell and delivers the map it
        # bought (the Job checks it against the registry by an inner call to the Template)
        job2, _ = tc.request_job(client, _request(env, holder["cell"], f"spec {seed} resale"))
        tc.bid(outsider, job2, 3_000_000)
        env.advance(65)
        app2, _ = tc.award(client, job2)
        jc2 = JobClient(env.algod, app2)
        sk, ea = generate_account()  # type: ignore[no-untyped-call]
        jc2.fund(client, Signer(ea, sk))
        r, _ = _measure(
            env,
            "deliver a bought map",
            lambda: jc2.deliver(outsider, holder["nft"]),
            lambda: [jc2.address],
        )
        results.append(r)
    for x in results:
        x.ratio = x.wall_s / baseline if baseline > 0 else 0.0
    return BenchReport(
        seed=seed, bids=bids, baseline_s=baseline, lifecycle_s=lifecycle_s, flows=results
    )


def _request(env: _Env, cell: int, spec: str) -> JobRequest:
    """A mapping job on `cell`: 60 s of bidding, an hour to execute, 10 minutes of review."""
    now = env.now()
    return JobRequest(
        kind=TaskKind.MAP,
        cell=cell,
        spec_hash=hashlib.sha256(spec.encode()).digest(),
        spec_cid="QmBenchSpec" + "x" * 35,
        reserve=10_000_000,
        bid_deadline=now + 60,
        exec_deadline=now + 3_600,
        review_window=600,
    )


def _merge(name: str, rs: list[FlowResult]) -> FlowResult:
    n = len(rs)
    ops = [r.opcode_budget for r in rs if r.opcode_budget is not None]
    return FlowResult(
        flow=name,
        groups=round(sum(r.groups for r in rs) / n),
        txns=round(sum(r.txns for r in rs) / n),
        fees=round(sum(r.fees for r in rs) / n),
        mbr_locked=round(sum(r.mbr_locked for r in rs) / n),
        opcode_budget=round(sum(ops) / len(ops)) if ops else None,
        wall_s=sum(r.wall_s for r in rs) / n,
    )


def _cell(rng: random.Random) -> int:
    import h3

    return int(h3.str_to_int(h3.latlng_to_cell(rng.uniform(-80, 80), rng.uniform(-180, 180), 12)))


def bench_embedded(seed: int = 0, bids: int = 10) -> BenchReport:
    """Run on a fresh embedded localnet in a temporary directory."""
    from mob.localnet.testing import embedded

    with embedded() as ln:
        env = _Env(
            algod=ln.algod(),
            funder=Signer(ln.dispenser_address, ln.dispenser_key),
            advance=ln.advance_time,
            now=ln.latest_timestamp,
        )
        return run(env, seed, bids)
