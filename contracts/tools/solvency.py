"""The market's solvency invariant, recomputed from chain state only (pure: views in, findings out).

A *view* is what algod serves about the market after a transaction group: the Template's account
(balance, min balance, asset holdings, box and created-app counts), all its boxes, and for every
Job app a job box names, the Job's global state and account and its escrow's account. Nothing here
trusts the typed clients or the events; the box layouts come from `mob.contracts.constants`.

What each contract owes (µAlgo):

* **Template** ``owed = Σ best_collateral (job boxes OPEN with a bid) + Σ refundable (rep boxes)``;
  ``locked = min balance`` which must equal the protocol MBR recomputed from the boxes and the
  created Job apps (``base + Σ (2500 + 400·(|name| + |value|)) + Σ app MBR + base·assets``), so no
  Algo is locked that nobody can get back; ``balance >= locked + owed``.
* **Job** (live = AWARDED / FUNDED / DELIVERED): ``owed = collateral·[live] + held_mbr``, ``locked =
  min balance - base·holdings`` (closing the NFT holding frees its MBR, which `held_mbr` returns to
  the provider); ``balance >= locked + owed``.
* **Escrow** of a FUNDED or DELIVERED Job: auth address = the Job, ``balance >= price + min
  balance``; after a final status it is no longer rekeyed to the Job.
* **NFTs**: an active listing box means the Template holds the unit; a DELIVERED Job holds its NFT;
  every asset holding of a contract belongs to a listing / the job's NFT.

``surplus = balance - locked - owed`` must be >= 0 and never decrease across a group: every method
moves exactly what it credits or frees, so a lower surplus means someone was paid what was owed to
somebody else. `check_group` classifies the Algo deltas of one group from the block's apply data and
refuses any payment *by a contract* (an inner transaction of the Template or of a Job, from its
account or its escrow) to an account that is not a party of that payment.
"""

from __future__ import annotations

import base64
import functools
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from algosdk.encoding import encode_address
from algosdk.logic import get_application_address

from mob.contracts import constants
from mob.contracts.constants import (
    BPS,
    FINAL_STATUSES,
    JOB_BOX,
    LISTING_BOX,
    MAX_CID_LEN,
    PIONEER_BOX,
    REP_BOX,
    Status,
)

ZERO_ADDRESS = encode_address(bytes(32))


@functools.lru_cache(maxsize=1 << 16)
def enc(raw: bytes) -> str:
    """Address text of 32 raw bytes (memoized: the checker runs after every group)."""
    return str(encode_address(raw))


@functools.lru_cache(maxsize=1 << 14)
def app_address(app_id: int) -> str:
    return str(get_application_address(app_id))


@functools.lru_cache(maxsize=1 << 16)
def _decode(prefix: bytes, value: bytes) -> dict[str, Any]:
    layout = {b.prefix: b for b in (JOB_BOX, REP_BOX, LISTING_BOX)}[prefix]
    return layout.decode(value)


# boxes of the market itself (the installed Job program), not owed to anybody
OWN_BOXES = {b for b in (getattr(constants, "JOB_CODE_BOX", None),) if isinstance(b, bytes)}
LIVE = (Status.AWARDED, Status.FUNDED, Status.DELIVERED)


@dataclass(frozen=True)
class Protocol:
    """Consensus minimum-balance parameters (go-algorand v3.17). Used only to *explain* the min
    balance algod reports (a wrong value shows up as an unexplained MBR, never silently)."""

    min_balance: int = 100_000  # account base = one asset opt-in = one app page
    schema_entry: int = 25_000
    schema_uint: int = 3_500
    schema_bytes: int = 25_000
    box_flat: int = 2_500
    box_byte: int = 400

    def box_mbr(self, name: bytes, value_len: int) -> int:
        return self.box_flat + self.box_byte * (len(name) + value_len)

    def created_apps_mbr(self, apps: int, extra_pages: int, uints: int, byte_slices: int) -> int:
        return (
            self.min_balance * (apps + extra_pages)
            + (self.schema_entry + self.schema_uint) * uints
            + (self.schema_entry + self.schema_bytes) * byte_slices
        )


