"""JobContract: one app per awarded job (thesis 4.2.3 / 4.4.3, Algorithm 2 "sign; execute;
verify; pay and transfer, else liquidate").

It is created only by the Template (inner application create in `award`), which funds it with
the winner's collateral plus the account minimum balance. The Job then

* waits for the client's escrow: a fresh account funded with the price and **rekeyed to the
  Job app address** in the `fund` group. From then on only this program can move the escrow,
  so paying the provider on confirmation is atomic and needs no further client signature
  (the thesis: "only considered ready for execution once [the contract] receives the rekey
  power");
* receives the map NFT (ARC-3 ASA, total 1) from the provider: one it minted (make), or the
  cell's registered map it bought on the Template's resale market (buy);
* settles exactly once: confirm / claim (provider paid, NFT to client, collateral back),
  reject (NFT back, collateral to client), liquidate (no delivery: collateral to client) or
  lapse (client never funded: collateral back to the provider). Each settlement reports to the
  Template by an inner app call so reputation and the pioneer registry are updated on chain.

Map *content* cannot be checked here (the AVM cannot read IPFS): the client verifies the map
off chain and then confirms or rejects; the contract only checks the NFT's shape.

State machine: AWARDED -> FUNDED -> DELIVERED -> SETTLED | REJECTED ; FUNDED -> LIQUIDATED ;
AWARDED -> LAPSED. The NFT opt-in and its transfer happen in one group (`deliver_in_group`),
so a FUNDED Job never holds an asset the provider could destroy and liquidation always pays
the client. An NFT the client never collects after a settlement goes back to the provider
(or its creator) after the collection window (`return_nft`), so the Job can always be
closed. Every status change is guarded by an assert on the current status, so no transition
can be replayed. No update; delete only by the Template once final and empty.
"""

from typing import Literal

from algosdk import abi as sdk_abi
from beaker import Application, BuildOptions, GlobalStateValue
from pyteal import (
    AccountParam,
    And,
    AssetHolding,
    AssetParam,
    BytesZero,
    Concat,
    Err,
    Expr,
    Extract,
    Global,
    Gtxn,
    If,
    InnerTxnBuilder,
    Int,
    Itob,
    Len,
    MaybeValue,
    Or,
    Seq,
    Substring,
    TealType,
    Txn,
    TxnField,
    TxnType,
    abi,
)
from pyteal import Bytes as PtBytes

from mob.contracts.constants import AVM_VERSION, MAX_RATING, MAX_REASON_LEN, MAX_UNIT_NAME, Status
from mob.contracts.programs.pyteal_lib import (
    abi_string,
    asset_send,
    check_incoming_payment,
    close_account,
    emit,
    guard,
    next_call_is,
    opt_in_asset,
    pay,
    rule,
    sized,
)

REPORT_SIGNATURE = "report(uint64,uint64,uint64,uint64)void"
DELIVER_SIGNATURE = "deliver(axfer)void"
CHECK_MAP_SIGNATURE = "check_map(uint64,uint64,uint64)void"


class JobState:
    template = GlobalStateValue(TealType.uint64, descr="creating Template app id")
    job_id = GlobalStateValue(TealType.uint64)
    client = GlobalStateValue(TealType.bytes)
    provider = GlobalStateValue(TealType.bytes)
    sponsor = GlobalStateValue(TealType.bytes, descr="paid the Job's creation MBR; gets it back")
    price = GlobalStateValue(TealType.uint64)
    collateral = GlobalStateValue(TealType.uint64)
    escrow = GlobalStateValue(TealType.bytes, descr="client escrow rekeyed to this app")
    spec_hash = GlobalStateValue(TealType.bytes)
    cell = GlobalStateValue(TealType.uint64)
    kind = GlobalStateValue(TealType.uint64)
    unit_name = GlobalStateValue(TealType.bytes, descr="expected NFT unit name, zero padded")
    exec_deadline = GlobalStateValue(
        TealType.uint64, descr="funding deadline while AWARDED; execution deadline once FUNDED"
    )
    exec_duration = GlobalStateValue(
        TealType.uint64, descr="execution window the provider bid for, counted from funding"
    )
    review_window = GlobalStateValue(TealType.uint64)
    review_deadline = GlobalStateValue(
        TealType.uint64, descr="end of the review window; once SETTLED, of the NFT collection"
    )
    status = GlobalStateValue(TealType.uint64)
    nft = GlobalStateValue(TealType.uint64)
    held_mbr = GlobalStateValue(TealType.uint64, descr="NFT opt-in MBR paid by the provider")
    cid = GlobalStateValue(TealType.bytes)
    rating = GlobalStateValue(TealType.uint64)


