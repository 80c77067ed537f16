"""Settlement, exactly once: confirm / claim (provider paid, NFT to the client, collateral
back), reject (NFT back, collateral to the client), liquidate (no delivery) or lapse (never
funded); then the NFT is collected by the client or returned after the collection window.
Each settlement reports to the Template by an inner app call."""

from pyteal import And, AssetHolding, Expr, If, Int, Itob, Len, Or, Seq, Txn, abi
from pyteal import Bytes as PtBytes

from mob.contracts.constants import MAX_RATING, MAX_REASON_LEN, Status
from mob.contracts.programs.job.state import (
    client_opted_in,
    close_escrow,
    nft_back_to,
    release_nft,
    report_to_template,
    state,
)
from mob.contracts.programs.pyteal_lib import (
    NOW,
    SELF,
    S,
    abi_string,
    emit,
    exists,
    guard,
    pay,
    rule,
    sized,
)


def settle(rating: Expr) -> Expr:
    """Collateral back to the provider, the price from the escrow, close the escrow to the
    client, NFT to the client (when it can receive it) and the opt-in MBR to the provider,
    report."""
    return Seq(
        state.status.set(S(Status.SETTLED)),  # effects before interactions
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
        If(client_opted_in()).Then(release_nft(state.client.get())),
        report_to_template(S(Status.SETTLED), rating),
        emit(
            "Settled",
            Itob(state.job_id.get()),
            Itob(S(Status.SETTLED)),
            Itob(rating),
        ),
    )


# confirm -----------------------------------------------------------------------------------
#   [0] axfer client -> client          nft, 0 (opt-in, if not yet)
#   [1] appl  confirm(rating)           (this)                        sender: the client
#             fee: + 6 inner (pay collateral, pay price, close escrow, axfer NFT, pay MBR,
#             appl Template.report)
# rules: confirm_by_client confirm_status_delivered confirm_in_window rating_range
#   client_opted_in
@sized
def confirm(rating: abi.Uint64) -> Expr:
    """Group: [axfer client opt-in to the NFT (if not yet), appl confirm(rating)];
    outer fee covers 6 inner txns (pay, close, axfer, pay MBR, pay collateral, appl report).
    Should fail if: caller is not the client; status is not DELIVERED; review window over;
    rating not in 1..5; client not opted in to the NFT; already settled (status)."""
    return Seq(
        guard(),
        rule(Txn.sender() == state.client.get(), "confirm_by_client"),
        rule(state.status.get() == S(Status.DELIVERED), "confirm_status_delivered"),
        rule(state.review_deadline.get() >= NOW, "confirm_in_window"),
        rule(And(rating.get() >= Int(1), rating.get() <= Int(MAX_RATING)), "rating_range"),
        rule(client_opted_in(), "client_opted_in"),
        settle(rating.get()),
    )


# claim -------------------------------------------------------------------------------------
#   [0] appl  claim()     sender: anyone, after the review window      fee: as confirm
# rules: claim_status_delivered claim_after_window
@sized
def claim() -> Expr:
    """Group: [appl claim()] by anyone after the review window (the client stayed silent):
    a provider that never claims must not keep the client's escrow locked.
    Should fail if: status is not DELIVERED (double claim / after confirm); still inside the
    review window."""
    return Seq(
        guard(),
        rule(state.status.get() == S(Status.DELIVERED), "claim_status_delivered"),
        rule(state.review_deadline.get() < NOW, "claim_after_window"),
        settle(Int(0)),
    )


