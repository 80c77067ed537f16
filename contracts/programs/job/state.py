"""Job state shared by every method, and the effects several methods share: the inner calls
of the creating Template, the NFT release and the escrow close."""

from algosdk import abi as sdk_abi
from beaker import GlobalStateValue
from pyteal import (
    AssetHolding,
    AssetParam,
    Expr,
    If,
    InnerTxnBuilder,
    Int,
    Itob,
    Seq,
    TealType,
    TxnField,
    TxnType,
)
from pyteal import Bytes as PtBytes

from mob.contracts.programs.pyteal_lib import asset_send, close_account, exists, pay, val

REPORT_SIGNATURE = "report(uint64,uint64,uint64,uint64)void"
DELIVER_SIGNATURE = "deliver(axfer)void"
CHECK_MAP_SIGNATURE = "check_map(uint64,uint64,uint64,address)void"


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


def call_template(signature: str, *args: Expr, addresses: tuple[Expr, ...] = ()) -> Expr:
    """Inner ABI call of the creating Template: uint64 `args`, then 32-byte `addresses` as
    they are (state reads are untyped, so the caller says which is which); the outer call
    pays the fee."""
    sel = sdk_abi.Method.from_signature(signature).get_selector()
    return InnerTxnBuilder.Execute(
        {
            TxnField.type_enum: TxnType.ApplicationCall,
            TxnField.application_id: state.template.get(),
            TxnField.application_args: [PtBytes(sel), *(Itob(a) for a in args), *addresses],
            TxnField.fee: Int(0),
        }
    )


def report_to_template(outcome: Expr, rating: Expr) -> Expr:
    """Inner call Template.report(job_id, outcome, rating, nft): reputation + pioneer registry.
    The Template authenticates us by `Global.caller_app_id` against the app id it recorded."""
    return call_template(REPORT_SIGNATURE, state.job_id.get(), outcome, rating, state.nft.get())


def check_registered_map(asset: Expr) -> Expr:
    """Inner call Template.check_map(asset, cell, kind, provider): fails the whole group
    (rules `map_registered`, `map_bought_by_provider`) unless `asset` is the registry's map of
    this job's (cell, kind) and our provider bought it on the market (or is the pioneer)."""
    return call_template(
        CHECK_MAP_SIGNATURE,
        asset,
        state.cell.get(),
        state.kind.get(),
        addresses=(state.provider.get(),),
    )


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


def client_opted_in() -> Expr:
    return exists(AssetHolding.balance(state.client.get(), state.nft.get()))