state = JobState()
app = Application(
    "MobJob",
    descr="Escrowed execution of one awarded job (collateral, rekeyed escrow, NFT delivery).",
    state=state,
    build_options=BuildOptions(avm_version=AVM_VERSION),
)

NOW = Global.latest_timestamp()
SELF = Global.current_application_address()


def val(mv: MaybeValue) -> Expr:
    return Seq(mv, mv.value())


def exists(mv: MaybeValue) -> Expr:
    return Seq(mv, mv.hasValue())


def call_template(signature: str, *args: Expr) -> Expr:
    """Inner ABI call of the creating Template (uint64 arguments; the outer call pays the fee)."""
    sel = sdk_abi.Method.from_signature(signature).get_selector()
    return InnerTxnBuilder.Execute(
        {
            TxnField.type_enum: TxnType.ApplicationCall,
            TxnField.application_id: state.template.get(),
            TxnField.application_args: [PtBytes(sel), *(Itob(a) for a in args)],
            TxnField.fee: Int(0),
        }
    )


def report_to_template(outcome: Expr, rating: Expr) -> Expr:
    """Inner call Template.report(job_id, outcome, rating, nft): reputation + pioneer registry.
    The Template authenticates us by `Global.caller_app_id` against the app id it recorded."""
    return call_template(REPORT_SIGNATURE, state.job_id.get(), outcome, rating, state.nft.get())


def check_registered_map(asset: Expr) -> Expr:
    """Inner call Template.check_map(asset, cell, kind): fails the whole group (rule
    `map_registered`) unless `asset` is the registry's map of this job's (cell, kind)."""
    return call_template(CHECK_MAP_SIGNATURE, asset, state.cell.get(), state.kind.get())


def release_nft(to: Expr) -> Expr:
    """Send the NFT and close the Job's holding (frees the opt-in MBR, refunded to the
    provider who paid it)."""
    return Seq(
        asset_send(state.nft.get(), to, Int(1), close_to=to),
        refund_held_mbr(),
    )


def nft_back_to() -> Expr:
    """Where a returned NFT goes: the provider while it can receive it, else the asset's
    creator. A creator can never opt out of its own asset, so this transfer cannot fail; a
    provider that *bought* the map could opt out and so block reject / liquidate if the NFT
    had to go to it (the creator of a made map is the provider: no difference there)."""
    return If(
        exists(AssetHolding.balance(state.provider.get(), state.nft.get())),
        state.provider.get(),
        val(AssetParam.creator(state.nft.get())),
    )


def refund_held_mbr() -> Expr:
    return Seq(
        If(state.held_mbr.get() > Int(0)).Then(
            pay(state.provider.get(), state.held_mbr.get()),
        ),
        state.held_mbr.set(Int(0)),
    )


def close_escrow() -> Expr:
    """Final close of the rekeyed escrow to the client: remainder and minimum balance go back,
    and closing the account clears its auth address (the key is handed back)."""
    return close_account(state.escrow.get(), state.client.get())


@app.create
@sized
def create(
    job_id: abi.Uint64,
    client: abi.Address,
    provider: abi.Address,
    sponsor: abi.Address,
    price: abi.Uint64,
    collateral: abi.Uint64,
    spec_hash: abi.StaticBytes[Literal[32]],
    cell: abi.Uint64,
    kind: abi.Uint64,
    exec_deadline: abi.Uint64,
    exec_duration: abi.Uint64,
    review_window: abi.Uint64,
    unit_name: abi.StaticBytes[Literal[8]],
) -> Expr:
    """Group: [Template appl award -> inner appl create (this)].
    Should fail if: not created by an application (a Job must be minted by the Template)."""
    return Seq(
        guard(),
        rule(Global.caller_app_id() != Int(0), "create_by_template"),
        state.template.set(Global.caller_app_id()),
        state.job_id.set(job_id.get()),
        state.client.set(client.get()),
        state.provider.set(provider.get()),
        state.sponsor.set(sponsor.get()),
        state.price.set(price.get()),
        state.collateral.set(collateral.get()),
        state.spec_hash.set(spec_hash.get()),
        state.cell.set(cell.get()),
        state.kind.set(kind.get()),
        state.exec_deadline.set(exec_deadline.get()),
        state.exec_duration.set(exec_duration.get()),
        state.review_window.set(review_window.get()),
        state.unit_name.set(unit_name.get()),
        state.review_deadline.set(Int(0)),
        state.status.set(Int(Status.AWARDED.value)),
        state.nft.set(Int(0)),
        state.held_mbr.set(Int(0)),
        state.escrow.set(Global.zero_address()),
        state.cid.set(PtBytes("")),
        state.rating.set(Int(0)),
    )


