"""Signed groups of the market calls a robot makes, built *before* sending so the journal can
record their exact bytes (the typed clients in `contracts` sign and send in one step).

Each builder mirrors the group the matching `TemplateClient` / `JobClient` method sends - same
payments, boxes, references and fees - but stops at the signatures. `Market.send` records the
group in the `TxnJournal` under an idempotency key and submits it; the events the calls logged
are decoded with `mob.contracts.events.decode_event` from the pending-transaction info.
"""

from __future__ import annotations

import logging
import time
from typing import Any, cast

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer, TransactionWithSigner
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import Signer, collect_logged, suggested, twsig
from mob.contracts.clients.job_client import INNER, JobClient, JobState
from mob.contracts.clients.template_client import (
    AWARD_BOX_BYTES,
    JobInfo,
    TemplateClient,
    collateral_for,
)
from mob.contracts.constants import TaskKind as ChainKind
from mob.contracts.constants import job_box_name, rep_box_name
from mob.robot_client.chain.journal import Intent, TxnJournal
from mob.robot_client.engine.task import TaskKind

log = logging.getLogger(__name__)

SignedGroup = list[transaction.SignedTransaction]

#: task kinds of the robots' engine <-> the contracts' kind codes
CHAIN_KIND = {
    TaskKind.MAP: ChainKind.MAP,
    TaskKind.IMAGE: ChainKind.IMAGE,
    TaskKind.PROCESS: ChainKind.PROCESS,
    TaskKind.RELAY: ChainKind.RELAY,
}
KINDS = {chain: kind for kind, chain in CHAIN_KIND.items()}


def _signed(atc: AtomicTransactionComposer) -> SignedGroup:
    return cast(SignedGroup, list(atc.gather_signatures()))


def chain_now(algod: AlgodClient) -> float:
    """The time the next block will carry: wall clock + the dev-mode offset (0 elsewhere)."""
    try:
        resp = cast(dict[str, Any], algod.algod_request("GET", "/devmode/blocks/offset"))
        offset = float(resp.get("offset", 0))
    except Exception:  # a real algod outside dev mode has no offset route
        offset = 0.0
    return time.time() + offset


