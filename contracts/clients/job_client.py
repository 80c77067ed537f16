"""Typed client of one Job contract instance (created by the Template's `award`)."""

from __future__ import annotations

import logging
from typing import Any

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer, TransactionWithSigner
from algosdk.encoding import encode_address
from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel

from mob.contracts.clients.client_base import (
    AppClient,
    CallResult,
    Signer,
    asset_holding,
    execute,
    global_state,
    suggested,
    twsig,
)
from mob.contracts.clients.template_client import ASSET_OPTIN_MBR, ZERO_ADDRESS
from mob.contracts.constants import Status, job_box_name, pioneer_box_name, rep_box_name

log = logging.getLogger(__name__)

# inner transactions each settlement issues (the outer fee pays them: fee pooling)
INNER = {
    "confirm": 6,
    "claim": 6,
    "reject": 5,
    "liquidate": 5,
    "prepare": 1,
    "collect": 2,
    "return": 2,
}


class JobState(BaseModel):
    app_id: int
    template: int
    job_id: int
    client: str
    provider: str
    sponsor: str
    price: int
    collateral: int
    escrow: str | None
    spec_hash: bytes
    cell: int
    kind: int
    unit_name: str
    exec_deadline: int
    review_window: int
    review_deadline: int
    status: Status
    nft: int
    held_mbr: int
    cid: str
    rating: int


