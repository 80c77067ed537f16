"""Answers of `mob audit`: job timelines, cell lineage, robot records, re-verification.

Everything here is derived from the audit index, i.e. from blocks alone: ARC-28 events logged by
the Template and Job apps, plus the payments, asset transfers and rekeys in the same blocks. The
Template app id scopes the market (several markets can share one chain).
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from typing import Any

from algosdk import logic

from mob.robot_client.audit.indexer import AuditIndex
from mob.robot_client.errors import AuditError

TEMPLATE_EVENTS = (
    "JobRequested",
    "JobCancelled",
    "JobExpired",
    "BidPlaced",
    "JobAwarded",
    "JobReported",
    "PioneerRecorded",
    "JobClosed",
    "RefundCredited",
    "Withdrawn",
    "Listed",
    "Delisted",
    "Sold",
)
JOB_EVENTS = ("Funded", "Delivered", "Settled", "Rejected", "Liquidated")


def _events(index: AuditIndex, where: str, args: list[Any]) -> list[dict[str, Any]]:
    rows = index.rows(
        f"SELECT txid, path, round, ts, app_id, name, args FROM events WHERE {where} "
        "ORDER BY round, txid, path, idx",
        args,
    )
    for r in rows:
        r["args"] = json.loads(r["args"])
    return rows


def job_apps(index: AuditIndex, template: int) -> dict[int, int]:
    """job id -> Job app id, from the Template's JobAwarded events."""
    return {
        int(e["args"]["job_id"]): int(e["args"]["job_app"])
        for e in _events(index, "app_id = ? AND name = 'JobAwarded'", [template])
    }