PROTOCOL = Protocol()


@dataclass(frozen=True)
class Finding:
    rule: str  # short name of the broken property
    where: str  # "template 1001", "job 1234", "escrow ABC..", "group <round>:<i>"
    detail: str

    def __str__(self) -> str:
        return f"[{self.rule}] {self.where}: {self.detail}"


@dataclass(frozen=True)
class AccountView:
    address: str
    balance: int = 0
    min_balance: int = 0
    auth_addr: str | None = None
    assets: Mapping[int, int] = field(default_factory=dict)  # asset id -> amount (opted in)
    created_apps: int = 0
    extra_pages: int = 0
    schema_uints: int = 0
    schema_bytes: int = 0
    boxes: int = 0
    box_bytes: int = 0

    @classmethod
    def from_algod(cls, info: Mapping[str, Any]) -> AccountView:
        """From algod's `GET /v2/accounts/{address}` JSON."""
        schema = info.get("apps-total-schema") or {}
        return cls(
            address=str(info["address"]),
            balance=int(info.get("amount", 0)),
            min_balance=int(info.get("min-balance", 0)),
            auth_addr=info.get("auth-addr") or None,
            assets={int(a["asset-id"]): int(a["amount"]) for a in info.get("assets") or []},
            created_apps=int(info.get("total-created-apps", 0)),
            extra_pages=int(info.get("apps-total-extra-pages", 0)),
            schema_uints=int(schema.get("num-uint", 0)),
            schema_bytes=int(schema.get("num-byte-slice", 0)),
            boxes=int(info.get("total-boxes", 0)),
            box_bytes=int(info.get("total-box-bytes", 0)),
        )


@dataclass(frozen=True)
class JobView:
    app_id: int
    exists: bool
    creator: str = ""
    state: Mapping[str, int | bytes] = field(default_factory=dict)
    account: AccountView | None = None
    escrow: AccountView | None = None

    @property
    def address(self) -> str:
        return app_address(self.app_id)

    def addr(self, key: str) -> str:
        raw = self.state.get(key)
        return enc(raw) if isinstance(raw, bytes) and len(raw) == 32 else ZERO_ADDRESS

    def u64(self, key: str) -> int:
        raw = self.state.get(key, 0)
        return raw if isinstance(raw, int) else 0


@dataclass(frozen=True)
class TemplateView:
    app_id: int
    account: AccountView
    boxes: Mapping[bytes, bytes]
    jobs: Mapping[int, JobView]  # every app id a job box names

    @property
    def address(self) -> str:
        return app_address(self.app_id)


@dataclass
class Ledger:
    """What one contract account holds, must keep and owes."""

    where: str
    balance: int
    locked: int
    owed: dict[str, int] = field(default_factory=dict)

    @property
    def total_owed(self) -> int:
        return sum(self.owed.values())

    @property
    def surplus(self) -> int:
        return self.balance - self.locked - self.total_owed


@dataclass
class MarketReport:
    ledgers: dict[str, Ledger] = field(default_factory=dict)
    findings: list[Finding] = field(default_factory=list)