class Market:
    """One robot's view of one Template: reads through the typed clients, writes through the
    journal."""

    def __init__(self, algod: AlgodClient, app_id: int, me: Signer, journal: TxnJournal) -> None:
        self.algod = algod
        self.tc = TemplateClient(algod, app_id)
        self.me = me
        self.journal = journal

    # -- group builders ------------------------------------------------------------------------
    def template_call(
        self,
        method: str,
        args: list[Any],
        *,
        inner: int = 0,
        boxes: list[bytes] | None = None,
        accounts: list[str] | None = None,
        apps: list[int] | None = None,
        extra_boxes: list[tuple[int, bytes]] | None = None,
    ) -> SignedGroup:
        atc = AtomicTransactionComposer()
        atc.add_method_call(
            app_id=self.tc.app_id,
            method=self.tc.prog.method(method),
            sender=self.me.address,
            sp=suggested(self.algod, inner),
            signer=self.me.signer,
            method_args=args,
            boxes=[(self.tc.app_id, b) for b in boxes or []] + list(extra_boxes or []),
            accounts=accounts,
            foreign_apps=apps,
        )
        return _signed(atc)

    def _pay(self, amount: int, receiver: str) -> TransactionWithSigner:
        sp = suggested(self.algod)
        return twsig(transaction.PaymentTxn(self.me.address, sp, receiver, amount), self.me)

    def build_bid(self, job: JobInfo, price: int) -> SignedGroup:
        """[pay collateral (+ rep box MBR), appl bid(pay, job, price)] as `TemplateClient.bid`."""
        amount = collateral_for(price, job.collateral_bps) + self.tc.rep_mbr_if_missing(
            self.me.address
        )
        boxes = [job_box_name(job.job_id), rep_box_name(self.me.address)]
        if job.best_bidder is not None and job.best_bidder != self.me.address:
            boxes.append(rep_box_name(job.best_bidder))
        return self.template_call(
            "bid", [self._pay(amount, self.tc.address), job.job_id, price], boxes=boxes
        )

    def build_award(self, job_id: int) -> SignedGroup:
        """The winner awards itself when the client does not (it then sponsors the Job MBR)."""
        return self.template_call(
            "award",
            [self._pay(self.tc.award_mbr(), self.tc.address), job_id],
            inner=2,
            boxes=[job_box_name(job_id), rep_box_name(self.me.address)],
            extra_boxes=self.tc.code_refs(AWARD_BOX_BYTES),  # the Job code box (install_job)
        )

    def build_withdraw(self) -> SignedGroup:
        return self.template_call("withdraw", [], inner=1, boxes=[rep_box_name(self.me.address)])

    def build_deliver(self, jc: JobClient, st: JobState, asset_id: int) -> SignedGroup:
        """[pay opt-in MBR, appl prepare_delivery, axfer NFT, appl deliver] as `JobClient`."""
        atc = AtomicTransactionComposer()
        jc.add_delivery(atc, self.me, asset_id, st)
        return _signed(atc)

    def build_buy(self, asset_id: int, max_price: int) -> SignedGroup:
        """[axfer opt-in (if needed), pay price, appl buy] as `TemplateClient.buy`: the
        registered map of a cell, bought to deliver it instead of making one (refused when
        listed above `max_price`; the contract takes exactly the price signed for)."""
        atc = AtomicTransactionComposer()
        self.tc.add_buy(atc, self.me, asset_id, max_price=max_price)
        return _signed(atc)

    def _job_settlement(
        self, jc: JobClient, st: JobState, method: str, *, pioneer: bool
    ) -> SignedGroup:
        atc = AtomicTransactionComposer()
        refs = jc.settle_refs(st, self.me.address, pioneer=pioneer)
        jc.add_call(atc, self.me, method, [], inner=INNER[method], **refs)
        return _signed(atc)

    def build_claim(self, jc: JobClient, st: JobState) -> SignedGroup:
        return self._job_settlement(jc, st, "claim", pioneer=True)

    def build_liquidate(self, jc: JobClient, st: JobState) -> SignedGroup:
        return self._job_settlement(jc, st, "liquidate", pioneer=False)

    # -- sending -------------------------------------------------------------------------------
    def send(
        self, key: str, purpose: str, build: Any, meta: dict[str, Any] | None = None
    ) -> Intent:
        """Journal then submit the group `build()` makes, unless `key` is already recorded
        (then the recorded bytes are the ones that count: never re-signed while they may
        still commit). An expired intent is forgotten so the caller may try again later."""
        intent = self.journal.get(key)
        if intent is None:
            intent = self.journal.submit(self.algod, key, purpose, build(), meta)
        elif intent.state == "pending":
            self.journal.settle(self.algod)  # resend the recorded bytes, nothing new
            intent = cast(Intent, self.journal.get(key))
        if intent.state == "expired":
            self.journal.forget_expired(key)
        return intent

    def events(self, intent: Intent) -> list[dict[str, Any]]:
        """Market events logged by a confirmed intent's transactions (and their inner calls)."""
        return self._logged(intent)[0]

    def inner_txns(self, intent: Intent) -> list[dict[str, Any]]:
        """The inner transactions a confirmed intent's app calls issued."""
        return self._logged(intent)[1]

    def _logged(self, intent: Intent) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        events: list[dict[str, Any]] = []
        inner: list[dict[str, Any]] = []
        for txid in intent.txids:
            try:
                info = cast(dict[str, Any], self.algod.pending_transaction_info(txid))
            except AlgodHTTPError:  # no longer in algod's cache
                continue
            collect_logged(info, events, inner)
        return events, inner
