"""The auction (thesis Algorithm 2 RUNPROCUREMENT): a client requests a job, robots bid
descending prices with collateral, the job is cancelled, expires or is awarded (which creates
its Job app)."""

from collections.abc import Callable
from typing import Literal

from pyteal import (
    And,
    App,
    AppParam,
    Bytes,
    BytesZero,
    Concat,
    Expr,
    Extract,
    Global,
    If,
    InnerTxn,
    InnerTxnBuilder,
    Int,
    Itob,
    Len,
    OnComplete,
    Or,
    Pop,
    ScratchVar,
    Seq,
    Sha256,
    TealType,
    Txn,
    TxnField,
    TxnType,
    abi,
)

from mob.contracts.constants import (
    BPS,
    EXCLUDED_SLOTS,
    JOB_BOX,
    MAX_CID_LEN,
    MAX_PRICE,
    PIONEER_BOX,
    Status,
    TaskKind,
)
from mob.contracts.programs.pyteal_lib import (
    NOW,
    S,
    check_incoming_payment,
    emit,
    get_bytes,
    get_u64,
    guard,
    min_balance,
    pay,
    rule,
    set_bytes,
    set_u64,
    sized,
    val,
)
from mob.contracts.programs.template.state import (
    JobProgram,
    credit,
    ensure_rep,
    job_name,
    load_job,
    params_current,
    pioneer_name,
    state,
)

# `request_job(excluded)` is a literal size in the ABI type below: EXCLUDED_SLOTS addresses
if 32 * EXCLUDED_SLOTS != 128:  # pragma: no cover
    raise ImportError("request_job's excluded argument must be 32 * EXCLUDED_SLOTS bytes")


