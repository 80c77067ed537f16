"""Resale of registered map NFTs: a holder lists one (two calls in one group), a buyer buys it
(the pioneer earns a commission, credited), the seller delists it."""

from pyteal import (
    And,
    App,
    AssetHolding,
    Btoi,
    Concat,
    Expr,
    Global,
    Int,
    Itob,
    Not,
    Pop,
    ScratchVar,
    Seq,
    TealType,
    Txn,
    abi,
)

from mob.contracts.constants import BPS, LISTING_BOX, MAX_PRICE, PIONEER_BOX
from mob.contracts.programs.pyteal_lib import (
    SELF,
    asset_send,
    check_incoming_payment,
    emit,
    exists,
    get_bytes,
    get_u64,
    guard,
    min_balance,
    next_call_is,
    opt_in_asset,
    pay,
    rule,
    set_bytes,
    set_u64,
    sized,
)
from mob.contracts.programs.template.state import (
    credit,
    ensure_rep,
    listing_name,
    params_current,
    pioneer_name,
    state,
)

LIST_NFT_SIGNATURE = "list_nft(axfer,uint64)void"


# prepare_listing ---------------------------------------------------------------------------
#   [0] pay   seller -> Template        asset opt-in + listing box MBR (surplus credited)
#   [1] appl  prepare_listing(mbr, nft, cell, kind, params_version)  (this)  fee: + 1 inner
#   [2] axfer seller -> Template        nft, 1
#   [3] appl  list_nft(axfer, price)
# rules: pay_type pay_receiver pay_sender pay_rekey_to_zero pay_close_to_zero params_current
#   list_by_owner list_registered_nft listing_free list_in_group pay_covers_mbr
@sized
def prepare_listing(
    mbr: abi.PaymentTransaction,
    nft: abi.Asset,
    cell: abi.Uint64,
    kind: abi.Uint64,
    params_version: abi.Uint64,
) -> Expr:
    """Group: [pay seller->Template (opt-in + listing box MBR), appl prepare_listing,
           axfer seller->Template nft 1, appl list_nft(axfer, price)].
    Should fail if: payment checks; `params_version` is not the Template's (the commission
    changed since the seller read it); caller does not hold the NFT; (cell, kind) has no
    pioneer or its NFT is another asset; the NFT is already listed; the transaction two
    places later is not list_nft on this app; payment below the measured MBR."""
    p = mbr.get()
    a = nft.asset_id()
    before = ScratchVar(TealType.uint64)
    delta = ScratchVar(TealType.uint64)
    pname = pioneer_name(cell.get(), kind.get())
    held = AssetHolding.balance(Txn.sender(), a)
    return Seq(
        guard(),
        check_incoming_payment(p, Txn.sender(), "pay"),
        params_current(params_version),
        held,
        rule(And(held.hasValue(), held.value() == Int(1)), "list_by_owner"),
        rule(exists(App.box_length(pname)), "list_registered_nft"),
        rule(Btoi(get_bytes(pname, PIONEER_BOX, "asset")) == a, "list_registered_nft"),
        rule(Not(exists(App.box_length(listing_name(a)))), "listing_free"),
        # never a prepared-but-inactive listing box left behind: it would block the
        # next holder of the NFT from listing it (`listing_free`)
        next_call_is(LIST_NFT_SIGNATURE, "list_in_group"),
        before.store(min_balance()),
        opt_in_asset(a),
        App.box_put(
            listing_name(a),
            Concat(
                Txn.sender(),
                Itob(Int(0)),
                Itob(cell.get()),
                Itob(kind.get()),
                Itob(Int(0)),
                Itob(state.commission_bps.get()),
            ),
        ),
        ensure_rep(Txn.sender()),
        delta.store(min_balance() - before.load()),
        rule(p.amount() >= delta.load(), "pay_covers_mbr"),
        credit(Txn.sender(), p.amount() - delta.load()),
    )


# list_nft ----------------------------------------------------------------------------------
#   [0] pay   seller -> Template        (see prepare_listing)
#   [1] appl  prepare_listing(mbr, nft, cell, kind, params_version)
#   [2] axfer seller -> Template        nft, 1
#   [3] appl  list_nft(axfer, price)    (this)                    boxes: listing
# rules: listing_prepared list_by_seller listing_inactive nft_receiver nft_amount nft_sender
#   nft_close_to_zero nft_rekey_to_zero price_range
@sized
def list_nft(nft_xfer: abi.AssetTransferTransaction, price: abi.Uint64) -> Expr:
    """Group: see prepare_listing. Should fail if: no prepared listing for the asset;
    caller not the seller; already active; transfer not to the app / amount != 1 / from
    someone else / close-to or rekey set; price below the protocol minimum balance or above
    MAX_PRICE."""
    x = nft_xfer.get()
    name = ScratchVar(TealType.bytes)
    n = name.load()
    return Seq(
        guard(),
        name.store(listing_name(x.xfer_asset())),
        rule(exists(App.box_length(n)), "listing_prepared"),
        rule(get_bytes(n, LISTING_BOX, "seller") == Txn.sender(), "list_by_seller"),
        rule(get_u64(n, LISTING_BOX, "active") == Int(0), "listing_inactive"),
        rule(x.asset_receiver() == SELF, "nft_receiver"),
        rule(x.asset_amount() == Int(1), "nft_amount"),
        rule(x.sender() == Txn.sender(), "nft_sender"),
        rule(x.asset_close_to() == Global.zero_address(), "nft_close_to_zero"),
        rule(x.rekey_to() == Global.zero_address(), "nft_rekey_to_zero"),
        # at least the protocol minimum balance: the pioneer's commission is never 0 (below
        # 20 µAlgo at 500 bps it was) and the seller's proceeds can always be paid
        rule(
            And(price.get() >= Global.min_balance(), price.get() <= Int(MAX_PRICE)),
            "price_range",
        ),
        set_u64(n, LISTING_BOX, "price", price.get()),
        set_u64(n, LISTING_BOX, "active", Int(1)),
        emit("Listed", Itob(x.xfer_asset()), Txn.sender(), Itob(price.get())),
    )


