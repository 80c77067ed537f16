"""TemplateSmartContract: one app per market (thesis 4.2.3, 4.4.3; Algorithm 2 RUNPROCUREMENT).

Clients post job requests (one box per job), robots bid descending prices with collateral,
the winner is awarded a Job contract instance, and settlements feed the on-chain reputation
and the pioneer registry. Resale of registered map NFTs pays the pioneer a commission.

Design choices (see docs/contracts.md):

* **Job instance by inner application create.** The sha256 of the compiled Job program is a
  constant of this program (`contracts/build.py` compiles the Job TEAL and passes the bytes
  in); the program itself lives in box `c`, written once by the admin with `install_job`
  (the 8 KB program limit left no room for the Job inside the Template) and frozen as soon as
  its hash matches. `award` re-checks the hash before every inner create. So the code a
  winner's collateral is locked into is fixed by this Template's own approval hash: no admin
  can swap it later, there is no separate factory to trust, and the Job can authenticate the
  Template (`Global.caller_app_id`) while the Template authenticates reports from the Job it
  created (app id recorded in the job box).
* **Every argument has a size rule** (`<arg>_len`, `mob.contracts.programs.pyteal_lib.sized`): the ABI
  router does not check the encoded length of static arguments, and boxes are written only
  from values of asserted sizes.
* **Pull over push refunds.** An outbid bidder's collateral, an expired job's box MBR and a
  pioneer's commission are *credited* to the account's reputation box (`refundable`) and
  withdrawn with `withdraw()`. Pushing a payment to an account that closed itself (a payment
  below the minimum balance to an empty account fails) would make the whole bid/buy fail, so
  one account could block every later bidder or buyer. Only the caller itself is paid
  directly (cancel, withdraw, sale proceeds to the seller, whose own closing can only block
  its own sale).
* **Minimum balances are measured, never hard-coded**: each method that creates a box, opts in
  to an asset or creates an app reads `acct_params_get AcctMinBalance` before and after and
  requires the payment to cover the difference (surplus credited back).
* Every rule is `Assert(cond, comment="<rule>")` (`mob.contracts.programs.pyteal_lib.rule`); the clients map
  a failing pc back to that rule name and raise a typed exception.
"""

from typing import Literal

from beaker import Application, BuildOptions, GlobalStateValue
from pyteal import (
    AccountParam,
    And,
    App,
    AppParam,
    AssetHolding,
    Btoi,
    Bytes,
    BytesZero,
    Concat,
    Err,
    Expr,
    Extract,
    Global,
    If,
    InnerTxn,
    InnerTxnBuilder,
    Int,
    Itob,
    Len,
    MaybeValue,
    Not,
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
    AVM_VERSION,
    BPS,
    JOB_BOX,
    JOB_CODE_BOX,
    LISTING_BOX,
    MAX_CID_LEN,
    MAX_PRICE,
    MAX_RATING,
    PIONEER_BOX,
    REP_BOX,
    Status,
    TaskKind,
)
from mob.contracts.programs.pyteal_lib import (
    asset_send,
    check_incoming_payment,
    emit,
    get_bytes,
    get_u64,
    guard,
    next_call_is,
    opt_in_asset,
    pay,
    rule,
    set_bytes,
    set_u64,
    sized,
)

NOW = Global.latest_timestamp()
LIST_NFT_SIGNATURE = "list_nft(axfer,uint64)void"
SELF = Global.current_application_address()


def S(status: Status) -> Expr:
    return Int(status.value)


def val(mv: MaybeValue) -> Expr:
    return Seq(mv, mv.value())


def exists(mv: MaybeValue) -> Expr:
    return Seq(mv, mv.hasValue())


def min_balance() -> Expr:
    return val(AccountParam.minBalance(SELF))


class TemplateState:
    admin = GlobalStateValue(TealType.bytes, descr="may change parameters for future jobs")
    step_bps = GlobalStateValue(TealType.uint64, descr="min bid decrement, basis points of best")
    step_floor = GlobalStateValue(TealType.uint64, descr="min bid decrement, absolute µAlgo")
    collateral_bps = GlobalStateValue(TealType.uint64, descr="collateral = ceil(price*bps/1e4)")
    min_duration = GlobalStateValue(TealType.uint64, descr="shortest bid/review window, s")
    max_duration = GlobalStateValue(TealType.uint64, descr="longest bid/exec/review window, s")
    commission_bps = GlobalStateValue(TealType.uint64, descr="pioneer commission on resale")
    job_counter = GlobalStateValue(TealType.uint64, descr="last job id")


