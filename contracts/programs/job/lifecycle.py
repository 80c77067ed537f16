"""The Job app's own life: created by the Template's `award`, never updated, deleted by the
Template's `close_job` once final and empty."""

from typing import Literal

from pyteal import AccountParam, Err, Expr, Global, Int, MaybeValue, Seq, abi
from pyteal import Bytes as PtBytes

from mob.contracts.constants import Status
from mob.contracts.programs.job.state import state
from mob.contracts.programs.pyteal_lib import SELF, S, close_account, guard, rule, sized, val


# create (inner call of Template.award) -----------------------------------------------------
#   [0] appl  Template.award(mbr, job_id)
#       -> inner appl create(job_id, client, provider, sponsor, price, collateral, spec_hash,
#          cell, kind, exec_deadline, exec_duration, review_window, unit_name)  (this)
#       -> inner pay Template -> Job    collateral + min balance
# rules: create_by_template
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
        state.status.set(S(Status.AWARDED)),
        state.nft.set(Int(0)),
        state.held_mbr.set(Int(0)),
        state.escrow.set(Global.zero_address()),
        state.cid.set(PtBytes("")),
        state.rating.set(Int(0)),
    )


# update (bare UpdateApplication) -----------------------------------------------------------
#   [0] appl  UpdateApplication                                            always refused
# rules: no_update
def update() -> Expr:
    """Should fail always: the code of a running job never changes."""
    # `err` after the named rule: tealer sees the path end in failure
    return Seq(rule(Int(0), "no_update"), Err())


def _total_assets() -> MaybeValue:
    return AccountParam.totalAssets(SELF)


# delete (bare DeleteApplication, inner call of Template.close_job) -------------------------
#   [0] appl  Template.close_job(job_id, job_app, sponsor)
#       -> inner appl DeleteApplication (this)
#          -> inner pay Job -> sponsor   close (the Job's MBR back)
# rules: delete_by_template delete_when_final delete_when_empty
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
        rule(st >= S(Status.SETTLED), "delete_when_final"),
        rule(val(_total_assets()) == Int(0), "delete_when_empty"),
        close_account(SELF, state.sponsor.get()),
    )