# request_job -------------------------------------------------------------------------------
#   [0] pay   client -> Template        MBR of the new boxes (surplus credited back)
#   [1] appl  request_job(mbr, kind, cell, spec_hash, spec_cid, unit_name, reserve,
#             min_price, bid_deadline, exec_deadline, review_window, params_version,
#             excluded, invited) -> job id
#             boxes: job (job_counter + 1), client rep, pioneer (cell, kind)
# rules: pay_type pay_receiver pay_sender pay_rekey_to_zero pay_close_to_zero params_current
#   kind_valid
#   reserve_range min_price_range bid_window exec_window review_window cid_length
#   spec_hash_set unit_name_set pay_covers_mbr
@sized
def request_job(
    mbr: abi.PaymentTransaction,
    kind: abi.Uint64,
    cell: abi.Uint64,
    spec_hash: abi.StaticBytes[Literal[32]],
    spec_cid: abi.String,
    unit_name: abi.StaticBytes[Literal[8]],
    reserve: abi.Uint64,
    min_price: abi.Uint64,
    bid_deadline: abi.Uint64,
    exec_deadline: abi.Uint64,
    review_window: abi.Uint64,
    params_version: abi.Uint64,
    excluded: abi.StaticBytes[Literal[128]],
    invited: abi.Address,
    *,
    output: abi.Uint64,
) -> Expr:
    """Group: [pay client->Template (box MBR), appl request_job(mbr, ...)];
    boxes: job (id = job_counter + 1), client reputation, pioneer (cell, kind).
    Should fail if: payment not from the caller / not to the app / rekey or close set /
    below the measured MBR of the new boxes; `params_version` is not the Template's (the
    admin changed the parameters since the client read them); unknown kind; reserve 0 or above MAX_PRICE;
    min price 0 or above the reserve; any argument of the wrong encoded size (`<arg>_len`);
    bid deadline outside [now + min, now + max]; execution deadline not after the bid
    deadline or too far; review window outside [min, max]; empty/too long CID; empty
    spec hash or unit name. `excluded` holds up to EXCLUDED_SLOTS addresses (zero bytes for
    unused slots) whose bids the job refuses (`bid_not_excluded`): the robots that failed
    earlier attempts of the same task. `invited` (zero: anyone) is the only address whose bids
    the job takes (`bid_by_invited`): a sub-job a robot gives to the robot that quoted it."""
    p = mbr.get()
    job_id = ScratchVar(TealType.uint64)
    before = ScratchVar(TealType.uint64)
    delta = ScratchVar(TealType.uint64)
    box = job_name(job_id.load())
    values = {
        "client": Txn.sender(),
        "kind": Itob(kind.get()),
        "cell": Itob(cell.get()),
        "spec_hash": spec_hash.get(),
        "reserve": Itob(reserve.get()),
        "min_price": Itob(min_price.get()),
        "bid_deadline": Itob(bid_deadline.get()),
        "exec_deadline": Itob(exec_deadline.get()),
        "review_window": Itob(review_window.get()),
        "step_bps": Itob(state.step_bps.get()),
        "step_floor": Itob(state.step_floor.get()),
        "collateral_bps": Itob(state.collateral_bps.get()),
        "unit_name": unit_name.get(),
        "excluded": excluded.get(),
        "invited": invited.get(),
    }
    parts: list[Expr] = []
    for f in JOB_BOX.fields.values():
        parts.append(values.get(f.name, BytesZero(Int(f.size))))
    parts.append(spec_cid.get())
    return Seq(
        guard(),
        check_incoming_payment(p, Txn.sender(), "pay"),
        params_current(params_version),
        rule(kind.get() <= Int(max(TaskKind).value), "kind_valid"),
        rule(And(reserve.get() > Int(0), reserve.get() <= Int(MAX_PRICE)), "reserve_range"),
        # a floor under the bids: a 1 µAlgo bid cannot lock the auction (dust-bid DoS)
        rule(And(min_price.get() > Int(0), min_price.get() <= reserve.get()), "min_price_range"),
        rule(
            And(
                bid_deadline.get() >= NOW + state.min_duration.get(),
                bid_deadline.get() <= NOW + state.max_duration.get(),
            ),
            "bid_window",
        ),
        rule(exec_deadline.get() > bid_deadline.get(), "exec_window"),
        rule(
            exec_deadline.get() - bid_deadline.get() <= state.max_duration.get(),
            "exec_window",
        ),
        rule(
            And(
                review_window.get() >= state.min_duration.get(),
                review_window.get() <= state.max_duration.get(),
            ),
            "review_window",
        ),
        rule(
            And(Len(spec_cid.get()) > Int(0), Len(spec_cid.get()) <= Int(MAX_CID_LEN)),
            "cid_length",
        ),
        rule(spec_hash.get() != BytesZero(Int(32)), "spec_hash_set"),
        rule(Extract(unit_name.get(), Int(0), Int(1)) != BytesZero(Int(1)), "unit_name_set"),
        job_id.store(state.job_counter.get() + Int(1)),
        state.job_counter.set(job_id.load()),
        before.store(min_balance()),
        App.box_put(box, Concat(*parts)),
        ensure_rep(Txn.sender()),
        Pop(App.box_create(pioneer_name(cell.get(), kind.get()), Int(PIONEER_BOX.fixed_size))),
        delta.store(min_balance() - before.load()),
        rule(p.amount() >= delta.load(), "pay_covers_mbr"),
        credit(Txn.sender(), p.amount() - delta.load()),
        emit(
            "JobRequested",
            Itob(job_id.load()),
            Txn.sender(),
            Itob(kind.get()),
            Itob(cell.get()),
            spec_hash.get(),
            Itob(reserve.get()),
            Itob(bid_deadline.get()),
            Itob(exec_deadline.get()),
        ),
        output.set(job_id.load()),
    )


