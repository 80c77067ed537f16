"""The "buy" side of make-or-buy on chain: existing maps a robot can buy instead of making one.

A cell's map exists on the market when the Template's pioneer registry records an NFT for the
job's (cell, kind) and that NFT is actively listed on the Template's resale market. Before the
robot offers to hand such a map over it reviews it like a client would (thesis Table 4.5 step 8:
sensors, resolution): the NFT is verified end to end against the job's spec with
`mob.robot_client.maps.verify` - a robot never bids on a map it has not checked, because the client
will check it and reject a bad one at the robot's expense.

The quote is the listing price plus the fees of the purchase group; the bidder (Algorithm 1)
then compares it with its own cost of driving there and mapping, and the cheaper wins.

A map the robot already holds and may deliver - it bought it on the market, or it is the
cell's pioneer, and an earlier job failed or gave it back (liquidated, rejected) - is quoted
at the delivery's fees alone (`source="owned"`): the robot reuses it instead of leaving it
stranded, and the delivery skips the purchase.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

import h3

from mob.contracts.clients.template_client import TemplateClient
from mob.engine.make_or_buy import Quote
from mob.engine.task import Task
from mob.robot_client.chain.market import CHAIN_KIND

log = logging.getLogger(__name__)

#: outer fees of the purchase (opt-in, payment, buy call + its 2 inner) and the extra inner
#: call the delivery of a bought map pays (the Job's registry check)
BUY_FEES_MICROALGO = 6 * 1_000
BUY_TIME_S = 5.0  # a couple of blocks, against minutes of driving
#: a map we already hold: only the delivery's registry check (one inner fee) on top
DELIVER_OWNED_FEES_MICROALGO = 1_000
#: on top of the price: the NFT opt-in's minimum balance, the fees, and the collateral's margin
BUY_RESERVE_MICROALGO = 300_000


class ChainMapRegistry:
    """`MapRegistry` over one Template: the registered, listed, spec-conforming map of a cell."""

    def __init__(
        self,
        tc: TemplateClient,
        me: str,
        ipfs: Callable[[], Any | None],
        reserved: Callable[[], set[int]] = set,
    ) -> None:
        self.tc = tc
        self.me = me
        self.ipfs = ipfs  # the daemon's lazily opened IPFS client (None: no node)
        self.reserved = reserved  # maps its open buy bids already count on (one NFT, one job)
        self._reviewed: dict[tuple[int, str], bool] = {}

    def offers(self, task: Task) -> Sequence[Quote]:
        if task.cell is None or task.kind not in CHAIN_KIND:
            return ()
        cell, kind = int(h3.str_to_int(task.cell)), int(CHAIN_KIND[task.kind])
        try:
            pioneer = self.tc.pioneer(cell, kind)
            listing = self.tc.listing(pioneer.asset) if pioneer is not None else None
        except Exception as exc:  # a registry read failing must not stop make-pricing
            log.debug("registry unreadable for %s: %s", task.cell, exc)
            return ()
        if pioneer is not None and self.me in (pioneer.buyer, pioneer.provider):
            owned = self._owned(pioneer.asset, task)
            if owned:
                return owned
        if pioneer is None or listing is None or not listing.active or listing.seller == self.me:
            return ()
        if pioneer.asset in self.reserved():
            return ()  # another job of ours will buy this very NFT: it can be delivered once
        if self._spendable() < listing.price + BUY_RESERVE_MICROALGO:
            log.info("cannot afford listed asset %d (%d µAlgo)", pioneer.asset, listing.price)
            return ()
        if not self._review(pioneer.asset, task):
            return ()
        return (
            Quote(
                task_id=task.task_id,
                provider=listing.seller,
                price_microalgo=listing.price + BUY_FEES_MICROALGO,
                dt_s=BUY_TIME_S,
                source="resale",
                asset_id=pioneer.asset,
            ),
        )

    def _owned(self, asset_id: int, task: Task) -> Sequence[Quote]:
        """The registered map we hold and may deliver (`map_bought_by_provider`), reviewed."""
        from mob.contracts.clients.client_base import asset_holding

        if asset_id in self.reserved() or asset_holding(self.tc.algod, self.me, asset_id) != 1:
            return ()
        if not self._review(asset_id, task):
            return ()
        log.info("job %s: reusing map asset %d we hold", task.task_id, asset_id)
        return (
            Quote(
                task_id=task.task_id,
                provider=self.me,
                price_microalgo=DELIVER_OWNED_FEES_MICROALGO,
                dt_s=BUY_TIME_S,
                source="owned",
                asset_id=asset_id,
            ),
        )

    def _spendable(self) -> int:
        info: Any = self.tc.algod.account_info(self.me, exclude="all")
        return int(info["amount"]) - int(info.get("min-balance", 0))

    def _review(self, asset_id: int, task: Task) -> bool:
        """Verify the listed map against the job's spec (cached per asset and spec)."""
        key = (asset_id, task.spec.model_dump_json())
        if key in self._reviewed:
            return self._reviewed[key]
        ipfs = self.ipfs()
        if ipfs is None:
            log.info("asset %d listed for %s, but no IPFS node to review it", asset_id, task.cell)
            return False
        from mob.robot_client.maps.verify import MapJobSpec, verify_asset

        assert task.cell is not None
        spec = MapJobSpec(
            cell=task.cell,
            kind=task.kind.value,
            metres_per_pixel=task.spec.resolution_m,
            sensors=list(task.spec.sensors),
        )
        report = verify_asset(asset_id, algod=self.tc.algod, ipfs=ipfs, spec=spec)
        if not report.ok:
            failed = ", ".join(report.failed)
            log.info("listed asset %d fails review for job %s: %s", asset_id, task.task_id, failed)
        self._reviewed[key] = report.ok
        return report.ok