# collect_nft -------------------------------------------------------------------------------
#   [0] axfer client -> client          nft, 0 (opt-in)
#   [1] appl  collect_nft()             (this)   sender: the client; fee: + 2 inner
#                                                (axfer close, pay MBR)
# rules: collect_by_client collect_status_settled collect_nft_held
@sized
def collect_nft() -> Expr:
    """Group: [axfer client opt-in, appl collect_nft()] after a claim while not opted in.
    Should fail if: caller is not the client; job not SETTLED; NFT no longer held."""
    held = AssetHolding.balance(SELF, state.nft.get())
    return Seq(
        guard(),
        rule(Txn.sender() == state.client.get(), "collect_by_client"),
        rule(state.status.get() == S(Status.SETTLED), "collect_status_settled"),
        rule(exists(held), "collect_nft_held"),
        release_nft(state.client.get()),
    )


# return_nft --------------------------------------------------------------------------------
#   [0] appl  return_nft()     sender: anyone, after the collection window; fee: + 2 inner
# rules: return_status_settled return_nft_held return_after_window
@sized
def return_nft() -> Expr:
    """Group: [appl return_nft()] by anyone once the collection window after a settlement is
    over and the client never collected the NFT: it goes back to the provider (or its
    creator, see `nft_back_to`) with the opt-in MBR, so `close_job` can return the sponsor's
    MBR. Should fail if: job not SETTLED; NFT no longer held; collection window running."""
    held = AssetHolding.balance(SELF, state.nft.get())
    return Seq(
        guard(),
        rule(state.status.get() == S(Status.SETTLED), "return_status_settled"),
        rule(exists(held), "return_nft_held"),
        rule(state.review_deadline.get() < NOW, "return_after_window"),
        release_nft(nft_back_to()),
    )


# reject ------------------------------------------------------------------------------------
#   [0] appl  reject(reason)     sender: the client, within the review window
#             fee: + 5 inner (axfer NFT back, pay MBR, close escrow, pay collateral,
#             appl Template.report)
# rules: reject_by_client reject_status_delivered reject_in_window reason_length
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
        rule(state.status.get() == S(Status.DELIVERED), "reject_status_delivered"),
        rule(state.review_deadline.get() >= NOW, "reject_in_window"),
        rule(Len(reason.get()) <= Int(MAX_REASON_LEN), "reason_length"),
        state.status.set(S(Status.REJECTED)),
        release_nft(nft_back_to()),
        close_escrow(),
        pay(state.client.get(), state.collateral.get()),
        report_to_template(S(Status.REJECTED), Int(0)),
        emit(
            "Rejected",
            Itob(state.job_id.get()),
            PtBytes("base16", "000a"),
            abi_string(reason.get()),
        ),
    )


# liquidate ---------------------------------------------------------------------------------
#   [0] appl  liquidate()     sender: anyone, after the execution deadline, no delivery
#             fee: + 3 inner (close escrow, pay collateral, appl Template.report) if FUNDED,
#             + 2 (pay collateral back, appl Template.report) if AWARDED (LAPSED)
# rules: liquidate_after_deadline liquidate_status
@sized
def liquidate() -> Expr:
    """Group: [appl liquidate()] by anyone after the execution deadline without delivery.
    FUNDED: escrow and collateral to the client (provider failed). AWARDED (the client never
    funded): collateral back to the provider, nobody is blamed (LAPSED).
    Should fail if: deadline not passed; status not AWARDED or FUNDED (delivered or final)."""
    st = state.status.get()
    funded = st == S(Status.FUNDED)
    return Seq(
        guard(),
        rule(state.exec_deadline.get() < NOW, "liquidate_after_deadline"),
        rule(Or(st == S(Status.AWARDED), funded), "liquidate_status"),
        # no NFT here: prepare_delivery only runs in the group that delivers (DELIVERED)
        If(funded)
        .Then(
            Seq(
                state.status.set(S(Status.LIQUIDATED)),
                close_escrow(),
                pay(state.client.get(), state.collateral.get()),
            )
        )
        .Else(
            Seq(
                state.status.set(S(Status.LAPSED)),
                pay(state.provider.get(), state.collateral.get()),
            )
        ),
        report_to_template(state.status.get(), Int(0)),
        emit("Liquidated", Itob(state.job_id.get()), Itob(state.status.get())),
    )