@dataclass
class JobTimeline:
    template: int
    job_id: int
    job_app: int | None = None
    status: str = "unknown"
    steps: list[dict[str, Any]] = field(default_factory=list)
    bids: list[dict[str, Any]] = field(default_factory=list)
    payments: list[dict[str, Any]] = field(default_factory=list)
    # every request of the same task by the same client, this one included (a re-auction)
    attempts: list[dict[str, Any]] = field(default_factory=list)
    # a sub-job: the only robot it admitted, and the job it was a part of
    invited: str | None = None
    parent: int | None = None
    # the parts its winner bought as sub-jobs (Algorithm 1 hybrid mode)
    sub_jobs: list[dict[str, Any]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return self.__dict__


def job_timeline(index: AuditIndex, template: int, job_id: int) -> JobTimeline:
    tl = JobTimeline(template, job_id)
    t_events = [
        e for e in _events(index, "app_id = ?", [template]) if e["args"].get("job_id") == job_id
    ]
    if not any(e["name"] == "JobRequested" for e in t_events):
        raise AuditError(
            f"job {job_id}: no JobRequested event from Template app {template} in the index"
        )
    job_app = job_apps(index, template).get(job_id)
    tl.job_app = job_app
    j_events = _events(index, "app_id = ?", [job_app]) if job_app else []
    for e in sorted(t_events + j_events, key=lambda e: (e["round"], e["txid"], e["path"])):
        step = {
            "round": e["round"],
            "ts": e["ts"],
            "event": e["name"],
            "txid": e["txid"],
            **e["args"],
        }
        if e["name"] == "BidPlaced":
            tl.bids.append({k: step[k] for k in ("round", "bidder", "price", "collateral", "txid")})
        if e["name"] == "Funded" and job_app:
            step["rekey_proof"] = _rekey_proof(index, e["args"]["escrow"], job_app, e["round"])
        tl.steps.append(step)
    names = [s["event"] for s in tl.steps]
    for final, status in _STATUS_BY_EVENT:
        if final in names:
            tl.status = status
            break
    if job_app:
        tl.payments = _money_moves(index, job_app)
    tl.attempts = attempts(index, template, job_id)
    links = sub_job_links(index, template)
    tl.sub_jobs = [s for s in links if s["parent"] == job_id]
    mine = next((s for s in links if s["job_id"] == job_id), None)
    if mine is not None:  # every request with an invitation is a link
        tl.invited, tl.parent = mine["invited"], mine["parent"]
    return tl


def sub_job_links(index: AuditIndex, template: int) -> list[dict[str, Any]]:
    """Every sub-job on the Template, from chain data alone: a request that admits one bidder
    (`invited`), posted by the winner of another job on the same cell while that job was
    awarded and not yet over - the part a hybrid bid bought (`robot.sub_jobs`)."""
    t_events = _events(index, "app_id = ?", [template])
    reqs = {int(e["args"]["job_id"]): e for e in t_events if e["name"] == "JobRequested"}
    awards = {int(e["args"]["job_id"]): e for e in t_events if e["name"] == "JobAwarded"}
    finals = ("Settled", "Rejected", "Liquidated", "Lapsed")

    def ended(job: int) -> int:
        """The round job `job`'s Job app settled or failed (far future while it runs)."""
        app = int(awards[job]["args"]["job_app"])
        rounds = [e["round"] for e in _events(index, "app_id = ?", [app]) if e["name"] in finals]
        return min(rounds, default=2**63)

    out = []
    for j, e in sorted(reqs.items()):
        invited = _invited(index, e)
        if invited is None:
            continue
        a = e["args"]
        parents = [
            p
            for p, aw in awards.items()
            if p != j
            and aw["args"].get("provider") == a["client"]
            and reqs.get(p, {}).get("args", {}).get("cell") == a["cell"]
            and aw["round"] <= e["round"] <= ended(p)
        ]
        award = awards.get(j)
        app = int(award["args"]["job_app"]) if award else None
        out.append(
            {
                "job_id": j,
                "parent": max(parents) if parents else None,
                "client": a["client"],
                "invited": invited,
                "kind": a["kind"],
                "round": e["round"],
                "reserve": int(a["reserve"]),
                "winner": award["args"].get("provider") if award else None,
                "price": int(award["args"]["price"]) if award else None,
                "job_app": app,
                "status": _status(index, t_events, j, app),
            }
        )
    return out


def _status(
    index: AuditIndex, t_events: list[dict[str, Any]], job_id: int, job_app: int | None
) -> str:
    """How a job ended (or how far it got), from the Template's events and its Job's."""
    names = {e["name"] for e in t_events if e["args"].get("job_id") == job_id}
    if job_app:
        names |= {e["name"] for e in _events(index, "app_id = ?", [job_app])}
    for event, status in _STATUS_BY_EVENT:
        if event in names:
            return status
    return "unknown"


_STATUS_BY_EVENT = (
    ("Settled", "settled"),
    ("Rejected", "rejected"),
    ("Liquidated", "liquidated"),
    ("JobCancelled", "cancelled"),
    ("JobExpired", "expired"),
    ("Delivered", "delivered"),
    ("Funded", "funded"),
    ("JobAwarded", "awarded"),
    ("BidPlaced", "bidding"),
    ("JobRequested", "requested"),
)


def _request_arg(index: AuditIndex, event: dict[str, Any], name: str) -> bytes:
    """One argument of the indexed `request_job` call behind a `JobRequested` event, by its
    ABI name (application argument 0 is the selector; transaction arguments take none)."""
    from mob.contracts.clients.client_base import program

    method = program("MobTemplate").method("request_job")
    names = [str(a.name) for a in method.args if not str(a.type).startswith(("pay", "txn"))]
    rows = index.rows(
        "SELECT app_args FROM txns WHERE txid = ? AND path = ?", [event["txid"], event["path"]]
    )
    if not rows or not rows[0]["app_args"] or name not in names:
        return b""
    args = json.loads(rows[0]["app_args"])
    k = 1 + names.index(name)
    return base64.b64decode(args[k]) if k < len(args) else b""


def _excluded(index: AuditIndex, event: dict[str, Any]) -> list[str]:
    """The bidders a request refused: its `request_job` call's `excluded` argument."""
    from mob.contracts.clients.template_client import excluded_addresses

    raw = _request_arg(index, event, "excluded")
    return list(excluded_addresses(raw)) if len(raw) % 32 == 0 else []


def _invited(index: AuditIndex, event: dict[str, Any]) -> str | None:
    """The only bidder a request takes (a sub-job), or None for an open auction."""
    from algosdk.encoding import encode_address

    raw = _request_arg(index, event, "invited")
    return str(encode_address(raw)) if len(raw) == 32 and raw != bytes(32) else None


def attempts(index: AuditIndex, template: int, job_id: int) -> list[dict[str, Any]]:
    """The chain of attempts job `job_id` belongs to: every request by its client of the same
    task (kind, cell and spec hash), oldest first - a re-auction requests the same spec again
    - each with its winner, how it ended and whom its auction refused."""
    t_events = _events(index, "app_id = ?", [template])
    reqs = [e for e in t_events if e["name"] == "JobRequested"]
    mine = next((e for e in reqs if int(e["args"]["job_id"]) == job_id), None)
    if mine is None:
        return []
    task = ("client", "kind", "cell", "spec_hash")
    same = [e for e in reqs if all(e["args"].get(k) == mine["args"].get(k) for k in task)]
    awards = {int(e["args"]["job_id"]): e["args"] for e in t_events if e["name"] == "JobAwarded"}
    out = []
    for n, e in enumerate(same):
        j = int(e["args"]["job_id"])
        award = awards.get(j, {})
        app = int(award["job_app"]) if award else None
        out.append(
            {
                "attempt": n + 1,
                "job_id": j,
                "client": e["args"]["client"],
                "round": e["round"],
                "reserve": int(e["args"]["reserve"]),
                "excluded": _excluded(index, e),
                "winner": award.get("provider"),
                "price": int(award["price"]) if award else None,
                "job_app": app,
                "status": _status(index, t_events, j, app),
            }
        )
    return out


def _rekey_proof(index: AuditIndex, escrow: str, job_app: int, rnd: int) -> dict[str, Any] | None:
    app_addr = logic.get_application_address(job_app)
    rows = index.rows(
        "SELECT txid, round, sender, rekey_to FROM txns WHERE sender = ? AND rekey_to = ? AND round <= ? "
        "ORDER BY round DESC LIMIT 1",
        [escrow, app_addr, rnd],
    )
    return rows[0] if rows else None


def _money_moves(index: AuditIndex, job_app: int) -> list[dict[str, Any]]:
    """Payments and asset transfers made by the Job app's transactions (inner included)."""
    txids = [
        r["txid"] for r in index.rows("SELECT DISTINCT txid FROM txns WHERE app_id = ?", [job_app])
    ]
    out = []
    for tx in txids:
        for r in index.rows(
            "SELECT txid, path, round, type, sender, receiver, amount, close_to, close_amount, "
            "asset_id, asset_amount, asset_receiver, asset_close_to FROM txns WHERE txid = ? "
            "AND type IN ('pay', 'axfer') ORDER BY path",
            [tx],
        ):
            if r["type"] == "pay" and not (r["amount"] or r["close_amount"]):
                continue
            out.append(
                {k: v for k, v in r.items() if v not in (None, 0, "")} | {"round": r["round"]}
            )
    return out


def cell_report(index: AuditIndex, template: int, cell: int) -> dict[str, Any]:
    pioneers = [
        e["args"] | {"round": e["round"], "txid": e["txid"]}
        for e in _events(index, "app_id = ? AND name = 'PioneerRecorded'", [template])
        if int(e["args"]["cell"]) == cell
    ]
    jobs = [
        int(e["args"]["job_id"])
        for e in _events(index, "app_id = ? AND name = 'JobRequested'", [template])
        if int(e["args"]["cell"]) == cell
    ]
    apps = job_apps(index, template)
    assets: set[int] = {int(p["asset"]) for p in pioneers}
    deliveries: dict[int, list[dict[str, Any]]] = {}
    for j in jobs:
        if j in apps:
            for e in _events(index, "app_id = ? AND name = 'Delivered'", [apps[j]]):
                a = int(e["args"]["asset"])
                assets.add(a)
                who = index.rows(
                    "SELECT sender FROM txns WHERE txid = ? AND path = ''", [e["txid"]]
                )
                deliveries.setdefault(a, []).append(
                    {
                        "job_id": j,
                        "round": e["round"],
                        "provider": who[0]["sender"] if who else None,
                    }
                )
    lineage = []
    for a in sorted(assets):
        created = index.rows(
            "SELECT round, sender, asset_params FROM txns WHERE created_asset = ?", [a]
        )
        sales = [
            e["args"] | {"round": e["round"]}
            for e in _events(index, "app_id = ? AND name = 'Sold'", [template])
            if int(e["args"]["asset"]) == a
        ]
        minter = created[0]["sender"] if created else None
        for dv in deliveries.get(a, []):
            # bought: the provider delivered the registered map it had bought on the resale
            # market (a pioneer may buy back its own); made: it minted the map itself;
            # transferred: it got someone else's map off the market (no pioneer commission;
            # refused on chain since the Template keeps a buyer record, `map_bought_by_provider`)
            bought = any(s["buyer"] == dv["provider"] and s["round"] <= dv["round"] for s in sales)
            made = dv["provider"] == minter
            dv["origin"] = "bought" if bought else ("made" if made else "transferred")
        transfers = index.rows(
            "SELECT round, sender, asset_sender, asset_receiver, asset_amount, asset_close_to FROM txns "
            "WHERE type = 'axfer' AND asset_id = ? AND (asset_amount > 0 OR asset_close_to IS NOT NULL) "
            "ORDER BY round, intra, path",
            [a],
        )
        lineage.append(
            {
                "asset": a,
                "minted": created[0] if created else None,
                "transfers": transfers,
                "sales": sales,
                "deliveries": deliveries.get(a, []),
                "commissions_microalgo": sum(int(s.get("commission", 0)) for s in sales),
            }
        )
    chains: list[list[dict[str, Any]]] = []
    seen: set[int] = set()
    for j in jobs:
        if j not in seen:
            chain = attempts(index, template, j)
            seen |= {int(a["job_id"]) for a in chain}
            if len(chain) > 1:
                chains.append(chain)
    return {
        "cell": cell,
        "pioneer": pioneers[0] if pioneers else None,
        "jobs": jobs,
        "nfts": lineage,
        "reauctions": chains,  # requests of one task by one client, when there were several
    }


def robot_report(index: AuditIndex, template: int, address: str) -> dict[str, Any]:
    bids = [
        e
        for e in _events(index, "app_id = ? AND name = 'BidPlaced'", [template])
        if e["args"]["bidder"] == address
    ]
    awards = [
        e
        for e in _events(index, "app_id = ? AND name = 'JobAwarded'", [template])
        if e["args"]["provider"] == address
    ]
    won = {int(e["args"]["job_id"]) for e in awards}
    bid_jobs = {int(e["args"]["job_id"]) for e in bids}
    outcomes: dict[str, int] = {}
    earned = collateral_back = 0
    for e in awards:
        job_app = int(e["args"]["job_app"])
        app_addr = logic.get_application_address(job_app)
        escrows = set()
        for je in _events(index, "app_id = ?", [job_app]):
            if je["name"] in ("Settled", "Rejected", "Liquidated"):
                outcomes[je["name"].lower()] = outcomes.get(je["name"].lower(), 0) + 1
            if je["name"] == "Funded":
                escrows.add(je["args"]["escrow"])
        for m in _money_moves(index, job_app):
            if m["type"] != "pay" or m.get("receiver") != address:
                continue
            if m["sender"] in escrows:
                earned += int(m.get("amount", 0))
            elif m["sender"] == app_addr:
                collateral_back += int(m.get("amount", 0))
    return {
        "address": address,
        "bids": len(bids),
        "jobs_bid_on": sorted(bid_jobs),
        "jobs_won": sorted(won),
        "jobs_lost": sorted(bid_jobs - won),
        "outcomes": outcomes,
        "earned_microalgo": earned,
        "collateral_returned_microalgo": collateral_back,
    }


def requested_cells(index: AuditIndex, template: int) -> dict[int, int]:
    """job id -> the H3 cell (integer) it was requested for, from JobRequested events."""
    return {
        int(e["args"]["job_id"]): int(e["args"]["cell"])
        for e in _events(index, "app_id = ? AND name = 'JobRequested'", [template])
    }


def delivered_assets(index: AuditIndex, template: int) -> list[dict[str, Any]]:
    """Every (job, asset, cid) delivered to a Job app of this market."""
    out = []
    for job_id, app in sorted(job_apps(index, template).items()):
        for e in _events(index, "app_id = ? AND name = 'Delivered'", [app]):
            out.append(
                {
                    "job_id": job_id,
                    "job_app": app,
                    "asset": int(e["args"]["asset"]),
                    "cid": e["args"]["cid"],
                    "round": e["round"],
                }
            )
    return out