# -- boxes -------------------------------------------------------------------------------------
def decode_boxes(
    boxes: Mapping[bytes, bytes], where: str
) -> tuple[
    dict[int, dict[str, Any]], dict[str, dict[str, Any]], dict[int, dict[str, Any]], list[Finding]
]:
    """Job boxes by id, rep boxes by address, listing boxes by asset; a box of an unknown name
    or of a size its layout does not allow is a finding (box writes must have fixed sizes)."""
    jobs: dict[int, dict[str, Any]] = {}
    reps: dict[str, dict[str, Any]] = {}
    listings: dict[int, dict[str, Any]] = {}
    out: list[Finding] = []
    for name, value in boxes.items():
        prefix, key = name[:1], name[1:]
        if name in OWN_BOXES:
            continue
        if prefix == JOB_BOX.prefix and len(key) == 8:
            tail = len(value) - JOB_BOX.fixed_size
            if not 1 <= tail <= MAX_CID_LEN:
                out.append(Finding("box_size", where, f"job box {name.hex()} has {len(value)} B"))
            if tail < 0:
                continue
            jobs[int.from_bytes(key, "big")] = _decode(JOB_BOX.prefix, value)
        elif prefix == REP_BOX.prefix and len(key) == 32:
            if len(value) != REP_BOX.fixed_size:
                out.append(Finding("box_size", where, f"rep box {name.hex()} has {len(value)} B"))
                continue
            reps[enc(key)] = _decode(REP_BOX.prefix, value)
        elif prefix == PIONEER_BOX.prefix and len(key) == 16:
            if len(value) != PIONEER_BOX.fixed_size:
                out.append(
                    Finding("box_size", where, f"pioneer box {name.hex()} has {len(value)} B")
                )
        elif prefix == LISTING_BOX.prefix and len(key) == 8:
            if len(value) != LISTING_BOX.fixed_size:
                out.append(
                    Finding("box_size", where, f"listing box {name.hex()} has {len(value)} B")
                )
                continue
            listings[int.from_bytes(key, "big")] = _decode(LISTING_BOX.prefix, value)
        else:
            out.append(Finding("box_unknown", where, f"box {name.hex()} ({len(value)} B)"))
    return jobs, reps, listings, out


def _collateral(price: int, bps: int) -> int:
    return (price * bps + BPS - 1) // BPS


