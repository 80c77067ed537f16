"""Template state shared by every method: global parameters, box names, reputation credits and
the Job program the Template creates (`JobProgram`)."""

import hashlib
from dataclasses import dataclass

from beaker import GlobalStateValue
from pyteal import App, Bytes, Concat, Expr, If, Int, Itob, Pop, ScratchVar, Seq, TealType, abi

from mob.contracts.constants import JOB_BOX, JOB_CODE_BOX, LISTING_BOX, PIONEER_BOX, REP_BOX
from mob.contracts.programs.pyteal_lib import emit, exists, get_u64, rule, set_u64


class TemplateState:
    admin = GlobalStateValue(TealType.bytes, descr="may change parameters for future jobs")
    step_bps = GlobalStateValue(TealType.uint64, descr="min bid decrement, basis points of best")
    step_floor = GlobalStateValue(TealType.uint64, descr="min bid decrement, absolute µAlgo")
    collateral_bps = GlobalStateValue(TealType.uint64, descr="collateral = ceil(price*bps/1e4)")
    min_duration = GlobalStateValue(TealType.uint64, descr="shortest bid/review window, s")
    max_duration = GlobalStateValue(TealType.uint64, descr="longest bid/exec/review window, s")
    commission_bps = GlobalStateValue(TealType.uint64, descr="pioneer commission on resale")
    job_counter = GlobalStateValue(TealType.uint64, descr="last job id")
    params_version = GlobalStateValue(
        TealType.uint64, descr="0 at create, + 1 per set_params (request/listing pin it)"
    )


state = TemplateState()


@dataclass(frozen=True)
class JobProgram:
    """The compiled Job the Template creates in `award`: its approval program is installed in
    box `c` (`install_job`) and pinned by its sha256, a constant of the Template program."""

    approval: bytes
    clear: bytes
    uints: int
    byte_slices: int

    def __post_init__(self) -> None:
        if self.size > 4096:  # one AVM stack value (AVM v8 has no ApprovalProgramPages)
            raise ValueError(f"Job program is {self.size} bytes, above 4096")

    @property
    def size(self) -> int:
        return len(self.approval)

    @property
    def extra_pages(self) -> int:
        return (len(self.approval) + len(self.clear) + 2047) // 2048 - 1

    @property
    def hash(self) -> Expr:
        return Bytes(hashlib.sha256(self.approval).digest())

    def installed(self) -> Expr:
        """The code box `c` read as one program (as many bytes as the Job's)."""
        return App.box_extract(Bytes(JOB_CODE_BOX), Int(0), Int(self.size))


def params_current(version: abi.Uint64) -> Expr:
    """Rule `params_current`: the caller built its call against the parameters in force (an
    admin `set_params` landing first bumps `params_version` and the call is refused)."""
    return rule(version.get() == state.params_version.get(), "params_current")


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


def load_job(box: ScratchVar, job_id: abi.Uint64) -> Expr:
    """Keep the name of job `job_id`'s box in `box`; rule `job_exists`."""
    return Seq(box.store(job_name(job_id.get())), job_exists(box.load()))
