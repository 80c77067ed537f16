"""`--chain`: every MB auction of a small heterogeneous run also runs on the Template contract.

It lives in `robot_client` (not `simulation`) because it talks to the chain: the simulation
package stays chain-free (imports of `contracts` / `localnet` happen inside `run_chain_check`). For each order the MB
allocator (a) runs the usual in-process auction (Algorithm 2 over `LocalBus`) and (b) replays
it on an embedded localnet: the client posts `request_job`, every robot that bid in-process
places its opening price as an on-chain `bid` (with its collateral) and keeps undercutting the
contract's best price while its floor allows, then the client `award`s after the deadline.

Both sides use the contract's own decrement rule, step = max(step_floor, best x step_bps /
1e4): in-process through `ContractStepRebid`, on chain because the contract refuses anything
else (`bid_step`). The in-process window is long enough for the descending auction to settle.
The report lists, per auction, both winners and prices; the allocation continues with the
in-process winner, so a disagreement would show, not be hidden.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from mob.engine.cost_model import CostModel
from mob.engine.local_market import LocalBus, SimClock
from mob.engine.make_or_buy import Bid, BidDecision, DeclineReason, NoBid, RebidPolicy
from mob.engine.procurement import ProcurementResult
from mob.engine.task import Task
from mob.simulation.allocation.approaches import Allocator, MarketAllocator, PathLengths
from mob.simulation.allocation.errors import ChainUnavailableError
from mob.simulation.allocation.scenarios import Order, Site

log = logging.getLogger(__name__)

STEP_BPS = 200  # 2 % decrements keep an auction to a few dozen transactions
STEP_FLOOR = 1_000
BID_WINDOW_S = 120
CHAIN_T_MAX_S = 60.0  # in-process window: 2 % steps settle in ~20 rounds of 1 s
ROBOT_FUNDS = 50_000_000_000  # µAlgo: collateral of every bid stays credited until withdrawn
CLIENT_FUNDS = 5_000_000_000


def contract_step(best: int, step_bps: int = STEP_BPS, step_floor: int = STEP_FLOOR) -> int:
    """The Template's minimum decrement (its `bid_step` rule)."""
    return max(step_floor, best * step_bps // 10_000)


class ContractStepRebid(RebidPolicy):
    """Descending-auction re-bid with the Template's decrement rule instead of a fixed step."""

    step_bps: int = STEP_BPS
    step_floor: int = STEP_FLOOR

    def rebid(self, bid: Bid, best_rival_microalgo: int | None, now_s: float) -> BidDecision | None:
        if best_rival_microalgo is None or bid.price_microalgo < best_rival_microalgo:
            return None
        target = best_rival_microalgo - contract_step(
            best_rival_microalgo, self.step_bps, self.step_floor
        )
        if target < bid.floor_microalgo:
            return NoBid(task_id=bid.task_id, robot=bid.robot, reason=DeclineReason.AT_FLOOR)
        return bid.model_copy(update={"price_microalgo": target, "submitted_s": now_s})


class ChainAuction(BaseModel):
    model_config = ConfigDict(frozen=True)

    order_id: str
    kind: str
    job_id: int
    bidders: int
    local_winner: str | None
    chain_winner: str | None
    local_price: int | None
    chain_price: int | None
    chain_bids: int
    job_app: int | None
    same: bool


class ChainReport(BaseModel):
    model_config = ConfigDict(frozen=True)

    seed: int
    scenarios: int
    runs: int
    app_id: int
    auctions: list[ChainAuction]
    agree: int
    all_agree: bool
    transactions: int


class _Chain:
    """Accounts and the deployed Template on one localnet."""

    def __init__(self, ln: Any, robots: list[str], clients: list[str]) -> None:
        from mob.contracts.clients.client_base import Signer
        from mob.contracts.clients.template_client import TemplateClient, TemplateParams

        self.ln = ln
        self.algod = ln.algod()
        sk, addr = ln.new_account(CLIENT_FUNDS)
        params = TemplateParams(step_bps=STEP_BPS, step_floor=STEP_FLOOR, min_duration=10)
        self.tc = TemplateClient.deploy(self.algod, Signer(addr, sk), params)
        self.robot = {n: Signer(*reversed(ln.new_account(ROBOT_FUNDS))) for n in robots}
        self.client = {n: Signer(*reversed(ln.new_account(CLIENT_FUNDS))) for n in clients}
        self.by_address = {s.address: n for n, s in self.robot.items()}
        self.txns = 2 + len(robots) + len(clients)
        self.site_cell = Site().cell_of((0.0, 0.0))

    def auction(self, order: Order, task: Task, openings: list[Bid]) -> tuple[int, str | None, int | None, int, int | None]:  # fmt: skip
        """Request, descending bids, award: (job id, winner, price, bids placed, job app)."""
        import h3

        from mob.contracts.clients.template_client import JobRequest
        from mob.contracts.constants import TaskKind as ChainKind
        from mob.contracts.errors import TransactionRejected

        cell = order.hexagon.cell if order.hexagon is not None else self.site_cell
        now = self.ln.latest_timestamp()
        top = max(b.price_microalgo for b in openings)
        req = JobRequest(
            kind=ChainKind[task.kind.name],
            cell=int(h3.str_to_int(cell)),
            spec_hash=hashlib.sha256(task.model_dump_json().encode()).digest(),
            spec_cid="Qm" + hashlib.sha256(order.order_id.encode()).hexdigest()[:44],
            reserve=top,
            # honest simulated robots: no dust-bid floor needed, keep the experiment's prices
            # (the collateral is still at least the 0.1 Algo minimum balance on chain)
            min_price=1,
            bid_deadline=now + BID_WINDOW_S,
            exec_deadline=now + BID_WINDOW_S + 3600,
            review_window=600,
        )
        client = self.client[order.client]
        job_id, _ = self.tc.request_job(client, req)
        self.txns += 1
        mine: dict[str, int] = {}  # robot -> its standing on-chain price
        placed = 0
        # Opening bids in the order the robots answered, then undercutting rounds.
        active = {b.robot: b for b in openings}
        while True:
            progressed = False
            for name in sorted(active):
                b = active[name]
                job = self.tc.job(job_id)
                best = job.best_price if job.bid_count else None
                leader = None if job.best_bidder is None else self.by_address.get(job.best_bidder)
                if leader == name:
                    continue
                if best is None:
                    price = b.price_microalgo
                else:
                    price = min(mine.get(name, b.price_microalgo), best - contract_step(best))
                    if price < b.floor_microalgo or price <= 0:
                        continue
                try:
                    self.tc.bid(self.robot[name], job_id, price)
                except TransactionRejected as exc:  # pragma: no cover - would be a real finding
                    log.warning("on-chain bid of %s at %d refused: %s", name, price, exc)
                    continue
                mine[name] = price
                placed += 1
                progressed = True
            if not progressed:
                break
        self.txns += placed
        job = self.tc.job(job_id)
        winner = None if job.best_bidder is None else self.by_address.get(job.best_bidder)
        best = job.best_price if job.bid_count else None
        app = None
        if winner is not None:
            self.ln.advance_time(BID_WINDOW_S + 5)
            app, _ = self.tc.award(client, job_id)
            self.txns += 1
        return job_id, winner, best, placed, app


class ChainMarketAllocator(MarketAllocator):
    """MB whose every auction is also run on the Template contract and compared."""

    def __init__(self, chain: _Chain, cost: CostModel, paths: PathLengths) -> None:
        super().__init__(cost, paths, t_max_s=CHAIN_T_MAX_S, rebid_policy=ContractStepRebid())
        self.chain = chain
        self.records: list[ChainAuction] = []

    def run_auction(
        self, task: Task, order: Order, bus: LocalBus, clock: SimClock
    ) -> ProcurementResult:
        # Opening bids: Algorithm 1 of every robot on the bus (no side effects: no bid sink).
        openings = [d for b in bus.bidders if isinstance(d := b.make_or_buy_bid(task), Bid)]
        res = super().run_auction(task, order, bus, clock)
        local = res.winner.robot if res.winner else None
        local_price = res.winner.price_microalgo if res.winner else None
        if not openings:
            self.records.append(ChainAuction(
                order_id=order.order_id, kind=order.kind, job_id=0, bidders=0, local_winner=local,
                chain_winner=None, local_price=local_price, chain_price=None, chain_bids=0,
                job_app=None, same=local is None,
            ))  # fmt: skip
            return res
        job_id, winner, price, placed, app = self.chain.auction(order, task, openings)
        self.records.append(ChainAuction(
            order_id=order.order_id, kind=order.kind, job_id=job_id, bidders=len(openings),
            local_winner=local, chain_winner=winner, local_price=local_price, chain_price=price,
            chain_bids=placed, job_app=app, same=local == winner,
        ))  # fmt: skip
        return res


def run_chain_check(
    cfg: Any, progress: Callable[[int, int], None] | None = None, localnet: Any = None
) -> ChainReport:
    """Run MB on `cfg` (approaches forced to MB) with every auction mirrored on chain."""
    try:
        from mob.contracts.clients.template_client import TemplateClient  # noqa: F401
        from mob.localnet.testing import embedded
    except ImportError as exc:  # pragma: no cover - the contracts package ships with mob
        raise ChainUnavailableError(
            f"--chain needs the contracts and localnet packages: {exc}"
        ) from exc
    from mob.simulation.allocation.experiment_heterogeneous import run_heterogeneous
    from mob.simulation.allocation.scenarios import table_4_7_fleet

    cfg = cfg.model_copy(update={"approaches": ("MB",)})
    robots = [m.name for m in table_4_7_fleet(cfg.n_robots)]
    clients = [f"client{i}" for i in range(cfg.clients)]

    def go(ln: Any) -> ChainReport:
        chain = _Chain(ln, robots, clients)
        made: list[ChainMarketAllocator] = []

        def factory(
            name: str, cost: CostModel, paths: PathLengths, rng: np.random.Generator
        ) -> Allocator:
            a = ChainMarketAllocator(chain, cost, paths)
            made.append(a)
            return a

        run_heterogeneous(cfg, progress=progress, factory=factory)
        recs = [r for a in made for r in a.records]
        agree = sum(r.same for r in recs)
        return ChainReport(seed=cfg.seed, scenarios=cfg.scenarios, runs=cfg.runs,
                           app_id=chain.tc.app_id, auctions=recs, agree=agree,
                           all_agree=agree == len(recs), transactions=chain.txns)  # fmt: skip

    if localnet is not None:
        return go(localnet)
    with embedded() as ln:
        return go(ln)