# -- state invariant ----------------------------------------------------------------------------
def check_market(
    t: TemplateView, proto: Protocol = PROTOCOL, jobs_to_check: set[int] | None = None
) -> MarketReport:
    """Every ledger of one market and every way its state breaks the invariant (of the Jobs
    only those in `jobs_to_check` when given: the others did not change)."""
    rep = MarketReport()
    where = f"template {t.app_id}"
    if t.account.balance == 0 and not t.boxes and not t.account.created_apps:
        return rep  # created, not funded yet (deploy is two groups): holds and owes nothing
    jobs, reps, listings, found = decode_boxes(t.boxes, where)
    rep.findings.extend(found)
    acct = t.account

    # what the Template owes
    held = 0
    for job_id, b in jobs.items():
        w = f"{where} job box {job_id}"
        status, bids = int(b["status"]), int(b["bid_count"])
        if status not in {s.value for s in Status}:
            rep.findings.append(Finding("job_status", w, f"status {status}"))
        if status == Status.OPEN and bids > 0:
            held += int(b["best_collateral"])
            need = _collateral(int(b["best_price"]), int(b["collateral_bps"]))
            coll = int(b["best_collateral"])
            # the ratio, or at least the protocol minimum balance (issue 12: payable to anyone)
            if (
                not need <= coll <= max(need, proto.min_balance)
                or int(b["best_price"]) > int(b["reserve"])
                or int(b["best_price"]) < int(b.get("min_price", 0))
            ):
                rep.findings.append(
                    Finding(
                        "job_box_consistent",
                        w,
                        f"best collateral {b['best_collateral']} for price {b['best_price']} "
                        f"(ratio {b['collateral_bps']} bps: {need}), reserve {b['reserve']}",
                    )
                )
        if status == Status.OPEN and (
            int(b["job_app"]) != 0 or (bids == 0 and int(b["best_collateral"]))
        ):
            rep.findings.append(
                Finding("job_box_consistent", w, "OPEN box names a Job / collateral")
            )
        if status != Status.OPEN and int(b["job_app"]) == 0:
            rep.findings.append(Finding("job_box_consistent", w, f"status {status} without a Job"))
    refunds = sum(int(r["refundable"]) for r in reps.values())
    live_jobs = [int(b["job_app"]) for b in jobs.values() if int(b["job_app"])]
    apps_alive = [a for a in live_jobs if t.jobs.get(a) and t.jobs[a].exists]
    box_bytes = sum(len(n) + len(v) for n, v in t.boxes.items())
    explained = (
        proto.min_balance * (1 + len(acct.assets))
        + sum(proto.box_mbr(n, len(v)) for n, v in t.boxes.items())
        + proto.created_apps_mbr(
            acct.created_apps, acct.extra_pages, acct.schema_uints, acct.schema_bytes
        )
    )
    if acct.boxes != len(t.boxes) or acct.box_bytes != box_bytes:
        rep.findings.append(
            Finding(
                "boxes_known",
                where,
                f"algod counts {acct.boxes} boxes / {acct.box_bytes} B, the view {len(t.boxes)} / {box_bytes} B",
            )
        )
    if explained != acct.min_balance:
        rep.findings.append(
            Finding(
                "mbr_explained", where, f"min balance {acct.min_balance}, explained {explained}"
            )
        )
    if acct.created_apps != len(apps_alive):
        rep.findings.append(
            Finding(
                "apps_are_jobs",
                where,
                f"{acct.created_apps} created apps, {len(apps_alive)} live Jobs named by job boxes",
            )
        )
    ledger = Ledger(
        where, acct.balance, acct.min_balance, {"collateral": held, "refundable": refunds}
    )
    rep.ledgers[where] = ledger
    if ledger.surplus < 0:
        rep.findings.append(
            Finding(
                "template_solvent",
                where,
                f"balance {acct.balance} < min balance {acct.min_balance} + collateral {held} "
                f"+ refunds {refunds} (short {-ledger.surplus})",
            )
        )

    # listed NFTs
    for asset, lst in listings.items():
        amount = acct.assets.get(asset)
        want = 1 if int(lst["active"]) else 0
        if amount != want:
            rep.findings.append(
                Finding(
                    "listing_nft_held",
                    where,
                    f"listing {asset} active={lst['active']} but holds {amount}",
                )
            )
    for asset in acct.assets:
        if asset not in listings:
            rep.findings.append(
                Finding("template_assets_listed", where, f"holds asset {asset}, no listing")
            )

    # every Job a job box names
    for b in jobs.values():
        app = int(b["job_app"])
        if not app or (jobs_to_check is not None and app not in jobs_to_check):
            continue
        j = t.jobs.get(app)
        if j is None:
            rep.findings.append(Finding("job_known", f"job {app}", "not in the view"))
            continue
        for f in check_job(j, b, t, proto, rep.ledgers):
            rep.findings.append(f)
    return rep