@app.update(bare=True)
def update() -> Expr:
    """Should fail always: the code of a running job never changes."""
    # `err` after the named rule: tealer sees the path end in failure
    return Seq(rule(Int(0), "no_update"), Err())


@app.delete(bare=True)
def delete() -> Expr:
    """Group: [Template appl close_job -> inner appl delete (this) -> inner pay close to sponsor].
    Should fail if: not called by the Template, job not final, NFT holding still open."""
    # tealer: unprotected-deletable, is-deletable - deliberate. Deletion is reachable only as
    # an inner call of the creating Template (caller app id, not the creator *address*, which
    # tealer looks for), only once the job is final and the NFT holding is closed; the
    # account's remainder goes to the fixed sponsor. It returns the Job's MBR.
    st = state.status.get()
    return Seq(
        guard(),
        rule(Global.caller_app_id() == state.template.get(), "delete_by_template"),
        rule(st >= Int(Status.SETTLED.value), "delete_when_final"),
        rule(val(_total_assets()) == Int(0), "delete_when_empty"),
        close_account(SELF, state.sponsor.get()),
    )


def _total_assets() -> MaybeValue:
    return AccountParam.totalAssets(SELF)


@app.external
@sized
def fund() -> Expr:
    """Group: [pay client->escrow (price + min balance + the rekey fee, optional if
               pre-funded), appl fund(), pay escrow->escrow 0 rekey_to=Job address (signed
               by the escrow key)].
    The rekey comes *after* this call so that the escrow is checked before it is rekeyed: it
    must sign with its own key (auth address zero), which no application account can do - an
    app account could otherwise be the escrow, create a box after delivery and so make the
    final close of the escrow (and every settlement) fail for good (issue 12, re-audit F1).
    The execution window starts when the job is funded: a client that funds just before the
    requested deadline cannot leave the provider without time to deliver (re-audit F2).
    Should fail if: caller is not the client; status is not AWARDED; execution deadline passed;
    the next transaction is not a payment from the escrow to itself of 0 with no close and
    rekey_to this app; the escrow is the client, the provider or the app; the escrow is
    already rekeyed (or is an app account); the escrow holds assets, apps or local state (min
    balance above the base); balance below price + min balance + the rekey's fee."""
    i = Txn.group_index() + Int(1)
    r = Gtxn[i]
    escrow = r.sender()
    return Seq(
        guard(),
        rule(Txn.sender() == state.client.get(), "fund_by_client"),
        rule(state.status.get() == Int(Status.AWARDED.value), "fund_status_awarded"),
        rule(state.exec_deadline.get() > NOW, "fund_before_deadline"),
        # a separate assert first: `gtxns` past the group's end would panic unnamed
        rule(i < Global.group_size(), "rekey_in_group"),
        rule(r.type_enum() == TxnType.Payment, "rekey_in_group"),
        rule(r.receiver() == escrow, "rekey_self_payment"),
        rule(r.amount() == Int(0), "rekey_amount_zero"),
        rule(r.close_remainder_to() == Global.zero_address(), "rekey_close_to_zero"),
        rule(r.rekey_to() == SELF, "rekey_to_app"),
        rule(
            And(escrow != state.client.get(), escrow != state.provider.get(), escrow != SELF),
            "escrow_fresh",
        ),
        # before the rekey: signed by its own key, so neither rekeyed elsewhere nor an app
        # account (whose program could raise its min balance with boxes after delivery)
        rule(val(AccountParam.authAddr(escrow)) == Global.zero_address(), "escrow_own_key"),
        rule(val(AccountParam.minBalance(escrow)) == Global.min_balance(), "escrow_plain"),
        rule(
            val(AccountParam.balance(escrow))
            >= state.price.get() + val(AccountParam.minBalance(escrow)) + r.fee(),
            "escrow_balance",
        ),
        state.escrow.set(escrow),
        state.status.set(Int(Status.FUNDED.value)),
        # the provider gets the whole execution window it bid for, counted from now
        state.exec_deadline.set(NOW + state.exec_duration.get()),
        # what the escrow holds once the rekey (next) has paid its fee
        emit(
            "Funded",
            Itob(state.job_id.get()),
            escrow,
            Itob(val(AccountParam.balance(escrow)) - r.fee()),
        ),
    )