class JobClient(AppClient):
    """Client of one Job app."""

    def __init__(self, algod: AlgodClient, app_id: int) -> None:
        super().__init__(algod, app_id, "MobJob")

    @classmethod
    def of_job(cls, tc: Any, job_id: int) -> JobClient:
        """The Job of `job_id` on Template `tc`, identified through the Template's job box
        only (issue 12 finding 5): any app can create an app with the Job's bytecode, so
        neither the bytecode nor a `template` field it wrote itself prove anything; the app
        id the Template recorded at award does. Raises NotFoundError when not awarded."""
        from mob.contracts.errors import NotFoundError

        job = tc.job(job_id)
        if not job.job_app:
            raise NotFoundError(f"job {job_id} of Template {tc.app_id} has no Job app")
        return cls(tc.algod, job.job_app)

    def state(self) -> JobState:
        g = global_state(self.algod, self.app_id)

        def addr(key: str) -> str:
            return encode_address(g[key])

        escrow = addr("escrow")
        return JobState(
            app_id=self.app_id,
            template=int(g["template"]),
            job_id=int(g["job_id"]),
            client=addr("client"),
            provider=addr("provider"),
            sponsor=addr("sponsor"),
            price=int(g["price"]),
            collateral=int(g["collateral"]),
            escrow=None if escrow == ZERO_ADDRESS else escrow,
            spec_hash=bytes(g["spec_hash"]),  # type: ignore[arg-type]
            cell=int(g["cell"]),
            kind=int(g["kind"]),
            unit_name=bytes(g["unit_name"]).rstrip(b"\x00").decode(),  # type: ignore[arg-type]
            exec_deadline=int(g["exec_deadline"]),
            review_window=int(g["review_window"]),
            review_deadline=int(g["review_deadline"]),
            status=Status(int(g["status"])),
            nft=int(g["nft"]),
            held_mbr=int(g["held_mbr"]),
            cid=bytes(g["cid"]).decode(),  # type: ignore[arg-type]
            rating=int(g["rating"]),
        )

    def balance(self) -> int:
        return int(self.algod.account_info(self.address)["amount"])  # type: ignore[index, call-overload]

    # -- plumbing -------------------------------------------------------------------------
    def add_call(
        self,
        atc: AtomicTransactionComposer,
        who: Signer,
        method: str,
        args: list[Any],
        *,
        inner: int = 0,
        st: JobState | None = None,
        accounts: list[str] | None = None,
        assets: list[int] | None = None,
        template_boxes: list[bytes] | None = None,
        fee: int | None = None,
        on_complete: transaction.OnComplete = transaction.OnComplete.NoOpOC,
    ) -> int:
        template = st.template if st else int(global_state(self.algod, self.app_id)["template"])
        boxes = [(template, b) for b in template_boxes or []]
        return self.add_method(
            atc, who, method, args, inner, fee, boxes, accounts, [template], assets, on_complete
        )

    def call(self, who: Signer, method: str, args: list[Any], **kw: Any) -> CallResult:
        """Low-level ABI call (the typed methods and the attack tests build on it)."""
        before: list[TransactionWithSigner] = kw.pop("before", [])
        atc = AtomicTransactionComposer()
        for t in before:
            atc.add_transaction(t)
        self.add_call(atc, who, method, args, **kw)
        return execute(self.algod, atc)

    def settle_refs(self, st: JobState, sender: str, *, pioneer: bool) -> dict[str, Any]:
        """References of a settlement (<= 8 per txn in AVM v8): the parties except the sender,
        the escrow, the NFT, the Template and its job / reputation (/ pioneer) boxes - and the
        NFT's creator when a returned NFT must go to it (a provider that bought the map and
        opted out of it can no longer receive it; see the Job's `nft_back_to`)."""
        parties = [st.client, st.provider, st.escrow]
        # a settlement sends the NFT to the client only: the creator matters for a return
        if not pioneer and st.nft and asset_holding(self.algod, st.provider, st.nft) is None:
            parties.append(asset_creator(self.algod, st.nft))
        accounts = list(dict.fromkeys(a for a in parties if a and a != sender))
        boxes = [job_box_name(st.job_id), rep_box_name(st.provider)]
        if pioneer:  # a settlement's report credits the provider and may record the pioneer
            boxes.append(pioneer_box_name(st.cell, st.kind))
        else:  # a rejection also counts against the client (8 references at most: a third
            # party's claim needs client, provider, escrow, Template, NFT + 3 boxes)
            boxes.append(rep_box_name(st.client))
        return {
            "st": st,
            "accounts": accounts,
            "assets": [st.nft] if st.nft else None,
            "template_boxes": boxes,
        }

    # -- job methods ----------------------------------------------------------------------
    # Every ABI method a client sends has an `add_<method>(atc, ...)` builder composing the
    # group the contract documents (`add_fund`, `add_delivery` - prepare_delivery + deliver -,
    # `add_confirm`, `add_claim`, `add_collect`, `add_return_nft`, `add_reject`,
    # `add_liquidate`); the typed methods send them. `create` / `delete` are the Template's
    # inner calls (award, close_job).
    def fund(self, client: Signer, escrow: Signer, amount: int | None = None) -> CallResult:
        """Fund a fresh escrow with price + its min balance (+ the rekey fee) and rekey it to
        the Job app in the same group."""
        return self.send(self.add_fund, client, escrow, self.state(), amount)

    def add_fund(
        self,
        atc: AtomicTransactionComposer,
        client: Signer,
        escrow: Signer,
        st: JobState,
        amount: int | None = None,
    ) -> None:
        """[pay client->escrow (skipped for amount 0), appl fund, pay escrow->escrow 0 rekey_to
        the Job] into `atc`: the Job checks the escrow before it is rekeyed (own key, plain)."""
        sp = suggested(self.algod)
        if amount is None:
            amount = st.price + 100_000 + sp.fee  # type: ignore[operator]
        if amount > 0:
            pay = transaction.PaymentTxn(client.address, sp, escrow.address, amount)
            atc.add_transaction(twsig(pay, client))
        self.add_call(atc, client, "fund", [], st=st, accounts=[escrow.address])
        rekey = transaction.PaymentTxn(escrow.address, sp, escrow.address, 0, rekey_to=self.address)
        atc.add_transaction(twsig(rekey, escrow))

    def deliver(self, provider: Signer, asset_id: int) -> CallResult:
        """Opt the Job in to the NFT (provider pays the MBR) and transfer it, one group."""
        return self.send(self.add_delivery, provider, asset_id, self.state())

    def add_delivery(
        self, atc: AtomicTransactionComposer, provider: Signer, asset_id: int, st: JobState
    ) -> None:
        """[pay opt-in MBR, appl prepare_delivery, axfer NFT, appl deliver] into `atc`.

        A map the provider did not mint itself (bought on the resale market) is checked by
        an inner call to the Template against the pioneer registry: one more inner txn to pay
        and the pioneer box of the job's (cell, kind) to reference."""
        sp = suggested(self.algod)
        bought = asset_creator(self.algod, asset_id) != provider.address
        mbr = transaction.PaymentTxn(provider.address, sp, self.address, ASSET_OPTIN_MBR)
        self.add_call(
            atc,
            provider,
            "prepare_delivery",
            [twsig(mbr, provider), asset_id],
            inner=INNER["prepare"] + (1 if bought else 0),
            st=st,
            template_boxes=[pioneer_box_name(st.cell, st.kind)] if bought else None,
        )
        xfer = transaction.AssetTransferTxn(provider.address, sp, self.address, 1, asset_id)
        self.add_call(atc, provider, "deliver", [twsig(xfer, provider)], st=st, assets=[asset_id])

    def _add_settlement(
        self,
        atc: AtomicTransactionComposer,
        who: Signer,
        method: str,
        st: JobState,
        args: list[Any],
        *,
        pioneer: bool,
    ) -> None:
        """[appl <method>(args)] with the references of a settlement (`settle_refs`)."""
        refs = self.settle_refs(st, who.address, pioneer=pioneer)
        self.add_call(atc, who, method, args, inner=INNER[method], **refs)

    def confirm(self, client: Signer, rating: int = 5) -> CallResult:
        """Accept the delivery (opting the client in to the NFT in the same group if needed)."""
        return self.send(self.add_confirm, client, self.state(), rating)

    def add_confirm(
        self, atc: AtomicTransactionComposer, client: Signer, st: JobState, rating: int = 5
    ) -> None:
        """[axfer client opt-in to the NFT (if not yet), appl confirm(rating)] into `atc`."""
        self._add_opt_in(atc, client, st)
        self._add_settlement(atc, client, "confirm", st, [rating], pioneer=True)

    def _add_opt_in(self, atc: AtomicTransactionComposer, client: Signer, st: JobState) -> None:
        """The client's opt-in to the NFT, unless it is opted in already."""
        if asset_holding(self.algod, client.address, st.nft) is None:
            sp = suggested(self.algod)
            optin = transaction.AssetTransferTxn(client.address, sp, client.address, 0, st.nft)
            atc.add_transaction(twsig(optin, client))

    def claim(self, who: Signer) -> CallResult:
        """Settle after the review window; anyone may (usually the provider)."""
        return self.send(self.add_claim, who, self.state())

    def add_claim(self, atc: AtomicTransactionComposer, who: Signer, st: JobState) -> None:
        """[appl claim()] by anyone after the review window: pays the provider."""
        self._add_settlement(atc, who, "claim", st, [], pioneer=True)

    def return_nft(self, who: Signer) -> CallResult:
        """Anyone, after the collection window of a settled job whose client never collected
        the NFT: NFT (and opt-in MBR) back to the provider, or to the asset's creator."""
        return self.send(self.add_return_nft, who, self.state())

    def add_return_nft(self, atc: AtomicTransactionComposer, who: Signer, st: JobState) -> None:
        """[appl return_nft()] by anyone: the parties and the NFT, no Template box."""
        refs = self.settle_refs(st, who.address, pioneer=False)
        refs.pop("template_boxes")
        self.add_call(atc, who, "return_nft", [], inner=INNER["return"], **refs)

    def reject(self, client: Signer, reason: str) -> CallResult:
        return self.send(self.add_reject, client, self.state(), reason)

    def add_reject(
        self, atc: AtomicTransactionComposer, client: Signer, st: JobState, reason: str
    ) -> None:
        """[appl reject(reason)] by the client within the review window."""
        self._add_settlement(atc, client, "reject", st, [reason], pioneer=False)

    def liquidate(self, who: Signer) -> CallResult:
        return self.send(self.add_liquidate, who, self.state())

    def add_liquidate(self, atc: AtomicTransactionComposer, who: Signer, st: JobState) -> None:
        """[appl liquidate()] by anyone after the execution deadline without a delivery."""
        self._add_settlement(atc, who, "liquidate", st, [], pioneer=False)

    def collect_nft(self, client: Signer) -> CallResult:
        return self.send(self.add_collect, client, self.state())

    def add_collect(self, atc: AtomicTransactionComposer, client: Signer, st: JobState) -> None:
        """[opt in (if needed), appl collect_nft] into `atc`."""
        self._add_opt_in(atc, client, st)
        self.add_call(
            atc,
            client,
            "collect_nft",
            [],
            inner=INNER["collect"],
            st=st,
            accounts=[st.provider],
            assets=[st.nft],
        )


def asset_creator(algod: AlgodClient, asset_id: int) -> str:
    """Creator address of an ASA (an unknown asset raises algod's 404)."""
    info: Any = algod.asset_info(asset_id)
    return str(info["params"]["creator"])
