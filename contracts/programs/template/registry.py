"""Reputation, refunds and the pioneer registry: credited refunds are withdrawn, a Job reports
its settlement (reputation + first pioneer of a (cell, kind)), a Job checks a bought map
against the registry, and a final Job is closed (its MBR back to sponsor and client)."""

from pyteal import (
    And,
    App,
    Btoi,
    Bytes,
    BytesZero,
    Concat,
    Expr,
    Global,
    If,
    InnerTxnBuilder,
    Int,
    Itob,
    OnComplete,
    Or,
    Pop,
    ScratchVar,
    Seq,
    TealType,
    Txn,
    TxnField,
    TxnType,
    abi,
)

from mob.contracts.constants import JOB_BOX, MAX_RATING, PIONEER_BOX, REP_BOX, Status
from mob.contracts.programs.pyteal_lib import (
    S,
    emit,
    exists,
    get_bytes,
    get_u64,
    guard,
    min_balance,
    pay,
    rule,
    set_u64,
    sized,
)
from mob.contracts.programs.template.state import (
    credit,
    load_job,
    pioneer_name,
    rep_add,
    rep_name,
)


# withdraw ----------------------------------------------------------------------------------
#   [0] appl  withdraw() -> amount     sender: any account with a credit; fee: + 1 inner pay
#             boxes: caller rep
# rules: rep_exists refund_positive
@sized
def withdraw(*, output: abi.Uint64) -> Expr:
    """Group: [appl withdraw()] (fee covers one inner payment); box: caller rep.
    Should fail if: caller has no reputation box or nothing refundable."""
    name = rep_name(Txn.sender())
    amount = ScratchVar(TealType.uint64)
    return Seq(
        guard(),
        rule(exists(App.box_length(name)), "rep_exists"),
        amount.store(get_u64(name, REP_BOX, "refundable")),
        rule(amount.load() > Int(0), "refund_positive"),
        set_u64(name, REP_BOX, "refundable", Int(0)),  # effects before the payment
        pay(Txn.sender(), amount.load()),
        emit("Withdrawn", Txn.sender(), Itob(amount.load())),
        output.set(amount.load()),
    )


# report (inner call of a Job) --------------------------------------------------------------
#   [0] appl  Job.confirm | claim | reject | liquidate
#       -> inner appl report(job_id, outcome, rating, nft)      sender: the Job app
#          boxes (from the outer call): job, provider rep, client rep, pioneer (cell, kind)
# rules: job_exists report_by_job report_once report_outcome rating_range
@sized
def report(job_id: abi.Uint64, outcome: abi.Uint64, rating: abi.Uint64, nft: abi.Uint64) -> Expr:
    """Group: [appl Job.confirm|claim|reject|liquidate -> inner appl report (this)];
    boxes (from the outer call): job, provider rep, client rep, pioneer (cell, kind).
    Should fail if: no such job; caller is not the Job app recorded at award; job not
    AWARDED (a second report); outcome not final; rating above 5."""
    box = ScratchVar(TealType.bytes)
    provider = ScratchVar(TealType.bytes)
    client = ScratchVar(TealType.bytes)
    pioneer = ScratchVar(TealType.bytes)
    b = box.load()
    out = outcome.get()
    return Seq(
        guard(),
        load_job(box, job_id),
        rule(
            And(
                Global.caller_app_id() != Int(0),
                Global.caller_app_id() == get_u64(b, JOB_BOX, "job_app"),
            ),
            "report_by_job",
        ),
        rule(get_u64(b, JOB_BOX, "status") == S(Status.AWARDED), "report_once"),
        rule(And(out >= S(Status.SETTLED), out <= S(Status.LAPSED)), "report_outcome"),
        rule(rating.get() <= Int(MAX_RATING), "rating_range"),
        set_u64(b, JOB_BOX, "status", out),
        provider.store(get_bytes(b, JOB_BOX, "best_bidder")),
        client.store(get_bytes(b, JOB_BOX, "client")),
        If(out == S(Status.SETTLED))
        .Then(
            Seq(
                rep_add(provider.load(), "completed", Int(1)),
                rep_add(provider.load(), "earned", get_u64(b, JOB_BOX, "best_price")),
                If(rating.get() > Int(0)).Then(
                    Seq(
                        rep_add(provider.load(), "rating_sum", rating.get()),
                        rep_add(provider.load(), "rating_count", Int(1)),
                    )
                ),
                # pioneer registry: first confirmed delivery of (cell, kind) wins
                pioneer.store(
                    pioneer_name(get_u64(b, JOB_BOX, "cell"), get_u64(b, JOB_BOX, "kind"))
                ),
                If(get_bytes(pioneer.load(), PIONEER_BOX, "provider") == BytesZero(Int(32))).Then(
                    Seq(
                        App.box_put(
                            pioneer.load(),
                            Concat(
                                provider.load(),
                                Itob(nft.get()),
                                Itob(Global.round()),
                                Itob(job_id.get()),
                                BytesZero(Int(32)),  # no buyer yet
                            ),
                        ),
                        emit(
                            "PioneerRecorded",
                            Itob(get_u64(b, JOB_BOX, "cell")),
                            Itob(get_u64(b, JOB_BOX, "kind")),
                            provider.load(),
                            Itob(nft.get()),
                        ),
                    )
                ),
            )
        )
        .ElseIf(out == S(Status.REJECTED))
        .Then(
            Seq(
                rep_add(provider.load(), "rejected_as_provider", Int(1)),
                rep_add(client.load(), "rejections_as_client", Int(1)),
            )
        )
        .ElseIf(out == S(Status.LIQUIDATED))
        .Then(rep_add(provider.load(), "failed", Int(1))),
        emit("JobReported", Itob(job_id.get()), Itob(out), Itob(rating.get())),
    )