@app.external
@sized
def prepare_delivery(mbr: abi.PaymentTransaction, nft: abi.Asset) -> Expr:
    """Group: [pay provider->Job (opt-in MBR), appl prepare_delivery(mbr, nft),
               axfer provider->Job nft 1, appl deliver(axfer)].
    Opts the Job in to the NFT after checking its ARC-3 shape.
    Should fail if: caller is not the provider; status is not FUNDED; deadline passed; an NFT
    was already prepared; payment not to the app / not from the provider / rekey or close set;
    asset total != 1, decimals != 0, URL not `ipfs://<cid>#arc3`, metadata hash missing,
    clawback or freeze set, unit name not the job's cell name; payment below the opt-in MBR
    measured on chain; not created by the provider and not the registered map of the job's
    (cell, kind) (Template rule `map_registered`; box ref: the pioneer box, fee: +1 inner);
    the transaction two places later is not `deliver` on this app (`deliver_in_group`)."""
    a = nft.asset_id()
    url = AssetParam.url(a)
    unit = AssetParam.unitName(a)
    mhash = AssetParam.metadataHash(a)
    creator = AssetParam.creator(a)
    before = AccountParam.minBalance(SELF)
    after = AccountParam.minBalance(SELF)
    p = mbr.get()
    return Seq(
        guard(),
        rule(Txn.sender() == state.provider.get(), "deliver_by_provider"),
        rule(state.status.get() == Int(Status.FUNDED.value), "deliver_status_funded"),
        rule(state.exec_deadline.get() >= NOW, "deliver_before_deadline"),
        rule(state.nft.get() == Int(0), "deliver_once"),
        check_incoming_payment(p, state.provider.get(), "mbr"),
        # opt-in, transfer and deliver in one group: a Job never holds an empty holding of an
        # asset the provider could destroy, which made liquidation fail forever (issue 12)
        next_call_is(DELIVER_SIGNATURE, "deliver_in_group"),
        rule(val(AssetParam.total(a)) == Int(1), "nft_total_one"),
        rule(val(AssetParam.decimals(a)) == Int(0), "nft_decimals_zero"),
        # made or bought (thesis Algorithm 1): an NFT the provider minted itself, or the
        # registered map of this cell it bought on the resale market (checked by the Template)
        creator,
        If(creator.value() != state.provider.get()).Then(check_registered_map(a)),
        rule(val(AssetParam.clawback(a)) == Global.zero_address(), "nft_no_clawback"),
        rule(val(AssetParam.freeze(a)) == Global.zero_address(), "nft_no_freeze"),
        mhash,
        rule(
            And(Len(mhash.value()) == Int(32), mhash.value() != BytesZero(Int(32))),
            "nft_metadata_hash",
        ),
        url,
        rule(Len(url.value()) > Int(12), "nft_url_length"),
        rule(Extract(url.value(), Int(0), Int(7)) == PtBytes("ipfs://"), "nft_url_ipfs"),
        rule(
            Substring(url.value(), Len(url.value()) - Int(5), Len(url.value())) == PtBytes("#arc3"),
            "nft_url_arc3",
        ),
        unit,
        rule(
            And(
                Len(unit.value()) > Int(0),
                Concat(unit.value(), BytesZero(Int(MAX_UNIT_NAME) - Len(unit.value())))
                == state.unit_name.get(),
            ),
            "nft_unit_name_cell",
        ),
        before,
        opt_in_asset(a),
        after,
        rule(p.amount() >= after.value() - before.value(), "mbr_amount"),
        state.nft.set(a),
        state.held_mbr.set(p.amount()),
    )


