"""Execution of an awarded job: the client funds a fresh escrow and rekeys it to the Job, the
provider delivers the map NFT (opt-in and transfer in one group)."""

from pyteal import (
    AccountParam,
    And,
    AssetParam,
    BytesZero,
    Concat,
    Expr,
    Extract,
    Global,
    Gtxn,
    If,
    Int,
    Itob,
    Len,
    Seq,
    Substring,
    Txn,
    TxnType,
    abi,
)
from pyteal import Bytes as PtBytes

from mob.contracts.constants import MAX_UNIT_NAME, Status
from mob.contracts.programs.job.state import DELIVER_SIGNATURE, check_registered_map, state
from mob.contracts.programs.pyteal_lib import (
    NOW,
    SELF,
    S,
    abi_string,
    check_incoming_payment,
    emit,
    guard,
    next_call_is,
    opt_in_asset,
    rule,
    sized,
    val,
)


# fund --------------------------------------------------------------------------------------
#   [0] pay   client -> escrow          price + min balance + the rekey's fee (optional if
#                                       the escrow is pre-funded)
#   [1] appl  fund()                    (this)                        sender: the client
#   [2] pay   escrow -> escrow          0, rekey_to = Job address (signed by the escrow key)
# rules: fund_by_client fund_status_awarded fund_before_deadline rekey_in_group
#   rekey_self_payment rekey_amount_zero rekey_close_to_zero rekey_to_app escrow_fresh
#   escrow_own_key escrow_plain escrow_balance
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
        rule(state.status.get() == S(Status.AWARDED), "fund_status_awarded"),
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
        state.status.set(S(Status.FUNDED)),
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


# prepare_delivery --------------------------------------------------------------------------
#   [0] pay   provider -> Job           NFT opt-in MBR
#   [1] appl  prepare_delivery(mbr, nft)   (this)      fee: + 1 inner (opt-in), + 1 for a
#                                          bought map (inner Template.check_map, box: pioneer)
#   [2] axfer provider -> Job           nft, 1
#   [3] appl  deliver(axfer)
# rules: deliver_by_provider deliver_status_funded deliver_before_deadline deliver_once
#   mbr_type mbr_receiver mbr_sender mbr_rekey_to_zero mbr_close_to_zero deliver_in_group
#   nft_total_one nft_decimals_zero nft_no_clawback nft_no_freeze nft_metadata_hash
#   nft_url_length nft_url_ipfs nft_url_arc3 nft_unit_name_cell mbr_amount
#   (Template, bought map: map_registered)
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
        rule(state.status.get() == S(Status.FUNDED), "deliver_status_funded"),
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


# deliver -----------------------------------------------------------------------------------
#   [0] pay   provider -> Job           (see prepare_delivery)
#   [1] appl  prepare_delivery(mbr, nft)
#   [2] axfer provider -> Job           nft, 1
#   [3] appl  deliver(axfer)            (this): FUNDED -> DELIVERED, the review starts
# rules: deliver_by_provider deliver_status_funded deliver_before_deadline deliver_prepared
#   nft_asset nft_receiver nft_amount nft_sender nft_close_to_zero nft_rekey_to_zero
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
        rule(state.status.get() == S(Status.FUNDED), "deliver_status_funded"),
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
        state.status.set(S(Status.DELIVERED)),
        emit(
            "Delivered",
            Itob(state.job_id.get()),
            Itob(state.nft.get()),
            PtBytes("base16", "0012"),  # ABI head offset of the string (8 + 8 + 2)
            abi_string(state.cid.get()),
        ),
    )