# bid ---------------------------------------------------------------------------------------
#   [0] pay   bidder -> Template        collateral (+ bidder rep box MBR if new)
#   [1] appl  bid(collateral, job_id, price)      boxes: job, bidder rep, previous best rep
# rules: job_exists job_open bid_before_deadline bid_not_client bid_not_excluded bid_by_invited
#   bid_min_price
#   bid_within_reserve bid_step collateral_type collateral_receiver collateral_sender
#   collateral_rekey_to_zero collateral_close_to_zero collateral_amount
@sized
def bid(collateral: abi.PaymentTransaction, job_id: abi.Uint64, price: abi.Uint64) -> Expr:
    """Group: [pay bidder->Template (collateral + reputation box MBR if new),
           appl bid(collateral, job_id, price)]; boxes: job, bidder rep, previous best rep.
    The previous best bidder's collateral is credited to it (pull over push, see module).
    Should fail if: no such job; job not OPEN; at/after the bid deadline; bidder is the
    client or one the client excluded, or not the invited robot of a sub-job; price below the job's min price or above the reserve; price not below best minus
    max(step_floor, best*step_bps/1e4); payment of another type / from someone else / to
    another receiver / rekey or close set; amount below
    max(ceil(price*ratio/1e4), Global.min_balance) + MBR."""
    p = collateral.get()
    box = ScratchVar(TealType.bytes)
    best = ScratchVar(TealType.uint64)
    step = ScratchVar(TealType.uint64)
    need = ScratchVar(TealType.uint64)
    before = ScratchVar(TealType.uint64)
    count = ScratchVar(TealType.uint64)
    b = box.load()
    return Seq(
        guard(),
        load_job(box, job_id),
        rule(get_u64(b, JOB_BOX, "status") == S(Status.OPEN), "job_open"),
        rule(get_u64(b, JOB_BOX, "bid_deadline") > NOW, "bid_before_deadline"),
        rule(Txn.sender() != get_bytes(b, JOB_BOX, "client"), "bid_not_client"),
        # the client refused this bidder (it failed an earlier attempt of the task): without
        # this it could win the re-auction, or self-award, and fail again
        rule(
            And(
                *(
                    Extract(get_bytes(b, JOB_BOX, "excluded"), Int(32 * k), Int(32)) != Txn.sender()
                    for k in range(EXCLUDED_SLOTS)
                )
            ),
            "bid_not_excluded",
        ),
        # a sub-job names the robot whose signed quote its client priced in: a third robot
        # must not take the work (and the collateral) the quote was for
        rule(
            Or(
                get_bytes(b, JOB_BOX, "invited") == Global.zero_address(),
                get_bytes(b, JOB_BOX, "invited") == Txn.sender(),
            ),
            "bid_by_invited",
        ),
        rule(price.get() >= get_u64(b, JOB_BOX, "min_price"), "bid_min_price"),
        rule(price.get() <= get_u64(b, JOB_BOX, "reserve"), "bid_within_reserve"),
        count.store(get_u64(b, JOB_BOX, "bid_count")),
        If(count.load() > Int(0)).Then(
            Seq(
                best.store(get_u64(b, JOB_BOX, "best_price")),
                # best <= MAX_PRICE and bps <= 1e4: the product stays below 2**64
                step.store(best.load() * get_u64(b, JOB_BOX, "step_bps") / Int(BPS)),
                If(step.load() < get_u64(b, JOB_BOX, "step_floor")).Then(
                    step.store(get_u64(b, JOB_BOX, "step_floor"))
                ),
                # compare by subtraction after checking the order: no underflow
                # TEAL `&&` evaluates both sides: two asserts so `best - price` only runs
                # once `best > price` holds (no underflow panic, the rule is named)
                rule(best.load() > price.get(), "bid_step"),
                rule(best.load() - price.get() >= step.load(), "bid_step"),
            )
        ),
        check_incoming_payment(p, Txn.sender(), "collateral"),
        # ceil(price * ratio / BPS) without overflow (price <= MAX_PRICE), and never below
        # the protocol minimum balance: a payment of it can always be made, even to an
        # account that closed itself (LAPSED pays the collateral back to the winner)
        need.store((price.get() * get_u64(b, JOB_BOX, "collateral_bps") + Int(BPS - 1)) / Int(BPS)),
        If(need.load() < Global.min_balance()).Then(need.store(Global.min_balance())),
        before.store(min_balance()),
        ensure_rep(Txn.sender()),
        rule(p.amount() >= need.load() + min_balance() - before.load(), "collateral_amount"),
        credit(Txn.sender(), p.amount() - need.load() - (min_balance() - before.load())),
        If(count.load() > Int(0)).Then(
            credit(get_bytes(b, JOB_BOX, "best_bidder"), get_u64(b, JOB_BOX, "best_collateral"))
        ),
        set_bytes(b, JOB_BOX, "best_bidder", Txn.sender()),
        set_u64(b, JOB_BOX, "best_price", price.get()),
        set_u64(b, JOB_BOX, "best_collateral", need.load()),
        set_u64(b, JOB_BOX, "best_round", Global.round()),
        set_u64(b, JOB_BOX, "bid_count", count.load() + Int(1)),
        emit(
            "BidPlaced",
            Itob(job_id.get()),
            Txn.sender(),
            Itob(price.get()),
            Itob(need.load()),
            Itob(Global.round()),
        ),
    )