@app.external
@sized
def deliver(nft_xfer: abi.AssetTransferTransaction) -> Expr:
    """Group: see prepare_delivery; this call checks the NFT transfer and starts the review.
    Should fail if: caller is not the provider; status is not FUNDED; deadline passed; no NFT
    prepared; transfer of another asset / not to the app / amount != 1 / not from the provider
    / close-to or rekey set."""
    x = nft_xfer.get()
    url = AssetParam.url(state.nft.get())
    return Seq(
        guard(),
        rule(Txn.sender() == state.provider.get(), "deliver_by_provider"),
        rule(state.status.get() == Int(Status.FUNDED.value), "deliver_status_funded"),
        rule(state.exec_deadline.get() >= NOW, "deliver_before_deadline"),
        rule(state.nft.get() != Int(0), "deliver_prepared"),
        rule(x.xfer_asset() == state.nft.get(), "nft_asset"),
        rule(x.asset_receiver() == SELF, "nft_receiver"),
        rule(x.asset_amount() == Int(1), "nft_amount"),
        rule(x.sender() == state.provider.get(), "nft_sender"),
        rule(x.asset_close_to() == Global.zero_address(), "nft_close_to_zero"),
        rule(x.rekey_to() == Global.zero_address(), "nft_rekey_to_zero"),
        url,
        # the CID is the URL between "ipfs://" and "#arc3": one source of truth
        state.cid.set(Substring(url.value(), Int(7), Len(url.value()) - Int(5))),
        state.review_deadline.set(NOW + state.review_window.get()),
        state.status.set(Int(Status.DELIVERED.value)),
        emit(
            "Delivered",
            Itob(state.job_id.get()),
            Itob(state.nft.get()),
            PtBytes("base16", "0012"),  # ABI head offset of the string (8 + 8 + 2)
            abi_string(state.cid.get()),
        ),
    )


def _client_opted_in() -> Expr:
    return exists(AssetHolding.balance(state.client.get(), state.nft.get()))


def settle(rating: Expr) -> Expr:
    """Collateral back to the provider, the price from the escrow, close the escrow to the
    client, NFT to the client (when it can receive it) and the opt-in MBR to the provider,
    report."""
    return Seq(
        state.status.set(Int(Status.SETTLED.value)),  # effects before interactions
        state.rating.set(rating),
        # the client may collect an NFT it was not opted in to until then (return_nft)
        state.review_deadline.set(NOW + state.review_window.get()),
        # the collateral first: it is at least the minimum balance (Template rule), so it
        # reaches even a provider that closed its account, which then can receive any price
        pay(state.provider.get(), state.collateral.get()),
        pay(state.provider.get(), state.price.get(), sender=state.escrow.get()),
        close_escrow(),
        # pull over push: a client that has not opted in must not block the provider's claim;
        # the NFT then waits in the Job until the client calls collect_nft
        If(_client_opted_in()).Then(release_nft(state.client.get())),
        report_to_template(Int(Status.SETTLED.value), rating),
        emit(
            "Settled",
            Itob(state.job_id.get()),
            Itob(Int(Status.SETTLED.value)),
            Itob(rating),
        ),
    )


@app.external
@sized
def confirm(rating: abi.Uint64) -> Expr:
    """Group: [axfer client opt-in to the NFT (if not yet), appl confirm(rating)];
    outer fee covers 6 inner txns (pay, close, axfer, pay MBR, pay collateral, appl report).
    Should fail if: caller is not the client; status is not DELIVERED; review window over;
    rating not in 1..5; client not opted in to the NFT; already settled (status)."""
    return Seq(
        guard(),
        rule(Txn.sender() == state.client.get(), "confirm_by_client"),
        rule(state.status.get() == Int(Status.DELIVERED.value), "confirm_status_delivered"),
        rule(state.review_deadline.get() >= NOW, "confirm_in_window"),
        rule(And(rating.get() >= Int(1), rating.get() <= Int(MAX_RATING)), "rating_range"),
        rule(_client_opted_in(), "client_opted_in"),
        settle(rating.get()),
    )


