"""Signed groups of the market calls a robot makes, built *before* sending so the journal can
record their exact bytes (the typed clients in `contracts` sign and send in one step).

The groups are composed by the typed clients' `add_<method>` builders - the one place that
knows each group's payments, boxes, references and fees - and signed unsent
(`client_base.signed_group`). `Market.send` records the group in the `TxnJournal` under an
idempotency key and submits it; the events the calls logged are decoded with
`mob.contracts.events.decode_event` from the pending-transaction info.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import Any, cast

from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient

from mob.contracts.clients.client_base import (
    SignedGroup,
    Signer,
    add_asset_close_out,
    collect_logged,
    signed_group,
)
from mob.contracts.clients.job_client import JobClient, JobState
from mob.contracts.clients.template_client import JobInfo, TemplateClient
from mob.contracts.constants import TaskKind as ChainKind
from mob.engine.task import TaskKind
from mob.robot_client.chain.journal import Intent, TxnJournal
from mob.robot_client.chain.latency import confirm_times

log = logging.getLogger(__name__)

__all__ = ["CHAIN_KIND", "KINDS", "Market", "SignedGroup", "chain_now"]

#: task kinds of the robots' engine <-> the contracts' kind codes
CHAIN_KIND = {
    TaskKind.MAP: ChainKind.MAP,
    TaskKind.IMAGE: ChainKind.IMAGE,
    TaskKind.PROCESS: ChainKind.PROCESS,
    TaskKind.RELAY: ChainKind.RELAY,
}
KINDS = {chain: kind for kind, chain in CHAIN_KIND.items()}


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
        self.confirm_times = confirm_times(str(getattr(algod, "algod_address", "")))

    # -- group builders (the typed clients' `add_<method>` builders, signed unsent) -------
    def build_bid(self, job: JobInfo, price: int, rivals: Sequence[str] = ()) -> SignedGroup:
        """[pay collateral (+ rep box MBR), appl bid(pay, job, price)] (`add_bid`); `rivals`:
        bidders who may lead when it lands (their rep boxes are referenced too)."""
        return signed_group(self.tc.add_bid, self.me, job, price, rivals)

    def build_award(self, job_id: int) -> SignedGroup:
        """The winner awards itself when the client does not (it then sponsors the Job MBR)."""
        return signed_group(self.tc.add_award, self.me, job_id)

    def build_withdraw(self) -> SignedGroup:
        return signed_group(self.tc.add_withdraw, self.me)

    def build_deliver(self, jc: JobClient, st: JobState, asset_id: int) -> SignedGroup:
        """[pay opt-in MBR, appl prepare_delivery, axfer NFT, appl deliver] (`add_delivery`)."""
        return signed_group(jc.add_delivery, self.me, asset_id, st)

    def build_buy(self, asset_id: int, max_price: int) -> SignedGroup:
        """[axfer opt-in (if needed), pay price, appl buy] (`add_buy`): the registered map of
        a cell, bought to deliver it instead of making one (refused when listed above
        `max_price`; the contract takes exactly the price signed for)."""
        return signed_group(self.tc.add_buy, self.me, asset_id, max_price=max_price)

    def build_close_out(self, asset_id: int, creator: str) -> SignedGroup:
        """[axfer 0, close to the creator] (`add_asset_close_out`): out of a bought map's
        asset once it was delivered, so its opt-in MBR is not locked for good."""
        return signed_group(add_asset_close_out, self.algod, self.me, asset_id, creator)

    def build_claim(self, jc: JobClient, st: JobState) -> SignedGroup:
        return signed_group(jc.add_claim, self.me, st)

    def build_liquidate(self, jc: JobClient, st: JobState) -> SignedGroup:
        return signed_group(jc.add_liquidate, self.me, st)

    # -- sending -------------------------------------------------------------------------------
    def send(
        self, key: str, purpose: str, build: Any, meta: dict[str, Any] | None = None
    ) -> Intent:
        """Journal then submit the group `build()` makes, unless `key` is already recorded
        (then the recorded bytes are the ones that count: never re-signed while they may
        still commit). An expired intent is forgotten so the caller may try again later."""
        intent = self.journal.get(key)
        if intent is None:
            t0 = time.monotonic()  # from the reads that build the group to its block
            self.record(key, purpose, build, meta)
            return self.drive(key, since=t0)
        if intent.state == "pending":
            self.journal.settle(self.algod)  # resend the recorded bytes, nothing new
            intent = cast(Intent, self.journal.get(key))
        if intent.state == "expired":
            self.journal.forget_expired(key)
        return intent

    def record(
        self, key: str, purpose: str, build: Any, meta: dict[str, Any] | None = None
    ) -> Intent:
        """Journal the group `build()` makes under `key` (unless recorded already), unsent:
        `drive(key)` sends it, from another thread if the caller must not wait."""
        intent = self.journal.get(key)
        if intent is None:
            intent = self.journal.record(key, purpose, build(), meta)
        return intent

    def drive(self, key: str, since: float | None = None) -> Intent:
        """Send the recorded group `key` and wait for the chain's answer (only this one: the
        other pending intents are left to their own callers); `since` (monotonic): when its
        building started, for the confirmation time."""
        t0 = time.monotonic() if since is None else since
        intent = self.journal.resume(self.algod, key)
        if intent.state == "confirmed":
            self.confirm_times.add(time.monotonic() - t0)
        elif intent.state == "expired":
            self.journal.forget_expired(key)
        return intent

    def lead_time_s(self, floor_s: float) -> float:
        """How long before a deadline a group must be sent to land before it on this node at
        its current load (`latency.ConfirmTimes.lead_s`): a bid landing after its deadline is
        a refused group, which costs the node a whole evaluator run."""
        return self.confirm_times.lead_s(floor_s)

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