def check_job(
    j: JobView,
    box: Mapping[str, Any],
    t: TemplateView,
    proto: Protocol = PROTOCOL,
    ledgers: dict[str, Ledger] | None = None,
) -> list[Finding]:
    where = f"job {j.app_id}"
    out: list[Finding] = []
    box_status = int(box["status"])
    if not j.exists:
        # deleted: only close_job deletes, and it deletes the job box in the same call
        out.append(Finding("job_exists", where, f"job box {box_status} names a deleted app"))
        return out
    if j.creator != t.address:
        out.append(Finding("job_created_by_template", where, f"creator {j.creator}"))
        return out
    st = j.u64("status")
    expect = {
        "template": t.app_id,
        "price": int(box["best_price"]),
        "collateral": int(box["best_collateral"]),
        "cell": int(box["cell"]),
        "kind": int(box["kind"]),
    }
    for k, v in expect.items():
        if j.u64(k) != v:
            out.append(Finding("job_matches_box", where, f"{k} {j.u64(k)} != box {v}"))
    if j.addr("client") != box["client"] or j.addr("provider") != box["best_bidder"]:
        out.append(Finding("job_matches_box", where, "client / provider differ from the job box"))
    if st in LIVE and box_status != Status.AWARDED:
        out.append(Finding("job_matches_box", where, f"Job {st}, box {box_status}"))
    if st in FINAL_STATUSES and box_status != st:
        out.append(
            Finding("job_reported", where, f"Job {st} but box {box_status} (report missing)")
        )
    acct = j.account or AccountView(j.address)
    nft = j.u64("nft")
    holdings = dict(acct.assets)
    owed = {"collateral": j.u64("collateral") if st in LIVE else 0, "held_mbr": j.u64("held_mbr")}
    locked = acct.min_balance - proto.min_balance * len(holdings)
    ledger = Ledger(where, acct.balance, locked, owed)
    if ledgers is not None:
        ledgers[where] = ledger
    if ledger.surplus < 0:
        out.append(
            Finding(
                "job_solvent",
                where,
                f"status {st}: balance {acct.balance} < locked {locked} + owed {owed}",
            )
        )
    # NFT: held for the delivery, nothing else
    for asset in holdings:
        if asset != nft:
            out.append(Finding("job_assets", where, f"holds asset {asset}, its NFT is {nft}"))
    amount = holdings.get(nft) if nft else None
    if st == Status.DELIVERED and amount != 1:
        out.append(Finding("job_nft_held", where, f"DELIVERED but holds {amount} of {nft}"))
    if st in (Status.REJECTED, Status.LIQUIDATED, Status.LAPSED) and amount is not None:
        out.append(Finding("job_nft_released", where, f"status {st} still opted in to {nft}"))
    if holdings and j.u64("held_mbr") < proto.min_balance * len(holdings):
        out.append(
            Finding(
                "job_held_mbr", where, f"held_mbr {j.u64('held_mbr')} for {len(holdings)} holdings"
            )
        )
    # escrow
    escrow = j.addr("escrow")
    e = j.escrow
    if st in (Status.FUNDED, Status.DELIVERED):
        if escrow == ZERO_ADDRESS or e is None:
            out.append(Finding("escrow_set", where, f"status {st} without an escrow"))
        else:
            ew = f"escrow {escrow[:8]} of job {j.app_id}"
            if e.auth_addr != j.address:
                out.append(Finding("escrow_rekeyed", ew, f"auth {e.auth_addr}"))
            if e.balance < j.u64("price") + e.min_balance:
                out.append(
                    Finding(
                        "escrow_covers_price",
                        ew,
                        f"balance {e.balance} < price {j.u64('price')} + min {e.min_balance}",
                    )
                )
            if ledgers is not None:
                ledgers[ew] = Ledger(ew, e.balance, e.min_balance, {"price": j.u64("price")})
    elif escrow != ZERO_ADDRESS and e is not None and e.auth_addr == j.address:
        out.append(
            Finding("escrow_released", where, f"status {st}: escrow still rekeyed to the Job")
        )
    return out


def surplus_findings(
    before: Mapping[str, int], after: Mapping[str, int], where: str
) -> list[Finding]:
    """A contract's surplus (balance - locked - owed) never decreases across a group."""
    return [
        Finding("surplus_kept", k, f"surplus {before[k]} -> {v} after {where}")
        for k, v in after.items()
        if k in before and v < before[k]
    ]


def claims(t: TemplateView) -> dict[str, int]:
    """What the Template owes each account: its `refundable` plus the collateral it holds for
    it as the best bidder of an OPEN job."""
    jobs, reps, _listings, _ = decode_boxes(t.boxes, "")
    out = {a: int(r["refundable"]) for a, r in reps.items() if int(r["refundable"])}
    for b in jobs.values():
        if int(b["status"]) == Status.OPEN and int(b["bid_count"]) > 0:
            a = str(b["best_bidder"])
            out[a] = out.get(a, 0) + int(b["best_collateral"])
    return out


def awarded_collateral(before: TemplateView, after: TemplateView) -> dict[str, int]:
    """Collateral that left the Template's books for a Job between two views (award)."""
    b_jobs = decode_boxes(before.boxes, "")[0]
    a_jobs = decode_boxes(after.boxes, "")[0]
    out: dict[str, int] = {}
    for job_id, b in b_jobs.items():
        a = a_jobs.get(job_id)
        if int(b["status"]) == Status.OPEN and a is not None and int(a["status"]) != Status.OPEN:
            who = str(b["best_bidder"])
            out[who] = out.get(who, 0) + int(b["best_collateral"])
    return out