# cancel ------------------------------------------------------------------------------------
#   [0] appl  cancel(job_id)     sender: the client; fee: + 1 inner pay      boxes: job
# rules: job_exists cancel_by_client job_open cancel_before_first_bid
@sized
def cancel(job_id: abi.Uint64) -> Expr:
    """Group: [appl cancel(job_id)] by the client (fee covers one inner payment).
    Should fail if: no such job; caller not the client; not OPEN; a bid exists."""
    box = ScratchVar(TealType.bytes)
    before = ScratchVar(TealType.uint64)
    b = box.load()
    return Seq(
        guard(),
        load_job(box, job_id),
        rule(Txn.sender() == get_bytes(b, JOB_BOX, "client"), "cancel_by_client"),
        rule(get_u64(b, JOB_BOX, "status") == S(Status.OPEN), "job_open"),
        rule(get_u64(b, JOB_BOX, "bid_count") == Int(0), "cancel_before_first_bid"),
        before.store(min_balance()),
        Pop(App.box_delete(b)),
        pay(Txn.sender(), before.load() - min_balance()),
        emit("JobCancelled", Itob(job_id.get())),
    )


# expire ------------------------------------------------------------------------------------
#   [0] appl  expire(job_id)     sender: anyone / the client   boxes: job, client rep,
#                                                                     best bidder rep
# rules: job_exists job_open expire_after_deadline expire_unawarded
@sized
def expire(job_id: abi.Uint64) -> Expr:
    """Group: [appl expire(job_id)] after the bid deadline of a job nobody awarded: by
    anyone when it has no bid or once the execution deadline passed (a client that never
    awards cannot lock the best bidder's collateral), by the client at any time after the
    bid deadline (it declines every bid, e.g. a dust bid). The best collateral is
    credited to its bidder and the box MBR to the client (pull); boxes: job, client rep,
    best bidder rep. Should fail if: no such job; not OPEN; before the bid deadline;
    a bid exists, the caller is not the client and the execution deadline is ahead."""
    box = ScratchVar(TealType.bytes)
    before = ScratchVar(TealType.uint64)
    client = ScratchVar(TealType.bytes)
    b = box.load()
    return Seq(
        guard(),
        load_job(box, job_id),
        rule(get_u64(b, JOB_BOX, "status") == S(Status.OPEN), "job_open"),
        rule(get_u64(b, JOB_BOX, "bid_deadline") <= NOW, "expire_after_deadline"),
        client.store(get_bytes(b, JOB_BOX, "client")),
        rule(
            Or(
                get_u64(b, JOB_BOX, "bid_count") == Int(0),
                Txn.sender() == client.load(),
                get_u64(b, JOB_BOX, "exec_deadline") < NOW,
            ),
            "expire_unawarded",
        ),
        If(get_u64(b, JOB_BOX, "bid_count") > Int(0)).Then(
            credit(get_bytes(b, JOB_BOX, "best_bidder"), get_u64(b, JOB_BOX, "best_collateral"))
        ),
        before.store(min_balance()),
        Pop(App.box_delete(b)),
        credit(client.load(), before.load() - min_balance()),
        emit("JobExpired", Itob(job_id.get())),
    )