@app.external
@sized
def claim() -> Expr:
    """Group: [appl claim()] by anyone after the review window (the client stayed silent):
    a provider that never claims must not keep the client's escrow locked.
    Should fail if: status is not DELIVERED (double claim / after confirm); still inside the
    review window."""
    return Seq(
        guard(),
        rule(state.status.get() == Int(Status.DELIVERED.value), "claim_status_delivered"),
        rule(state.review_deadline.get() < NOW, "claim_after_window"),
        settle(Int(0)),
    )


@app.external
@sized
def collect_nft() -> Expr:
    """Group: [axfer client opt-in, appl collect_nft()] after a claim while not opted in.
    Should fail if: caller is not the client; job not SETTLED; NFT no longer held."""
    held = AssetHolding.balance(SELF, state.nft.get())
    return Seq(
        guard(),
        rule(Txn.sender() == state.client.get(), "collect_by_client"),
        rule(state.status.get() == Int(Status.SETTLED.value), "collect_status_settled"),
        rule(exists(held), "collect_nft_held"),
        release_nft(state.client.get()),
    )


@app.external
@sized
def return_nft() -> Expr:
    """Group: [appl return_nft()] by anyone once the collection window after a settlement is
    over and the client never collected the NFT: it goes back to the provider (or its
    creator, see `nft_back_to`) with the opt-in MBR, so `close_job` can return the sponsor's
    MBR. Should fail if: job not SETTLED; NFT no longer held; collection window running."""
    held = AssetHolding.balance(SELF, state.nft.get())
    return Seq(
        guard(),
        rule(state.status.get() == Int(Status.SETTLED.value), "return_status_settled"),
        rule(exists(held), "return_nft_held"),
        rule(state.review_deadline.get() < NOW, "return_after_window"),
        release_nft(nft_back_to()),
    )


@app.external
@sized
def reject(reason: abi.String) -> Expr:
    """Group: [appl reject(reason)] by the client within the review window.
    NFT back to the provider (who made or bought it; to its creator if the provider opted out),
    escrow closed to the client, collateral to the client as compensation (thesis 4.4.3); both reputations updated so abuse is visible.
    Should fail if: caller is not the client; status is not DELIVERED; window over; reason
    longer than 256 bytes."""
    return Seq(
        guard(),
        rule(Txn.sender() == state.client.get(), "reject_by_client"),
        rule(state.status.get() == Int(Status.DELIVERED.value), "reject_status_delivered"),
        rule(state.review_deadline.get() >= NOW, "reject_in_window"),
        rule(Len(reason.get()) <= Int(MAX_REASON_LEN), "reason_length"),
        state.status.set(Int(Status.REJECTED.value)),
        release_nft(nft_back_to()),
        close_escrow(),
        pay(state.client.get(), state.collateral.get()),
        report_to_template(Int(Status.REJECTED.value), Int(0)),
        emit(
            "Rejected",
            Itob(state.job_id.get()),
            PtBytes("base16", "000a"),
            abi_string(reason.get()),
        ),
    )


@app.external
@sized
def liquidate() -> Expr:
    """Group: [appl liquidate()] by anyone after the execution deadline without delivery.
    FUNDED: escrow and collateral to the client (provider failed). AWARDED (the client never
    funded): collateral back to the provider, nobody is blamed (LAPSED).
    Should fail if: deadline not passed; status not AWARDED or FUNDED (delivered or final)."""
    st = state.status.get()
    funded = st == Int(Status.FUNDED.value)
    return Seq(
        guard(),
        rule(state.exec_deadline.get() < NOW, "liquidate_after_deadline"),
        rule(Or(st == Int(Status.AWARDED.value), funded), "liquidate_status"),
        # no NFT here: prepare_delivery only runs in the group that delivers (DELIVERED)
        If(funded)
        .Then(
            Seq(
                state.status.set(Int(Status.LIQUIDATED.value)),
                close_escrow(),
                pay(state.client.get(), state.collateral.get()),
            )
        )
        .Else(
            Seq(
                state.status.set(Int(Status.LAPSED.value)),
                pay(state.provider.get(), state.collateral.get()),
            )
        ),
        report_to_template(state.status.get(), Int(0)),
        emit("Liquidated", Itob(state.job_id.get()), Itob(state.status.get())),
    )