def claim_findings(
    before: Mapping[str, int],
    after: Mapping[str, int],
    paid: Mapping[str, int],
    moved: Mapping[str, int],
    where: str,
) -> list[Finding]:
    """Nobody's claim on the Template shrinks unless it was paid out to them (withdraw) or its
    collateral went to their Job (award): a credit cannot be taken from its owner."""
    out: list[Finding] = []
    for a, was in before.items():
        lost = was - after.get(a, 0) - paid.get(a, 0) - moved.get(a, 0)
        if lost > 0:
            out.append(
                Finding(
                    "claims_kept",
                    where,
                    f"{a}: claim {was} -> {after.get(a, 0)}, paid {paid.get(a, 0)}, "
                    f"to a Job {moved.get(a, 0)} (lost {lost})",
                )
            )
    return out


# -- flows of one group (block apply data) -----------------------------------------------------
def _addr(raw: Any) -> str | None:
    if raw is None:
        return None
    b = bytes(raw) if not isinstance(raw, str) else raw.encode("utf-8", "surrogateescape")
    if len(b) != 32 or b == bytes(32):
        return None
    return enc(b)


@dataclass(frozen=True)
class Payment:
    """One Algo movement: `sender` -> `receiver` of `amount` (a close is a payment of the
    closing amount to the close-to account). `app` is the app whose inner transaction it is
    (0: signed by a user); `caller` the sender of the group's outer transaction it came from."""

    sender: str
    receiver: str
    amount: int
    app: int
    caller: str
    kind: str  # "pay" | "close" | "fee"


def _walk(
    stib: Mapping[str, Any], app: int, caller: str, fee_sink: str
) -> Iterator[tuple[Payment, Mapping[str, Any]]]:
    t = stib.get("txn") or {}
    snd = _addr(t.get("snd")) or ZERO_ADDRESS
    fee = int(t.get("fee", 0) or 0)
    if fee:
        yield Payment(snd, fee_sink, fee, app, caller, "fee"), t
    if t.get("type") == "pay":
        amt = int(t.get("amt", 0) or 0)
        rcv = _addr(t.get("rcv")) or ZERO_ADDRESS
        if amt:
            yield Payment(snd, rcv, amt, app, caller, "pay"), t
        close = _addr(t.get("close"))
        ca = int(stib.get("ca", 0) or 0)
        if close and ca:
            yield Payment(snd, close, ca, app, caller, "close"), t
    issuer = int(t.get("apid", 0) or 0) or int(stib.get("apid", 0) or 0)
    for inner in (stib.get("dt") or {}).get("itx") or []:
        yield from _walk(inner, issuer, caller, fee_sink)


def group_payments(
    stibs: Iterable[Mapping[str, Any]], fee_sink: str
) -> list[tuple[Payment, Mapping[str, Any]]]:
    out: list[tuple[Payment, Mapping[str, Any]]] = []
    for stib in stibs:
        caller = _addr((stib.get("txn") or {}).get("snd")) or ZERO_ADDRESS
        out.extend(_walk(stib, 0, caller, fee_sink))
    return out


def split_groups(txns: list[Mapping[str, Any]]) -> list[list[Mapping[str, Any]]]:
    """A block's payset as its groups (a transaction without a group id is its own group)."""
    groups: list[list[Mapping[str, Any]]] = []
    last: bytes | None = None
    for stib in txns:
        g = (stib.get("txn") or {}).get("grp")
        gid = bytes(g) if g else None
        if gid is not None and gid == last:
            groups[-1].append(stib)
        else:
            groups.append([stib])
        last = gid
    return groups


