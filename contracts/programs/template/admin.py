"""Template administration: create, the refused update / delete, the market parameters, the
admin key and the one-time install of the Job program (box `c`)."""

from collections.abc import Callable

from pyteal import (
    And,
    App,
    Bytes,
    Err,
    Expr,
    Int,
    Len,
    Pop,
    ScratchVar,
    Seq,
    Sha256,
    TealType,
    Txn,
    abi,
)

from mob.contracts.constants import BPS, JOB_CODE_BOX, MAX_DURATION, MAX_PRICE
from mob.contracts.programs.pyteal_lib import (
    check_incoming_payment,
    guard,
    min_balance,
    rule,
    sized,
)
from mob.contracts.programs.template.state import JobProgram, state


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
        # bounded windows: no deadline near 2**64 can lock a bidder's collateral for ever
        rule(max_duration <= Int(MAX_DURATION), "param_max_duration"),
    )


def set_params_expr(
    step_bps: abi.Uint64,
    step_floor: abi.Uint64,
    collateral_bps: abi.Uint64,
    min_duration: abi.Uint64,
    max_duration: abi.Uint64,
    commission_bps: abi.Uint64,
) -> Expr:
    """Rules param_bps, param_durations, param_max_duration, param_step_floor; then store the
    parameters (the caller sets `params_version`)."""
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


# create ------------------------------------------------------------------------------------
#   [0] appl  create(step_bps, step_floor, collateral_bps, min_duration, max_duration,
#             commission_bps)                                              sender: the admin
# rules: param_bps param_durations param_max_duration param_step_floor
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
    above the max, max duration above MAX_DURATION, step floor above MAX_PRICE."""
    return Seq(
        guard(),
        state.admin.set(Txn.sender()),
        state.job_counter.set(Int(0)),
        state.params_version.set(Int(0)),
        set_params_expr(
            step_bps, step_floor, collateral_bps, min_duration, max_duration, commission_bps
        ),
    )


# update (bare UpdateApplication) -----------------------------------------------------------
#   [0] appl  UpdateApplication                                            always refused
# rules: no_update
def update() -> Expr:
    """Should fail always: the market's rules never change under its users."""
    # `err` after the named rule: tealer sees the path end in failure
    return Seq(rule(Int(0), "no_update"), Err())


# delete (bare DeleteApplication) -----------------------------------------------------------
#   [0] appl  DeleteApplication                                            always refused
# rules: no_delete
def delete() -> Expr:
    """Should fail always: the app holds collateral and refunds of many accounts."""
    return Seq(rule(Int(0), "no_delete"), Err())


# set_params --------------------------------------------------------------------------------
#   [0] appl  set_params(step_bps, step_floor, collateral_bps, min_duration, max_duration,
#             commission_bps)                                              sender: the admin
# rules: admin_only param_bps param_durations param_max_duration param_step_floor
@sized
def set_params(
    step_bps: abi.Uint64,
    step_floor: abi.Uint64,
    collateral_bps: abi.Uint64,
    min_duration: abi.Uint64,
    max_duration: abi.Uint64,
    commission_bps: abi.Uint64,
) -> Expr:
    """Group: [appl set_params] by the admin; live auctions keep their snapshotted params,
    and `params_version` + 1 refuses any request_job / prepare_listing built against the old
    parameters (`params_current`: no front-running by the admin).
    Should fail if: caller is not the admin; invalid params (see create)."""
    return Seq(
        guard(),
        rule(Txn.sender() == state.admin.get(), "admin_only"),
        set_params_expr(
            step_bps, step_floor, collateral_bps, min_duration, max_duration, commission_bps
        ),
        state.params_version.set(state.params_version.get() + Int(1)),
    )


# set_admin ---------------------------------------------------------------------------------
#   [0] appl  set_admin(new_admin)                                         sender: the admin
# rules: admin_only
@sized
def set_admin(new_admin: abi.Address) -> Expr:
    """Group: [appl set_admin]. Should fail if: caller is not the admin."""
    return Seq(
        guard(),
        rule(Txn.sender() == state.admin.get(), "admin_only"),
        state.admin.set(new_admin.get()),
    )


# install_job (once or more after create, until the code box is complete) -------------------
#   [0] pay   admin -> Template          code box MBR
#   [1] appl  install_job(mbr, offset, chunk)      boxes: `c` + empty refs (box I/O budget)
# rules: admin_only pay_type pay_receiver pay_sender pay_rekey_to_zero pay_close_to_zero
#   chunk_range job_code_open pay_covers_mbr
def install_job_method(job: JobProgram) -> Callable[..., Expr]:
    """`install_job` for the Job program `job` (its size and sha256 are program constants)."""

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
            rule(offset.get() + Len(chunk.get()) <= Int(job.size), "chunk_range"),
            before.store(min_balance()),
            Pop(App.box_create(Bytes(JOB_CODE_BOX), Int(job.size))),
            # the code box is fixed once complete: only the committed Job can ever be created
            rule(Sha256(job.installed()) != job.hash, "job_code_open"),
            App.box_replace(Bytes(JOB_CODE_BOX), offset.get(), chunk.get()),
            rule(p.amount() >= min_balance() - before.load(), "pay_covers_mbr"),
        )

    return install_job