def rep_name(addr: Expr) -> Expr:
    return Concat(Bytes(REP_BOX.prefix), addr)


def job_name(job_id: Expr) -> Expr:
    return Concat(Bytes(JOB_BOX.prefix), Itob(job_id))


def pioneer_name(cell: Expr, kind: Expr) -> Expr:
    return Concat(Bytes(PIONEER_BOX.prefix), Itob(cell), Itob(kind))


def listing_name(asset: Expr) -> Expr:
    return Concat(Bytes(LISTING_BOX.prefix), Itob(asset))


def ensure_rep(addr: Expr) -> Expr:
    """Create the reputation box of `addr` if absent (its MBR is inside the measured delta)."""
    return Pop(App.box_create(rep_name(addr), Int(REP_BOX.fixed_size)))


def rep_add(addr: Expr, field: str, amount: Expr) -> Expr:
    name = rep_name(addr)
    return set_u64(name, REP_BOX, field, get_u64(name, REP_BOX, field) + amount)


def credit(addr: Expr, amount: Expr) -> Expr:
    """Pull-over-push: credit a refund to `addr`; it withdraws it with `withdraw()`."""
    return If(amount > Int(0)).Then(
        Seq(
            rep_add(addr, "refundable", amount),
            emit("RefundCredited", addr, Itob(amount)),
        )
    )


def job_exists(box: Expr) -> Expr:
    return rule(exists(App.box_length(box)), "job_exists")


