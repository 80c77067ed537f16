"""Typed client of the Template contract: the only way other packages talk to it.

Every method builds the exact group the contract documents, sizes the payments (the contract
measures the real minimum-balance deltas and credits any surplus), and turns a logic error into
the typed exception of the rule that failed (`mob.contracts.errors`).
"""

from __future__ import annotations

import base64
import logging
from collections.abc import Sequence
from typing import Any

from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer, TransactionWithSigner
from algosdk.encoding import encode_address
from algosdk.v2client.algod import AlgodClient
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from mob.contracts.clients.box_carrier import add_carrier_calls
from mob.contracts.clients.client_base import (
    AppClient,
    CallResult,
    Program,
    Signer,
    asset_holding,
    box_value,
    execute,
    global_state,
    program,
    suggested,
    twsig,
)
from mob.contracts.constants import (
    EXCLUDED_SLOTS,
    JOB_BOX,
    JOB_CODE_BOX,
    LISTING_BOX,
    MAX_CALL_REFS,
    MAX_CID_LEN,
    MAX_DURATION,
    MAX_PRICE,
    PIONEER_BOX,
    REP_BOX,
    Status,
    TaskKind,
    box_mbr,
    job_box_name,
    listing_box_name,
    pioneer_box_name,
    rep_box_name,
    unit_name_bytes,
)
from mob.contracts.errors import ContractsError, NotFoundError, PriceError, TransactionRejected

log = logging.getLogger(__name__)

# Protocol minimum-balance constants, used only to size payments (the contract measures).
ACCOUNT_MBR = 100_000
ASSET_OPTIN_MBR = 100_000
APP_PAGE_MBR = 100_000
UINT_MBR = 28_500
BYTES_MBR = 50_000

# request_job: job ids referenced per request (8 references - reputation - pioneer box) and
# how often a request whose ids were all taken by concurrent clients is rebuilt
REQUEST_ID_WINDOW = 6
REQUEST_ATTEMPTS = 5
# default bid floor: reserve / 20 - a dust bid (1 µAlgo) would refuse every honest bid by the
# step rule; the contract requires 0 < min_price <= reserve (`min_price_range`)
DEFAULT_MIN_PRICE_DIVISOR = 20
# bytes of box I/O one box reference buys (the Job code box needs several)
BOX_REF_BYTES = 1024
# install_job chunk: the app args of one call hold at most 2048 bytes (selector, offset, prefix)
CODE_CHUNK = 2000
# box bytes an award reads beside the code: the job box (CID at most MAX_CID_LEN) and a rep box
AWARD_BOX_BYTES = JOB_BOX.fixed_size + MAX_CID_LEN + REP_BOX.fixed_size


class TemplateParams(BaseModel):
    """Market parameters of one Template (Global state)."""

    model_config = ConfigDict(frozen=True)

    step_bps: int = Field(default=100, ge=0, le=10_000, description="min decrement, bps of best")
    step_floor: int = Field(default=1_000, ge=0, le=MAX_PRICE, description="min decrement, µAlgo")
    collateral_bps: int = Field(default=2_000, ge=0, le=10_000, description="collateral ratio, bps")
    min_duration: int = Field(default=10, gt=0, description="shortest window, s")
    max_duration: int = Field(
        default=MAX_DURATION, gt=0, le=MAX_DURATION, description="longest window, s"
    )
    commission_bps: int = Field(
        default=500, ge=0, le=10_000, description="pioneer resale commission"
    )

    def args(self) -> list[int]:
        return [
            self.step_bps,
            self.step_floor,
            self.collateral_bps,
            self.min_duration,
            self.max_duration,
            self.commission_bps,
        ]