# buy ---------------------------------------------------------------------------------------
#   [0] axfer buyer -> buyer            nft, 0 (opt-in, if needed)
#   [1] pay   buyer -> Template         the listed price
#   [2] appl  buy(pay, nft, seller)     fee: + 2 inner (axfer to the buyer, pay the seller)
#             boxes: listing, pioneer (cell, kind), pioneer rep
# rules: listing_active buy_seller buy_not_seller pay_type pay_receiver pay_sender
#   pay_rekey_to_zero pay_close_to_zero pay_price
@sized
def buy(pay_txn: abi.PaymentTransaction, nft: abi.Asset, seller: abi.Account) -> Expr:
    """Group: [axfer buyer opt-in (if needed), pay buyer->Template price,
           appl buy(pay, nft, seller)]; fee covers 2 inner txns (axfer, pay seller).
    Buyer receives the NFT, the seller the price minus the pioneer commission plus the
    freed listing MBR, the pioneer's commission is credited (pull: a closed pioneer
    account must not block sales).
    Should fail if: not actively listed; wrong seller account; buyer is the seller;
    payment checks; amount != price."""
    p = pay_txn.get()
    a = nft.asset_id()
    name = ScratchVar(TealType.bytes)
    price = ScratchVar(TealType.uint64)
    commission = ScratchVar(TealType.uint64)
    pioneer = ScratchVar(TealType.bytes)
    before = ScratchVar(TealType.uint64)
    n = name.load()
    return Seq(
        guard(),
        name.store(listing_name(a)),
        rule(exists(App.box_length(n)), "listing_active"),
        rule(get_u64(n, LISTING_BOX, "active") == Int(1), "listing_active"),
        rule(get_bytes(n, LISTING_BOX, "seller") == seller.address(), "buy_seller"),
        rule(Txn.sender() != seller.address(), "buy_not_seller"),
        check_incoming_payment(p, Txn.sender(), "pay"),
        price.store(get_u64(n, LISTING_BOX, "price")),
        rule(p.amount() == price.load(), "pay_price"),
        # price <= MAX_PRICE and bps <= 1e4: no overflow; floor favours the seller
        # the commission the seller agreed to when listing, not today's parameter
        commission.store(price.load() * get_u64(n, LISTING_BOX, "commission_bps") / Int(BPS)),
        pioneer.store(
            get_bytes(
                pioneer_name(get_u64(n, LISTING_BOX, "cell"), get_u64(n, LISTING_BOX, "kind")),
                PIONEER_BOX,
                "provider",
            )
        ),
        # the buyer record: the one provider besides the pioneer that may deliver this map
        set_bytes(
            pioneer_name(get_u64(n, LISTING_BOX, "cell"), get_u64(n, LISTING_BOX, "kind")),
            PIONEER_BOX,
            "buyer",
            Txn.sender(),
        ),
        before.store(min_balance()),
        asset_send(a, Txn.sender(), Int(1), close_to=Txn.sender()),
        Pop(App.box_delete(n)),
        pay(seller.address(), price.load() - commission.load() + before.load() - min_balance()),
        credit(pioneer.load(), commission.load()),
        emit(
            "Sold",
            Itob(a),
            seller.address(),
            Txn.sender(),
            Itob(price.load()),
            Itob(commission.load()),
        ),
    )


# delist ------------------------------------------------------------------------------------
#   [0] appl  delist(nft)     sender: the seller; fee: + 2 inner (axfer close, pay MBR)
#             boxes: listing
# rules: listing_prepared delist_by_seller
@sized
def delist(nft: abi.Asset) -> Expr:
    """Group: [appl delist(nft)] by the seller; NFT and MBR back.
    Should fail if: no listing; caller not the seller."""
    a = nft.asset_id()
    name = ScratchVar(TealType.bytes)
    before = ScratchVar(TealType.uint64)
    n = name.load()
    return Seq(
        guard(),
        name.store(listing_name(a)),
        rule(exists(App.box_length(n)), "listing_prepared"),
        rule(get_bytes(n, LISTING_BOX, "seller") == Txn.sender(), "delist_by_seller"),
        before.store(min_balance()),
        asset_send(a, Txn.sender(), get_u64(n, LISTING_BOX, "active"), close_to=Txn.sender()),
        Pop(App.box_delete(n)),
        pay(Txn.sender(), before.load() - min_balance()),
        emit("Delisted", Itob(a)),
    )