# award -------------------------------------------------------------------------------------
#   [0] pay   client|winner -> Template   Job app MBR + Job account min balance
#   [1] appl  award(mbr, job_id) -> Job app id     fee: + 2 inner (appl create, pay)
#             boxes: job, caller rep, `c` + empty refs (box I/O budget of the code)
#       -> inner appl create Job(...)   -> inner pay Template -> Job  collateral + min balance
# rules: job_exists job_open award_after_deadline award_has_bid award_by_party pay_type
#   pay_receiver pay_sender pay_rekey_to_zero pay_close_to_zero job_code_hash
#   pay_covers_job_mbr
def award_method(job: JobProgram) -> Callable[..., Expr]:
    """`award` creating the Job program `job` (pinned by its sha256)."""

    @sized
    def award(mbr: abi.PaymentTransaction, job_id: abi.Uint64, *, output: abi.Uint64) -> Expr:
        """Group: [pay client|winner->Template (Job app MBR + Job account min balance),
               appl award(mbr, job_id)]; fee covers 2 inner txns (appl create, pay).
        Creates the Job instance and moves the winner's collateral into it.
        Should fail if: no such job; not OPEN (double award); before the bid deadline; no
        bid; caller neither client nor winner; payment checks; payment below the measured
        creation MBR plus the Job account's minimum balance; the Job code box does not hash
        to the committed Job (`job_code_hash`: not installed yet). Box references: job,
        caller rep, code box + empty references (box I/O budget of the code)."""
        from algosdk import abi as sdk_abi

        from mob.contracts.programs.job import create as job_create

        sel = sdk_abi.Method.from_signature(job_create.method_signature()).get_selector()
        p = mbr.get()
        box = ScratchVar(TealType.bytes)
        before = ScratchVar(TealType.uint64)
        need = ScratchVar(TealType.uint64)
        app_id = ScratchVar(TealType.uint64)
        program = ScratchVar(TealType.bytes)
        b = box.load()
        return Seq(
            guard(),
            load_job(box, job_id),
            rule(get_u64(b, JOB_BOX, "status") == S(Status.OPEN), "job_open"),
            rule(get_u64(b, JOB_BOX, "bid_deadline") <= NOW, "award_after_deadline"),
            rule(get_u64(b, JOB_BOX, "bid_count") > Int(0), "award_has_bid"),
            rule(
                Or(
                    Txn.sender() == get_bytes(b, JOB_BOX, "client"),
                    Txn.sender() == get_bytes(b, JOB_BOX, "best_bidder"),
                ),
                "award_by_party",
            ),
            check_incoming_payment(p, Txn.sender(), "pay"),
            set_u64(b, JOB_BOX, "status", S(Status.AWARDED)),  # effects before interactions
            program.store(job.installed()),
            # the installed code is exactly the committed Job (see install_job)
            rule(Sha256(program.load()) == job.hash, "job_code_hash"),
            before.store(min_balance()),
            InnerTxnBuilder.Execute(
                {
                    TxnField.type_enum: TxnType.ApplicationCall,
                    TxnField.on_completion: OnComplete.NoOp,
                    TxnField.approval_program: program.load(),
                    TxnField.clear_state_program: Bytes(job.clear),
                    TxnField.global_num_uints: Int(job.uints),
                    TxnField.global_num_byte_slices: Int(job.byte_slices),
                    TxnField.extra_program_pages: Int(job.extra_pages),
                    TxnField.application_args: [
                        Bytes(sel),
                        Itob(job_id.get()),
                        get_bytes(b, JOB_BOX, "client"),
                        get_bytes(b, JOB_BOX, "best_bidder"),
                        Txn.sender(),
                        Itob(get_u64(b, JOB_BOX, "best_price")),
                        Itob(get_u64(b, JOB_BOX, "best_collateral")),
                        get_bytes(b, JOB_BOX, "spec_hash"),
                        Itob(get_u64(b, JOB_BOX, "cell")),
                        Itob(get_u64(b, JOB_BOX, "kind")),
                        Itob(get_u64(b, JOB_BOX, "exec_deadline")),
                        # the execution window bid for; the Job restarts it when funded
                        Itob(
                            get_u64(b, JOB_BOX, "exec_deadline")
                            - get_u64(b, JOB_BOX, "bid_deadline")
                        ),
                        Itob(get_u64(b, JOB_BOX, "review_window")),
                        get_bytes(b, JOB_BOX, "unit_name"),
                    ],
                    TxnField.fee: Int(0),
                }
            ),
            app_id.store(InnerTxn.created_application_id()),
            need.store(min_balance() - before.load() + Global.min_balance()),
            rule(p.amount() >= need.load(), "pay_covers_job_mbr"),
            pay(
                val(AppParam.address(app_id.load())),
                get_u64(b, JOB_BOX, "best_collateral") + Global.min_balance(),
            ),
            credit(Txn.sender(), p.amount() - need.load()),
            set_u64(b, JOB_BOX, "job_app", app_id.load()),
            emit(
                "JobAwarded",
                Itob(job_id.get()),
                Itob(app_id.load()),
                get_bytes(b, JOB_BOX, "best_bidder"),
                Itob(get_u64(b, JOB_BOX, "best_price")),
                Itob(get_u64(b, JOB_BOX, "best_collateral")),
            ),
            output.set(app_id.load()),
        )

    return award