# check_map (read-only; inner call of Job.prepare_delivery, or a plain read) ---------------
#   [0] appl  Job.prepare_delivery(mbr, nft)
#       -> inner appl check_map(asset, cell, kind, provider)   boxes: pioneer (cell, kind)
# rules: map_registered map_bought_by_provider
@sized
def check_map(asset: abi.Uint64, cell: abi.Uint64, kind: abi.Uint64, provider: abi.Address) -> Expr:
    """Group: [Job.prepare_delivery -> inner appl check_map (this)], or a plain read;
    box: pioneer (cell, kind). Lets a Job accept a map its provider *bought* instead of
    made: the NFT must be the one the registry recorded for the job's (cell, kind) - the
    Job cannot read our boxes itself (no cross-app box access in AVM v8) - and `provider`
    must have bought it on the resale market (its last buyer) or be the pioneer.
    Should fail if: (cell, kind) has no pioneer, or its registered NFT is another asset; the
    provider is neither the map's last buyer nor the pioneer."""
    pname = pioneer_name(cell.get(), kind.get())
    return Seq(
        guard(),
        rule(exists(App.box_length(pname)), "map_registered"),
        # an unrecorded pioneer box is zero-filled: asset 0 matches no real asset
        rule(Btoi(get_bytes(pname, PIONEER_BOX, "asset")) == asset.get(), "map_registered"),
        # a map handed over off the market (a plain transfer, or a client passing on what a
        # job delivered to it) would earn the pioneer nothing: it must be sold on the market
        rule(
            Or(
                provider.get() == get_bytes(pname, PIONEER_BOX, "buyer"),
                provider.get() == get_bytes(pname, PIONEER_BOX, "provider"),
            ),
            "map_bought_by_provider",
        ),
    )


# close_job ---------------------------------------------------------------------------------
#   [0] appl  close_job(job_id, job_app, sponsor)    sender: anyone, once the job is final
#             fee: + 2 inner (appl delete Job, the Job's pay close to the sponsor)
#       -> inner appl Job DeleteApplication -> inner pay Job -> sponsor (close)
# rules: job_exists close_when_final close_job_app close_sponsor
@sized
def close_job(job_id: abi.Uint64, job_app: abi.Application, sponsor: abi.Account) -> Expr:
    """Group: [appl close_job(job_id, job_app, sponsor)] by anyone once the job is final;
    fee covers 2 inner txns (appl delete, Job's pay close). The Job's MBR goes back to
    its sponsor, the freed app MBR is credited to the sponsor, the job box MBR to the
    client. Should fail if: no such job; job not final; wrong job app or sponsor; the Job
    still holds the NFT (client has to collect it first)."""
    box = ScratchVar(TealType.bytes)
    before = ScratchVar(TealType.uint64)
    client = ScratchVar(TealType.bytes)
    b = box.load()
    sp = App.globalGetEx(job_app.application_id(), Bytes("sponsor"))
    return Seq(
        guard(),
        load_job(box, job_id),
        rule(get_u64(b, JOB_BOX, "status") >= S(Status.SETTLED), "close_when_final"),
        rule(job_app.application_id() == get_u64(b, JOB_BOX, "job_app"), "close_job_app"),
        sp,
        rule(sp.value() == sponsor.address(), "close_sponsor"),
        client.store(get_bytes(b, JOB_BOX, "client")),
        before.store(min_balance()),
        InnerTxnBuilder.Execute(
            {
                TxnField.type_enum: TxnType.ApplicationCall,
                TxnField.application_id: job_app.application_id(),
                TxnField.on_completion: OnComplete.DeleteApplication,
                TxnField.accounts: [sponsor.address()],
                TxnField.fee: Int(0),
            }
        ),
        credit(sponsor.address(), before.load() - min_balance()),
        before.store(min_balance()),
        Pop(App.box_delete(b)),
        credit(client.load(), before.load() - min_balance()),
        emit("JobClosed", Itob(job_id.get())),
    )