@dataclass
class Parties:
    """Who may receive a contract's payment: per Job app id its client, provider and sponsor;
    per Template the Job apps its boxes name and the sellers of its listings."""

    templates: dict[int, set[str]] = field(default_factory=dict)  # app id -> Job app addresses
    sellers: dict[int, set[str]] = field(default_factory=dict)  # template app id -> sellers
    jobs: dict[int, tuple[str, str, str]] = field(default_factory=dict)  # client, provider, sponsor
    escrows: dict[str, int] = field(default_factory=dict)  # escrow address -> Job app id

    def contract_accounts(self) -> set[str]:
        out = {app_address(a) for a in (*self.templates, *self.jobs)}
        return out | set(self.escrows)


@dataclass
class GroupReport:
    where: str
    deltas: dict[str, int]
    classes: dict[str, str]  # address -> fee_sink | contract | party | own | gift | foreign
    findings: list[Finding]


def check_group(
    stibs: list[Mapping[str, Any]], parties: Parties, fee_sink: str, where: str
) -> GroupReport:
    """Algo deltas of every account the group touched, classified; a contract payment to a
    non-party is a finding (`party_paid`)."""
    pays = group_payments(stibs, fee_sink)
    deltas: dict[str, int] = {}
    from_contract: dict[str, int] = {}
    signers = {_addr((s.get("txn") or {}).get("snd")) for s in stibs}
    callers = {  # outer callers per Template app id
        int((s.get("txn") or {}).get("apid", 0) or 0): set[str]() for s in stibs
    }
    for s in stibs:
        t = s.get("txn") or {}
        callers.setdefault(int(t.get("apid", 0) or 0), set()).add(_addr(t.get("snd")) or "")
    findings: list[Finding] = []
    for p, _t in pays:
        deltas[p.sender] = deltas.get(p.sender, 0) - p.amount
        deltas[p.receiver] = deltas.get(p.receiver, 0) + p.amount
        if not p.app or p.kind == "fee":
            continue
        ok: bool
        if p.app in parties.jobs:
            client, provider, sponsor = parties.jobs[p.app]
            job_addr = app_address(p.app)
            if p.sender == job_addr:
                ok = p.receiver in ({client, provider} if p.kind == "pay" else {sponsor})
            elif parties.escrows.get(p.sender) == p.app:
                ok = p.receiver == (provider if p.kind == "pay" else client)
            else:
                ok = False
            who = f"Job {p.app}"
        elif p.app in parties.templates:
            ok = (
                p.receiver in parties.templates[p.app]
                or p.receiver in callers.get(p.app, set())
                or p.receiver in parties.sellers.get(p.app, set())
            ) and p.kind == "pay"
            who = f"Template {p.app}"
        else:
            continue  # another app's business
        from_contract[p.receiver] = from_contract.get(p.receiver, 0) + p.amount
        if not ok:
            findings.append(
                Finding(
                    "party_paid",
                    where,
                    f"{who} paid {p.amount} ({p.kind}) from {p.sender[:8]} to non-party {p.receiver}",
                )
            )
    contracts = parties.contract_accounts()
    classes: dict[str, str] = {}
    for a, d in deltas.items():
        if d <= 0:
            continue
        if a == fee_sink:
            classes[a] = "fee_sink"
        elif a in contracts:
            classes[a] = "contract"
        elif a in from_contract:
            classes[a] = "party"
        elif a in signers:
            classes[a] = "own"
        else:
            classes[a] = "gift"  # paid by another signer's own transaction
    return GroupReport(where, deltas, classes, findings)


def b64_state(kvs: Iterable[Mapping[str, Any]]) -> dict[str, int | bytes]:
    """algod's `global-state` list -> {key: int | bytes}."""
    out: dict[str, int | bytes] = {}
    for kv in kvs:
        key = base64.b64decode(kv["key"]).decode("utf-8", "replace")
        v = kv["value"]
        out[key] = int(v["uint"]) if int(v["type"]) == 2 else base64.b64decode(v.get("bytes", ""))
    return out