def build_template(
    job_approval: bytes, job_clear: bytes, job_uints: int, job_bytes: int
) -> Application:
    """The Template app; the Job program is installed in box `c` and pinned by its sha256."""
    import hashlib

    state = TemplateState()
    app = Application(
        "MobTemplate",
        descr="Descending-price job auctions with collateral, reputation and pioneer registry.",
        state=state,
        build_options=BuildOptions(avm_version=AVM_VERSION),
    )
    pages = (len(job_approval) + len(job_clear) + 2047) // 2048
    extra_pages = pages - 1
    code_size = len(job_approval)
    code_hash = hashlib.sha256(job_approval).digest()
    if code_size > 4096:  # one AVM stack value (AVM v8 has no ApprovalProgramPages)
        raise ValueError(f"Job program is {code_size} bytes, above 4096")
    code = App.box_extract(Bytes(JOB_CODE_BOX), Int(0), Int(code_size))

    def check_params(
        step_bps: Expr,
        collateral_bps: Expr,
        commission_bps: Expr,
        min_duration: Expr,
        max_duration: Expr,
    ) -> Expr:
        return Seq(
            rule(
                And(step_bps <= Int(BPS), collateral_bps <= Int(BPS), commission_bps <= Int(BPS)),
                "param_bps",
            ),
            rule(
                And(min_duration > Int(0), min_duration <= max_duration),
                "param_durations",
            ),
        )

    def set_params_expr(
        step_bps: abi.Uint64,
        step_floor: abi.Uint64,
        collateral_bps: abi.Uint64,
        min_duration: abi.Uint64,
        max_duration: abi.Uint64,
        commission_bps: abi.Uint64,
    ) -> Expr:
        return Seq(
            check_params(
                step_bps.get(),
                collateral_bps.get(),
                commission_bps.get(),
                min_duration.get(),
                max_duration.get(),
            ),
            rule(step_floor.get() <= Int(MAX_PRICE), "param_step_floor"),
            state.step_bps.set(step_bps.get()),
            state.step_floor.set(step_floor.get()),
            state.collateral_bps.set(collateral_bps.get()),
            state.min_duration.set(min_duration.get()),
            state.max_duration.set(max_duration.get()),
            state.commission_bps.set(commission_bps.get()),
        )

    @app.create
    @sized
    def create(
        step_bps: abi.Uint64,
        step_floor: abi.Uint64,
        collateral_bps: abi.Uint64,
        min_duration: abi.Uint64,
        max_duration: abi.Uint64,
        commission_bps: abi.Uint64,
    ) -> Expr:
        """Group: [appl create]. Should fail if: a ratio above 10000 bps, min duration 0 or
        above the max, step floor above MAX_PRICE."""
        return Seq(
            guard(),
            state.admin.set(Txn.sender()),
            state.job_counter.set(Int(0)),
            set_params_expr(
                step_bps, step_floor, collateral_bps, min_duration, max_duration, commission_bps
            ),
        )

    @app.update(bare=True)
    def update() -> Expr:
        """Should fail always: the market's rules never change under its users."""
        # `err` after the named rule: tealer sees the path end in failure
        return Seq(rule(Int(0), "no_update"), Err())

    @app.delete(bare=True)
    def delete() -> Expr:
        """Should fail always: the app holds collateral and refunds of many accounts."""
        return Seq(rule(Int(0), "no_delete"), Err())

    @app.external
    @sized
    def set_params(
        step_bps: abi.Uint64,
        step_floor: abi.Uint64,
        collateral_bps: abi.Uint64,
        min_duration: abi.Uint64,
        max_duration: abi.Uint64,
        commission_bps: abi.Uint64,
    ) -> Expr:
        """Group: [appl set_params] by the admin; live auctions keep their snapshotted params.
        Should fail if: caller is not the admin; invalid params (see create)."""
        return Seq(
            guard(),
            rule(Txn.sender() == state.admin.get(), "admin_only"),
            set_params_expr(
                step_bps, step_floor, collateral_bps, min_duration, max_duration, commission_bps
            ),
        )

    @app.external
    @sized
    def set_admin(new_admin: abi.Address) -> Expr:
        """Group: [appl set_admin]. Should fail if: caller is not the admin."""
        return Seq(
            guard(),
            rule(Txn.sender() == state.admin.get(), "admin_only"),
            state.admin.set(new_admin.get()),
        )

    @app.external
    @sized
    def install_job(
        mbr: abi.PaymentTransaction, offset: abi.Uint64, chunk: abi.DynamicBytes
    ) -> Expr:
        """Group: [pay admin->Template (code box MBR), appl install_job(mbr, offset, chunk)]
        once or more after create; box `c` (the Job program) plus empty references for the
        box I/O budget. Writes `chunk` at `offset`; once the box hashes to the sha256 compiled
        into this program it is frozen (no write can change the code of future Jobs).
        Should fail if: caller is not the admin; payment checks; chunk beyond the program
        size; the code is already complete; payment below the measured box MBR."""
        p = mbr.get()
        before = ScratchVar(TealType.uint64)
        return Seq(
            guard(),
            rule(Txn.sender() == state.admin.get(), "admin_only"),
            check_incoming_payment(p, Txn.sender(), "pay"),
            rule(offset.get() + Len(chunk.get()) <= Int(code_size), "chunk_range"),
            before.store(min_balance()),
            Pop(App.box_create(Bytes(JOB_CODE_BOX), Int(code_size))),
            # the code box is fixed once complete: only the committed Job can ever be created
            rule(Sha256(code) != Bytes(code_hash), "job_code_open"),
            App.box_replace(Bytes(JOB_CODE_BOX), offset.get(), chunk.get()),
            rule(p.amount() >= min_balance() - before.load(), "pay_covers_mbr"),
        )

    @app.external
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
        *,
        output: abi.Uint64,
    ) -> Expr:
        """Group: [pay client->Template (box MBR), appl request_job(mbr, ...)];
        boxes: job (id = job_counter + 1), client reputation, pioneer (cell, kind).
        Should fail if: payment not from the caller / not to the app / rekey or close set /
        below the measured MBR of the new boxes; unknown kind; reserve 0 or above MAX_PRICE;
        min price 0 or above the reserve; any argument of the wrong encoded size (`<arg>_len`);
        bid deadline outside [now + min, now + max]; execution deadline not after the bid
        deadline or too far; review window outside [min, max]; empty/too long CID; empty
        spec hash or unit name."""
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
        }
        parts: list[Expr] = []
        for f in JOB_BOX.fields.values():
            parts.append(values.get(f.name, BytesZero(Int(f.size))))
        parts.append(spec_cid.get())
        return Seq(
            guard(),
            check_incoming_payment(p, Txn.sender(), "pay"),
            rule(kind.get() <= Int(max(TaskKind).value), "kind_valid"),
            rule(And(reserve.get() > Int(0), reserve.get() <= Int(MAX_PRICE)), "reserve_range"),
            # a floor under the bids: a 1 µAlgo bid cannot lock the auction (dust-bid DoS)
            rule(
                And(min_price.get() > Int(0), min_price.get() <= reserve.get()), "min_price_range"
            ),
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

    @app.external
    @sized
    def bid(collateral: abi.PaymentTransaction, job_id: abi.Uint64, price: abi.Uint64) -> Expr:
        """Group: [pay bidder->Template (collateral + reputation box MBR if new),
               appl bid(collateral, job_id, price)]; boxes: job, bidder rep, previous best rep.
        The previous best bidder's collateral is credited to it (pull over push, see module).
        Should fail if: no such job; job not OPEN; at/after the bid deadline; bidder is the
        client; price below the job's min price or above the reserve; price not below best minus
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
            box.store(job_name(job_id.get())),
            job_exists(b),
            rule(get_u64(b, JOB_BOX, "status") == S(Status.OPEN), "job_open"),
            rule(get_u64(b, JOB_BOX, "bid_deadline") > NOW, "bid_before_deadline"),
            rule(Txn.sender() != get_bytes(b, JOB_BOX, "client"), "bid_not_client"),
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
            need.store(
                (price.get() * get_u64(b, JOB_BOX, "collateral_bps") + Int(BPS - 1)) / Int(BPS)
            ),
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

    @app.external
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

    @app.external
    @sized
    def cancel(job_id: abi.Uint64) -> Expr:
        """Group: [appl cancel(job_id)] by the client (fee covers one inner payment).
        Should fail if: no such job; caller not the client; not OPEN; a bid exists."""
        box = ScratchVar(TealType.bytes)
        before = ScratchVar(TealType.uint64)
        b = box.load()
        return Seq(
            guard(),
            box.store(job_name(job_id.get())),
            job_exists(b),
            rule(Txn.sender() == get_bytes(b, JOB_BOX, "client"), "cancel_by_client"),
            rule(get_u64(b, JOB_BOX, "status") == S(Status.OPEN), "job_open"),
            rule(get_u64(b, JOB_BOX, "bid_count") == Int(0), "cancel_before_first_bid"),
            before.store(min_balance()),
            Pop(App.box_delete(b)),
            pay(Txn.sender(), before.load() - min_balance()),
            emit("JobCancelled", Itob(job_id.get())),
        )

    @app.external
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
            box.store(job_name(job_id.get())),
            job_exists(b),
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

    @app.external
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
            box.store(job_name(job_id.get())),
            job_exists(b),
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
            program.store(code),
            # the installed code is exactly the committed Job (see install_job)
            rule(Sha256(program.load()) == Bytes(code_hash), "job_code_hash"),
            before.store(min_balance()),
            InnerTxnBuilder.Execute(
                {
                    TxnField.type_enum: TxnType.ApplicationCall,
                    TxnField.on_completion: OnComplete.NoOp,
                    TxnField.approval_program: program.load(),
                    TxnField.clear_state_program: Bytes(job_clear),
                    TxnField.global_num_uints: Int(job_uints),
                    TxnField.global_num_byte_slices: Int(job_bytes),
                    TxnField.extra_program_pages: Int(extra_pages),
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

    @app.external
    @sized
    def report(
        job_id: abi.Uint64, outcome: abi.Uint64, rating: abi.Uint64, nft: abi.Uint64
    ) -> Expr:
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
            box.store(job_name(job_id.get())),
            job_exists(b),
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
                    If(
                        get_bytes(pioneer.load(), PIONEER_BOX, "provider") == BytesZero(Int(32))
                    ).Then(
                        Seq(
                            App.box_put(
                                pioneer.load(),
                                Concat(
                                    provider.load(),
                                    Itob(nft.get()),
                                    Itob(Global.round()),
                                    Itob(job_id.get()),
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

    @app.external(read_only=True)
    @sized
    def check_map(asset: abi.Uint64, cell: abi.Uint64, kind: abi.Uint64) -> Expr:
        """Group: [Job.prepare_delivery -> inner appl check_map (this)], or a plain read;
        box: pioneer (cell, kind). Lets a Job accept a map its provider *bought* instead of
        made: the NFT must be the one the registry recorded for the job's (cell, kind) - the
        Job cannot read our boxes itself (no cross-app box access in AVM v8).
        Should fail if: (cell, kind) has no pioneer, or its registered NFT is another asset."""
        pname = pioneer_name(cell.get(), kind.get())
        return Seq(
            guard(),
            rule(exists(App.box_length(pname)), "map_registered"),
            # an unrecorded pioneer box is zero-filled: asset 0 matches no real asset
            rule(Btoi(get_bytes(pname, PIONEER_BOX, "asset")) == asset.get(), "map_registered"),
        )

    @app.external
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
            box.store(job_name(job_id.get())),
            job_exists(b),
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

    @app.external
    @sized
    def prepare_listing(
        mbr: abi.PaymentTransaction, nft: abi.Asset, cell: abi.Uint64, kind: abi.Uint64
    ) -> Expr:
        """Group: [pay seller->Template (opt-in + listing box MBR), appl prepare_listing,
               axfer seller->Template nft 1, appl list_nft(axfer, price)].
        Should fail if: payment checks; caller does not hold the NFT; (cell, kind) has no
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

    @app.external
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

    @app.external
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

    @app.external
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

    return app