class JobRequest(BaseModel):
    """What a client posts: thesis 4.4.3 job request fields."""

    kind: TaskKind
    cell: int = Field(ge=0, lt=2**64, description="H3 index of the Moon cell")
    spec_hash: bytes = Field(description="sha256 of the canonical job-spec JSON")
    spec_cid: str = Field(min_length=1, max_length=MAX_CID_LEN)
    unit_name: str = Field(
        default="",
        max_length=8,
        description="expected NFT unit name (default: goldberg's name of cell)",
    )
    reserve: int = Field(gt=0, le=MAX_PRICE, description="µAlgo")
    min_price: int = Field(
        default=0,
        ge=0,
        le=MAX_PRICE,
        description="lowest admissible bid, µAlgo (0: the default, reserve / 20, at least 1)",
    )
    bid_deadline: int = Field(gt=0, description="unix s")
    exec_deadline: int = Field(gt=0, description="unix s")
    review_window: int = Field(gt=0, description="s")
    excluded: tuple[str, ...] = Field(
        default=(),
        max_length=EXCLUDED_SLOTS,
        description="addresses whose bids the job refuses (robots that failed this task)",
    )
    invited: str = Field(
        default="",
        description="the only address whose bids the job takes (a sub-job given to the robot "
        "that quoted it); empty: an open auction",
    )

    @field_validator("invited")
    @classmethod
    def _invited(cls, v: str) -> str:
        from algosdk.encoding import is_valid_address

        if v and not is_valid_address(v):
            raise ValueError(f"not an Algorand address: {v!r}")
        return v

    @field_validator("excluded")
    @classmethod
    def _addresses(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        from algosdk.encoding import is_valid_address

        bad = [a for a in v if not is_valid_address(a)]
        if bad:
            raise ValueError(f"not Algorand addresses: {bad}")
        return tuple(dict.fromkeys(v))  # one slot per address

    def excluded_bytes(self) -> bytes:
        """The `excluded` argument: EXCLUDED_SLOTS 32-byte public keys, zero for unused."""
        from algosdk.encoding import decode_address

        raw = b"".join(decode_address(a) for a in self.excluded)
        return raw.ljust(32 * EXCLUDED_SLOTS, b"\x00")

    @model_validator(mode="after")
    def _default_unit_name(self) -> JobRequest:
        if not self.unit_name:
            from mob.contracts.clients.nft import cell_unit_name

            try:
                self.unit_name = cell_unit_name(self.cell)
            except Exception as exc:  # goldberg refuses invalid cells
                raise ValueError(f"cell: {exc}") from exc
        return self

    @model_validator(mode="after")
    def _default_min_price(self) -> JobRequest:
        if not self.min_price:
            self.min_price = max(1, self.reserve // DEFAULT_MIN_PRICE_DIVISOR)
        if self.min_price > self.reserve:
            raise ValueError(f"min_price {self.min_price} above the reserve {self.reserve}")
        return self

    @field_validator("spec_hash")
    @classmethod
    def _hash32(cls, v: bytes) -> bytes:
        if len(v) != 32:
            raise ValueError("spec_hash must be 32 bytes (sha256)")
        return v


class JobInfo(BaseModel):
    job_id: int
    client: str
    kind: int
    cell: int
    spec_hash: bytes
    spec_cid: str
    reserve: int
    min_price: int
    bid_deadline: int
    exec_deadline: int
    review_window: int
    step_bps: int
    step_floor: int
    collateral_bps: int
    best_bidder: str | None
    best_price: int
    best_collateral: int
    best_round: int
    bid_count: int
    status: Status
    job_app: int
    unit_name: str
    excluded: tuple[str, ...] = ()  # bidders the job refuses (`bid_not_excluded`)
    invited: str | None = None  # the only bidder the job takes (`bid_by_invited`); None: any


class Reputation(BaseModel):
    completed: int = 0
    failed: int = 0
    rejected_as_provider: int = 0
    rejections_as_client: int = 0
    earned: int = 0
    refundable: int = 0
    rating_sum: int = 0
    rating_count: int = 0


class Pioneer(BaseModel):
    provider: str
    asset: int
    round: int
    job_id: int
    buyer: str | None = None  # the map's last buyer on the resale market (None: not sold)


class Listing(BaseModel):
    seller: str
    price: int
    cell: int
    kind: int
    active: bool


ZERO_ADDRESS = encode_address(bytes(32))


def excluded_addresses(raw: bytes) -> tuple[str, ...]:
    """The addresses in a job box's `excluded` field (zero slots skipped)."""
    keys = (raw[k : k + 32] for k in range(0, len(raw), 32))
    return tuple(encode_address(k) for k in keys if k != bytes(32))


def job_id_taken(message: str) -> bool:
    """Did algod refuse a `request_job` group because the job id the contract took was not
    among the job boxes it referenced (other clients' requests landed first)?"""
    return f"invalid Box reference {JOB_BOX.prefix.hex()}" in message.replace("0x", "")


def collateral_for(price: int, collateral_bps: int, min_balance: int = ACCOUNT_MBR) -> int:
    """ceil(price x ratio / 1e4), as the contract computes it."""
    return max((price * collateral_bps + 9_999) // 10_000, min_balance)


def min_step(best: int, step_bps: int, step_floor: int) -> int:
    return max(step_floor, best * step_bps // 10_000)


class TemplateClient(AppClient):
    """Client of one deployed Template app.

    Every ABI method has an `add_<method>(atc, ...)` builder that composes the group the
    contract documents into an `AtomicTransactionComposer` (`add_create`, `add_install_job`,
    `add_set_params`, `add_set_admin`, `add_request_job`, `add_bid`, `add_withdraw`,
    `add_cancel`, `add_expire`, `add_award`, `add_close_job`, `add_list_nft` - the
    prepare_listing + list_nft group -, `add_buy`, `add_delist`, `add_check_map`); the typed
    methods send those groups, and the journalled callers (robot daemons, orders) sign them
    unsent (`client_base.signed_group`). `report` has none: only a Job calls it (inner).
    """

    def __init__(self, algod: AlgodClient, app_id: int) -> None:
        super().__init__(algod, app_id, "MobTemplate")
        self.job_prog: Program = program("MobJob")

    # -- deployment -----------------------------------------------------------------------
    @staticmethod
    def add_create(
        atc: AtomicTransactionComposer, algod: AlgodClient, creator: Signer, params: TemplateParams
    ) -> None:
        """[appl create(params)] with the Template's programs and schema."""
        prog = program("MobTemplate")
        uints, byts = prog.global_schema
        atc.add_method_call(
            app_id=0,
            method=prog.method("create"),
            sender=creator.address,
            sp=suggested(algod),
            signer=creator.signer,
            method_args=params.args(),  # type: ignore[arg-type]
            approval_program=prog.approval,
            clear_program=prog.clear,
            global_schema=transaction.StateSchema(uints, byts),  # type: ignore[no-untyped-call]
            local_schema=transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
            extra_pages=prog.extra_pages,
        )

    @classmethod
    def deploy(
        cls, algod: AlgodClient, creator: Signer, params: TemplateParams | None = None
    ) -> TemplateClient:
        """Create the Template app and fund its account minimum balance."""
        atc = AtomicTransactionComposer()
        cls.add_create(atc, algod, creator, params or TemplateParams())
        res = execute(algod, atc)
        app_id = int(res.tx_info["application-index"])
        client = cls(algod, app_id)
        # fund the app account's own minimum balance (no hard-coding: read it from params)
        funding = AtomicTransactionComposer()
        funding.add_transaction(client.payment(creator, ACCOUNT_MBR))
        execute(algod, funding)
        client.install_job(creator)
        log.info("Template deployed: app %d at %s", app_id, client.address)
        return client

    def code_refs(self, extra_bytes: int = 0) -> list[tuple[int, bytes]]:
        """Box references for a call that reads the Job code box: the box itself and empty
        references, enough box I/O budget for the code plus `extra_bytes` of other boxes."""
        need = len(self.job_prog.approval) + extra_bytes
        n = -(-need // BOX_REF_BYTES)
        return [(self.app_id, JOB_CODE_BOX)] + [(0, b"")] * (n - 1)

    def install_job(self, admin: Signer) -> list[CallResult]:
        """Write the compiled Job program into the code box (admin, once after create); the
        Template freezes it when its sha256 matches the one compiled in."""
        code = self.job_prog.approval
        return [
            self.send(self.add_install_job, admin, off) for off in range(0, len(code), CODE_CHUNK)
        ]

    def add_install_job(self, atc: AtomicTransactionComposer, admin: Signer, offset: int) -> None:
        """[pay admin->Template (code box MBR, with the first chunk), appl install_job(mbr,
        offset, chunk)]: the `CODE_CHUNK` bytes of the Job program from `offset`."""
        code = self.job_prog.approval
        mbr = box_mbr(JOB_CODE_BOX, len(code)) if offset == 0 else 0
        self.add_call(
            atc,
            admin,
            "install_job",
            [self.payment(admin, mbr), offset, code[offset : offset + CODE_CHUNK]],
            extra_boxes=self.code_refs(),
        )

    # -- reads ----------------------------------------------------------------------------
    def params(self) -> TemplateParams:
        g = global_state(self.algod, self.app_id)
        return TemplateParams(
            step_bps=int(g["step_bps"]),
            step_floor=int(g["step_floor"]),
            collateral_bps=int(g["collateral_bps"]),
            min_duration=int(g["min_duration"]),
            max_duration=int(g["max_duration"]),
            commission_bps=int(g["commission_bps"]),
        )

    def state(self) -> dict[str, int | bytes]:
        return global_state(self.algod, self.app_id)

    def admin(self) -> str:
        return encode_address(self.state()["admin"])

    def job_counter(self) -> int:
        return int(self.state()["job_counter"])

    def params_version(self) -> int:
        """The Template's parameter version (0 at create, + 1 per `set_params`): request_job
        and prepare_listing carry it and are refused once it changed (`params_current`)."""
        return int(self.state().get("params_version", 0))

    def job(self, job_id: int) -> JobInfo:
        raw = box_value(self.algod, self.app_id, job_box_name(job_id))
        if raw is None:
            raise NotFoundError(f"job {job_id} has no box on Template {self.app_id}")
        d: dict[str, Any] = JOB_BOX.decode(raw)
        d["job_id"] = job_id
        d["best_bidder"] = None if d["best_bidder"] == ZERO_ADDRESS else d["best_bidder"]
        d["unit_name"] = bytes(d["unit_name"]).rstrip(b"\x00").decode()
        d["excluded"] = excluded_addresses(bytes(d["excluded"]))
        d["invited"] = None if d["invited"] == ZERO_ADDRESS else d["invited"]
        return JobInfo(**d)

    def job_exists(self, job_id: int) -> bool:
        return box_value(self.algod, self.app_id, job_box_name(job_id)) is not None

    def reputation(self, address: str) -> Reputation | None:
        raw = box_value(self.algod, self.app_id, rep_box_name(address))
        return None if raw is None else Reputation.model_validate(REP_BOX.decode(raw))

    def pioneer(self, cell: int, kind: int) -> Pioneer | None:
        raw = box_value(self.algod, self.app_id, pioneer_box_name(cell, kind))
        if raw is None:
            return None
        d: dict[str, Any] = PIONEER_BOX.decode(raw)
        if d["provider"] == ZERO_ADDRESS:
            return None
        d["buyer"] = None if d["buyer"] == ZERO_ADDRESS else d["buyer"]
        return Pioneer(**d)

    def listing(self, asset_id: int) -> Listing | None:
        raw = box_value(self.algod, self.app_id, listing_box_name(asset_id))
        if raw is None:
            return None
        d = LISTING_BOX.decode(raw)
        return Listing(
            seller=str(d["seller"]),
            price=int(d["price"]),
            cell=int(d["cell"]),
            kind=int(d["kind"]),
            active=bool(d["active"]),
        )

    def box_names(self, prefix: bytes) -> list[bytes]:
        """Names of this app's boxes starting with `prefix` (algod lists them all)."""
        resp: Any = self.algod.application_boxes(self.app_id)
        names = (base64.b64decode(b["name"]) for b in resp.get("boxes", []) or [])
        return sorted(n for n in names if n.startswith(prefix))

    def registry(self) -> list[tuple[int, int, Pioneer]]:
        """Every recorded pioneer: (cell, kind, record), from the registry boxes."""
        out = []
        for name in self.box_names(PIONEER_BOX.prefix):
            body = name[len(PIONEER_BOX.prefix) :]
            cell, kind = int.from_bytes(body[:8], "big"), int.from_bytes(body[8:16], "big")
            p = self.pioneer(cell, kind)
            if p is not None:
                out.append((cell, kind, p))
        return out

    def registry_entry(self, asset_id: int) -> tuple[int, int] | None:
        """(cell, kind) the registry records `asset_id` for, or None (not a registered map)."""
        return next(((c, k) for c, k, p in self.registry() if p.asset == asset_id), None)

    def listings(self) -> dict[int, Listing]:
        """Every resale listing (prepared or active), by asset id."""
        out = {}
        for name in self.box_names(LISTING_BOX.prefix):
            asset = int.from_bytes(name[len(LISTING_BOX.prefix) :], "big")
            listing = self.listing(asset)
            if listing is not None:
                out[asset] = listing
        return out

    def balance(self) -> int:
        return int(self.algod.account_info(self.address)["amount"])  # type: ignore[index, call-overload]

    # -- plumbing -------------------------------------------------------------------------
    def _box(self, name: bytes) -> tuple[int, bytes]:
        return (self.app_id, name)

    def _has_box(self, name: bytes) -> bool:
        return box_value(self.algod, self.app_id, name) is not None

    def rep_mbr_if_missing(self, address: str) -> int:
        name = rep_box_name(address)
        return 0 if self._has_box(name) else box_mbr(name, REP_BOX.fixed_size)

    def add_call(
        self,
        atc: AtomicTransactionComposer,
        who: Signer,
        method: str,
        args: list[Any],
        *,
        inner: int = 0,
        boxes: list[bytes] | None = None,
        accounts: list[str] | None = None,
        apps: list[int] | None = None,
        assets: list[int] | None = None,
        fee: int | None = None,
        on_complete: transaction.OnComplete = transaction.OnComplete.NoOpOC,
        extra_boxes: list[tuple[int, bytes]] | None = None,
    ) -> int:
        """One ABI call of this app into `atc` (what every builder adds); returns its fee.
        The fee pays `inner` inner transactions (pooling); `award` always carries the Job code
        box references (`code_refs`)."""
        if method == "award" and extra_boxes is None:
            extra_boxes = self.code_refs(AWARD_BOX_BYTES)
        refs = [self._box(b) for b in boxes or []] + list(extra_boxes or [])
        return self.add_method(
            atc, who, method, args, inner, fee, refs, accounts, apps, assets, on_complete
        )

    def call(
        self,
        who: Signer,
        method: str,
        args: list[Any],
        *,
        inner: int = 0,
        boxes: list[bytes] | None = None,
        accounts: list[str] | None = None,
        apps: list[int] | None = None,
        assets: list[int] | None = None,
        before: list[TransactionWithSigner] | None = None,
        fee: int | None = None,
        on_complete: transaction.OnComplete = transaction.OnComplete.NoOpOC,
        extra_boxes: list[tuple[int, bytes]] | None = None,
    ) -> CallResult:
        """Low-level ABI call (the attack tests build on it): `before`, then `add_call`."""
        atc = AtomicTransactionComposer()
        for t in before or []:
            atc.add_transaction(t)
        self.add_call(
            atc,
            who,
            method,
            args,
            inner=inner,
            boxes=boxes,
            accounts=accounts,
            apps=apps,
            assets=assets,
            fee=fee,
            on_complete=on_complete,
            extra_boxes=extra_boxes,
        )
        return execute(self.algod, atc)

    def payment(
        self, who: Signer, amount: int, receiver: str | None = None
    ) -> TransactionWithSigner:
        sp = suggested(self.algod)
        return twsig(transaction.PaymentTxn(who.address, sp, receiver or self.address, amount), who)

    # -- admin methods --------------------------------------------------------------------
    def set_params(self, admin: Signer, params: TemplateParams) -> CallResult:
        return self.send(self.add_set_params, admin, params)

    def add_set_params(
        self, atc: AtomicTransactionComposer, admin: Signer, params: TemplateParams
    ) -> None:
        """[appl set_params(params)] by the admin."""
        self.add_call(atc, admin, "set_params", params.args())  # type: ignore[arg-type]

    def set_admin(self, admin: Signer, new_admin: str) -> CallResult:
        return self.send(self.add_set_admin, admin, new_admin)

    def add_set_admin(self, atc: AtomicTransactionComposer, admin: Signer, new_admin: str) -> None:
        """[appl set_admin(new_admin)] by the admin."""
        self.add_call(atc, admin, "set_admin", [new_admin])

    # -- market methods -------------------------------------------------------------------
    def request_mbr(self, client: str, req: JobRequest, job_id: int) -> int:
        job = box_mbr(job_box_name(job_id), JOB_BOX.fixed_size + len(req.spec_cid.encode()))
        pname = pioneer_box_name(req.cell, int(req.kind))
        pioneer = 0 if self._has_box(pname) else box_mbr(pname, PIONEER_BOX.fixed_size)
        return job + pioneer + self.rep_mbr_if_missing(client)

    def request_job_group(
        self,
        client: Signer,
        req: JobRequest,
        first_id: int | None = None,
        *,
        params_version: int | None = None,
        carrier: int | None = None,
        window: int = REQUEST_ID_WINDOW,
    ) -> AtomicTransactionComposer:
        """The request group, unsent (`add_request_job`)."""
        atc = AtomicTransactionComposer()
        self.add_request_job(
            atc,
            client,
            req,
            first_id,
            params_version=params_version,
            carrier=carrier,
            window=window,
        )
        return atc

    def add_request_job(
        self,
        atc: AtomicTransactionComposer,
        client: Signer,
        req: JobRequest,
        first_id: int | None = None,
        *,
        params_version: int | None = None,
        carrier: int | None = None,
        window: int = REQUEST_ID_WINDOW,
    ) -> None:
        """[pay client->Template (box MBR), appl request_job, appl carrier ...] into `atc`.

        The contract takes the job id `job_counter + 1` when the call is evaluated, and the
        AVM only lets it write a box the call references. Another client may post first, so
        the call references the job boxes of `REQUEST_ID_WINDOW` consecutive ids from
        `first_id` (default: the counter + 1) - as many as the 8 references of a call leave
        beside the reputation and pioneer boxes - and stays valid while fewer than that many
        requests land before it. (Job box names have one length, so the MBR is the same for
        any of those ids; a surplus, e.g. a pioneer box another request just created, is
        credited to the client.)

        The call carries `params_version` (default: the Template's current one; pass the
        version whose parameters the client was shown to pin them): the contract refuses it
        if an admin `set_params` landed in between (`params_current`).

        `window` > `REQUEST_ID_WINDOW` references that many ids: the ids beyond the call's own
        go on NoOp calls to the box-reference `carrier` app (`box_carrier`; box references
        are pooled across a group), 7 a call, each one minimum fee more."""
        if first_id is None:
            first_id = self.job_counter() + 1
        if params_version is None:
            params_version = self.params_version()
        mbr = self.request_mbr(client.address, req, first_id)
        self.add_call(
            atc,
            client,
            "request_job",
            [
                self.payment(client, mbr),
                int(req.kind),
                req.cell,
                req.spec_hash,
                req.spec_cid,
                unit_name_bytes(req.unit_name),
                req.reserve,
                req.min_price,
                req.bid_deadline,
                req.exec_deadline,
                req.review_window,
                params_version,
                req.excluded_bytes(),
                req.invited or ZERO_ADDRESS,
            ],
            boxes=[
                *(job_box_name(first_id + k) for k in range(REQUEST_ID_WINDOW)),
                rep_box_name(client.address),
                pioneer_box_name(req.cell, int(req.kind)),
            ],
        )
        if window > REQUEST_ID_WINDOW:
            if carrier is None:
                raise ContractsError(
                    f"window: {window} ids need a box-reference carrier app (box_carrier)"
                )
            add_carrier_calls(
                atc,
                client,
                self.algod.suggested_params(),
                carrier,
                self.app_id,
                [job_box_name(first_id + k) for k in range(REQUEST_ID_WINDOW, window)],
            )

    def request_job(
        self,
        client: Signer,
        req: JobRequest,
        *,
        attempts: int = REQUEST_ATTEMPTS,
        params_version: int | None = None,
    ) -> tuple[int, CallResult]:
        """Post a job request; returns (job_id, result).

        Concurrent clients race for the next job id: a group whose referenced ids were all
        taken by the time it was evaluated is refused (`job_id_taken`) and never commits, so
        it is rebuilt from a fresh read of the counter, at most `attempts` times."""
        attempt = 1
        while True:
            try:
                res = execute(
                    self.algod,
                    self.request_job_group(client, req, params_version=params_version),
                )
            except TransactionRejected as exc:
                if attempt >= attempts or not job_id_taken(str(exc)):
                    raise
                log.info("request_job: job ids taken by other clients, retrying (%d)", attempt)
                attempt += 1
                continue
            return int(res.return_value), res

    def bid(self, bidder: Signer, job_id: int, price: int) -> CallResult:
        """Bid `price`; the group carries ceil(price x ratio) collateral (+ rep box MBR)."""
        return self.send(self.add_bid, bidder, self.job(job_id), price)

    def add_bid(
        self,
        atc: AtomicTransactionComposer,
        bidder: Signer,
        job: JobInfo,
        price: int,
        rivals: Sequence[str] = (),
    ) -> None:
        """[pay bidder->Template (collateral + rep box MBR if new), appl bid(pay, job,
        price)] into `atc`; `job` is the job box as read (the outbid leader's rep box).

        `rivals`: bidders whose bids may land first (announced intents, most likely first).
        The bid credits the collateral of whoever leads when it lands, so their rep boxes are
        referenced too, as many as the call's references allow: a valid bid is then not refused
        for naming a leader that was outbid in the meantime."""
        amount = collateral_for(price, job.collateral_bps) + self.rep_mbr_if_missing(bidder.address)
        boxes = [job_box_name(job.job_id), rep_box_name(bidder.address)]
        for leader in (job.best_bidder, *rivals):
            if len(boxes) >= MAX_CALL_REFS:
                break
            if leader is not None and leader != bidder.address:
                box = rep_box_name(leader)  # its collateral is credited back
                if box not in boxes:
                    boxes.append(box)
        self.add_call(
            atc, bidder, "bid", [self.payment(bidder, amount), job.job_id, price], boxes=boxes
        )

    def withdraw(self, who: Signer) -> CallResult:
        return self.send(self.add_withdraw, who)

    def add_withdraw(self, atc: AtomicTransactionComposer, who: Signer) -> None:
        """[appl withdraw()] (the fee pays the inner payment of what `who` is owed)."""
        self.add_call(atc, who, "withdraw", [], inner=1, boxes=[rep_box_name(who.address)])

    def cancel(self, client: Signer, job_id: int) -> CallResult:
        return self.send(self.add_cancel, client, job_id)

    def add_cancel(self, atc: AtomicTransactionComposer, client: Signer, job_id: int) -> None:
        """[appl cancel(job_id)] by the client (the fee pays the inner refund)."""
        self.add_call(atc, client, "cancel", [job_id], inner=1, boxes=[job_box_name(job_id)])

    def expire(self, who: Signer, job_id: int) -> CallResult:
        return self.send(self.add_expire, who, self.job(job_id))

    def add_expire(self, atc: AtomicTransactionComposer, who: Signer, job: JobInfo) -> None:
        """[appl expire(job_id)] after the bid deadline of a job nobody awarded; `job` is the
        job box as read (the client's and the best bidder's rep boxes are credited)."""
        boxes = [job_box_name(job.job_id), rep_box_name(job.client)]
        if job.best_bidder is not None and job.best_bidder != job.client:
            boxes.append(rep_box_name(job.best_bidder))  # its collateral is credited back
        self.add_call(atc, who, "expire", [job.job_id], boxes=boxes)

    def award_mbr(self) -> int:
        uints, byts = self.job_prog.global_schema
        return (
            APP_PAGE_MBR * (1 + self.job_prog.extra_pages)
            + UINT_MBR * uints
            + BYTES_MBR * byts
            + ACCOUNT_MBR
        )

    def award(self, who: Signer, job_id: int) -> tuple[int, CallResult]:
        """Create the Job instance; returns (job app id, result)."""
        res = self.send(self.add_award, who, job_id)
        return int(res.return_value), res

    def add_award(self, atc: AtomicTransactionComposer, who: Signer, job_id: int) -> None:
        """[pay client|winner->Template (Job app MBR + Job account min balance), appl
        award(mbr, job_id)] with the Job code box references; `who` sponsors the Job."""
        self.add_call(
            atc,
            who,
            "award",
            [self.payment(who, self.award_mbr()), job_id],
            inner=2,
            boxes=[job_box_name(job_id), rep_box_name(who.address)],
        )

    def close_job(self, who: Signer, job_id: int) -> CallResult:
        return self.send(self.add_close_job, who, self.job(job_id))

    def add_close_job(self, atc: AtomicTransactionComposer, who: Signer, job: JobInfo) -> None:
        """[appl close_job(job_id, job_app, sponsor)] once the job is final (anyone): the
        Job app is deleted, its MBRs credited to the sponsor (read from the Job app)."""
        g = global_state(self.algod, job.job_app)
        sponsor = encode_address(g["sponsor"])
        boxes = [job_box_name(job.job_id), rep_box_name(sponsor)]
        if job.client != sponsor:
            boxes.append(rep_box_name(job.client))
        self.add_call(
            atc, who, "close_job", [job.job_id, job.job_app, sponsor], inner=2, boxes=boxes
        )

    def check_map(
        self, who: Signer, asset_id: int, cell: int, kind: int, provider: str | None = None
    ) -> CallResult:
        return self.send(self.add_check_map, who, asset_id, cell, kind, provider)

    def add_check_map(
        self,
        atc: AtomicTransactionComposer,
        who: Signer,
        asset_id: int,
        cell: int,
        kind: int,
        provider: str | None = None,
    ) -> None:
        """[appl check_map(asset, cell, kind, provider)] as a plain read (a Job calls it
        inner): may `provider` (default: the caller) deliver this map for (cell, kind)?"""
        self.add_call(
            atc,
            who,
            "check_map",
            [asset_id, cell, kind, provider or who.address],
            boxes=[pioneer_box_name(cell, kind)],
        )

    # -- resale methods -------------------------------------------------------------------
    def list_nft(
        self,
        seller: Signer,
        asset_id: int,
        cell: int,
        kind: int,
        price: int,
        *,
        params_version: int | None = None,
    ) -> CallResult:
        """Escrow a registered map NFT in the Template and list it at `price`."""
        return self.send(
            self.add_list_nft,
            seller,
            asset_id,
            cell,
            kind,
            price,
            params_version=params_version,
        )

    def add_list_nft(
        self,
        atc: AtomicTransactionComposer,
        seller: Signer,
        asset_id: int,
        cell: int,
        kind: int,
        price: int,
        *,
        params_version: int | None = None,
    ) -> None:
        """[pay seller->Template (opt-in + listing box MBR), appl prepare_listing, axfer NFT,
        appl list_nft(axfer, price)] into `atc`: the group both methods document.
        prepare_listing carries `params_version` (default: the Template's current one; pass
        the version whose commission the seller was shown): refused once an admin
        `set_params` landed in between (`params_current`)."""
        if params_version is None:
            params_version = self.params_version()
        lname = listing_box_name(asset_id)
        mbr = (
            ASSET_OPTIN_MBR
            + box_mbr(lname, LISTING_BOX.fixed_size)
            + self.rep_mbr_if_missing(seller.address)
        )
        self.add_call(
            atc,
            seller,
            "prepare_listing",
            [self.payment(seller, mbr), asset_id, cell, kind, params_version],
            inner=1,
            boxes=[lname, pioneer_box_name(cell, kind), rep_box_name(seller.address)],
        )
        xfer = transaction.AssetTransferTxn(
            seller.address, suggested(self.algod), self.address, 1, asset_id
        )
        self.add_call(atc, seller, "list_nft", [twsig(xfer, seller), price], boxes=[lname])

    def buy(self, buyer: Signer, asset_id: int, *, max_price: int | None = None) -> CallResult:
        """Opt in (if needed), pay the listing price and receive the NFT atomically."""
        return self.send(self.add_buy, buyer, asset_id, max_price=max_price)

    def add_buy(
        self,
        atc: AtomicTransactionComposer,
        buyer: Signer,
        asset_id: int,
        *,
        max_price: int | None = None,
    ) -> Listing:
        """[axfer opt-in (if needed), pay price, appl buy(pay, nft, seller)] into `atc`;
        returns the listing it answers (NotFoundError when not actively listed, PriceError
        when listed above `max_price`). The payment is for the price read here and the
        contract requires exactly the listing's price, so a relisting in between is refused
        on chain rather than paid."""
        listing = self.listing(asset_id)
        if listing is None or not listing.active:
            raise NotFoundError(f"asset {asset_id} is not listed on Template {self.app_id}")
        if max_price is not None and listing.price > max_price:
            raise PriceError(
                f"max_price: asset {asset_id} is listed at {listing.price} µAlgo, "
                f"above the {max_price} allowed"
            )
        if asset_holding(self.algod, buyer.address, asset_id) is None:
            optin = transaction.AssetTransferTxn(
                buyer.address, suggested(self.algod), buyer.address, 0, asset_id
            )
            atc.add_transaction(twsig(optin, buyer))
        pioneer = self.pioneer(listing.cell, listing.kind)
        boxes = [listing_box_name(asset_id), pioneer_box_name(listing.cell, listing.kind)]
        if pioneer is not None:
            boxes.append(rep_box_name(pioneer.provider))
        self.add_call(
            atc,
            buyer,
            "buy",
            [self.payment(buyer, listing.price), asset_id, listing.seller],
            inner=2,
            boxes=boxes,
        )
        return listing

    def delist(self, seller: Signer, asset_id: int) -> CallResult:
        return self.send(self.add_delist, seller, asset_id)

    def add_delist(self, atc: AtomicTransactionComposer, seller: Signer, asset_id: int) -> None:
        """[appl delist(nft)] by the seller: the NFT and the MBRs back."""
        self.add_call(
            atc, seller, "delist", [asset_id], inner=2, boxes=[listing_box_name(asset_id)]
        )
