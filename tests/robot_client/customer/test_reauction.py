"""Re-auction of a failed job (issue 17 item 1): the retry rules, and between real daemons a
robot killed mid-task -> its job liquidated -> the same task requested again with the failed
robot refused on chain -> another robot delivers; the money adds up to the µAlgo."""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import Any

import pytest
from algosdk.account import generate_account
from hypothesis import given
from hypothesis import strategies as st

from mob.contracts.constants import (
    EXCLUDED_SLOTS,
    MAX_PRICE,
    PIONEER_BOX,
    REP_BOX,
    box_mbr,
    pioneer_box_name,
    rep_box_name,
)
from mob.engine.make_or_buy import DeclineReason
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.customer import Buyer, OrderRequest, Policy, RetryPolicy, read_order
from mob.robot_client.customer.reauction import (
    RETRY_OUTCOMES,
    next_excluded,
    next_reserve,
    why_not_retry,
)
from mob.robot_client.ipfs.client import IpfsClient
from mob.robot_client.ipfs.node import NodeStatus
from mob.robot_client.robot.record import Decision
from tests.robot_client.robot.daemon_helpers import (
    Robot,
    cell_near,
    cell_xy,
    make_robot,
    new_market,
    wait_until,
)

ADDRS = [generate_account()[1] for _ in range(8)]  # type: ignore[no-untyped-call]
OUTCOMES = st.sampled_from(["settled", "liquidated", "rejected", "no_bids", "lapsed", "closed"])


@given(OUTCOMES, st.integers(0, 10), st.integers(0, 10), st.floats(0, 1e6), st.booleans())
def test_retry_only_a_failed_robot_within_the_policy(
    outcome: str, attempt: int, retries: int, elapsed: float, no_bids: bool
) -> None:
    policy = RetryPolicy(retries=retries, deadline_s=100.0, no_bids=no_bids)
    why = why_not_retry(policy, outcome, attempt, 1_000.0, 1_000.0 + elapsed)
    failed = outcome in RETRY_OUTCOMES or (no_bids and outcome == "no_bids")
    retry = failed and attempt < retries and elapsed <= 100.0
    assert (why is None) == retry
    assert failed or why == f"the job ended {outcome}"
    # an empty auction is requested again only when the policy asks for it
    assert outcome != "no_bids" or no_bids or why == "the job ended no_bids"


def test_an_empty_auction_is_requested_again_with_retry_no_bids(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    """Nobody bids (no robot runs): with `no_bids` the order requests the same task again,
    each attempt expires, and the result carries the chain of attempts."""
    assert ipfs_node.api
    tc, client = new_market(localnet)
    algod = localnet.algod()
    cell = cell_near(14.0, -14.0)
    req = OrderRequest(cell=cell, reserve_microalgo=300_000_000, bid_window_s=3)
    with IpfsClient(ipfs_node.api) as ipfs:
        buyer = Buyer(algod, tc.app_id, client, ipfs=ipfs)
        res = buyer.run(
            req,
            policy=Policy.VERIFY,
            state_dir=tmp_path / "order",
            retry=RetryPolicy(retries=2, no_bids=True),
        )
    assert res.outcome == "no_bids" and res.attempt == 2
    assert [a.outcome for a in res.attempts] == ["no_bids", "no_bids"]
    ids = [a.job_id for a in res.attempts] + [res.job_id]
    assert ids == list(range(ids[0], ids[0] + 3))  # one request per attempt, nothing more
    assert not any(tc.job_exists(j) for j in ids)  # each expired: its box and MBR back
    assert "reauctioned" in res.timeline_s


@given(st.integers(1, MAX_PRICE), st.integers(0, MAX_PRICE))
def test_reserve_same_or_raised_by_the_collateral(reserve: int, received: int) -> None:
    assert next_reserve(RetryPolicy(reserve="same"), reserve, received) == reserve
    raised = next_reserve(RetryPolicy(reserve="raise"), reserve, received)
    assert raised == min(MAX_PRICE, reserve + received) and reserve <= raised <= MAX_PRICE


@given(st.lists(st.sampled_from(ADDRS), max_size=12), st.sampled_from([None, *ADDRS]))
def test_excluded_keeps_the_latest_failures(history: list[str], failed: str | None) -> None:
    out: list[str] = []
    for a in history:
        out = next_excluded(out, a)
    nxt = next_excluded(out, failed)
    assert len(nxt) <= EXCLUDED_SLOTS and len(set(nxt)) == len(nxt)
    if failed:
        assert nxt[-1] == failed  # the robot that just failed is always refused
    assert set(nxt) <= set(history) | {failed} - {None}


def test_retry_policy_bounds() -> None:
    with pytest.raises(ValueError, match="retries"):
        RetryPolicy(retries=11)
    with pytest.raises(ValueError, match="reserve"):
        RetryPolicy(reserve="double")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="deadline_s"):
        RetryPolicy(deadline_s=0)


def _crash_and_good(
    ln: LocalnetHandle, root: Path, app_id: int, api: str, cell_at: tuple[float, float]
) -> tuple[Robot, Robot]:
    """Two j100_0003 daemons, ready: `crash` on the cell (the cheapest: it wins the first
    auction) dies once its job is funded; `good` sits 40 m away."""
    x, y = cell_at
    crash = make_robot(
        ln, root, "crash", "j100_0003", app_id, api, (x - 1, y), fault="crash-after-funded"
    )
    good = make_robot(ln, root, "good", "j100_0003", app_id, api, (x - 40, y))
    for r in (crash, good):
        r.start()
    for r in (crash, good):
        r.wait_ready()
    return crash, good


@pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")
def test_killed_robot_is_reauctioned_and_another_delivers(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    assert ipfs_node.api
    tc, client = new_market(localnet)
    algod = localnet.algod()
    cell = cell_near(15.0, -15.0)
    x, y = cell_xy(cell)
    api = str(ipfs_node.api)
    # the crasher sits on the cell (cheapest: it wins the first auction) and dies once funded
    crash, good = _crash_and_good(localnet, tmp_path, tc.app_id, api, (x, y))
    before = int(algod.account_info(client.address)["amount"])  # type: ignore[call-overload]
    sdir = tmp_path / "order"
    out: dict[str, Any] = {}
    try:
        with IpfsClient(ipfs_node.api) as ipfs:
            buyer = Buyer(algod, tc.app_id, client, ipfs=ipfs)
            req = OrderRequest(
                cell=cell,
                reserve_microalgo=300_000_000,
                bid_window_s=10,
                exec_window_s=12,
                review_window_s=5,
            )

            def order() -> None:
                out["res"] = buyer.run(
                    req, policy=Policy.VERIFY, state_dir=sdir, retry=RetryPolicy(retries=2)
                )

            t = threading.Thread(target=order)
            t.start()
            assert crash.proc is not None and crash.proc.wait(timeout=60) == 137  # mid-task
            # once its job is liquidated and re-auctioned, the failed robot is back (healed):
            # still the cheapest, but refused - it declines, and the chain would refuse it
            wait_until(lambda: tc.job_counter() >= 2, 60, "the re-auction")
            crash.cfg = crash.cfg.model_copy(update={"fault": "none"})
            crash.start()
            t.join(timeout=120)
            assert not t.is_alive(), "the order did not finish"
            wait_until(lambda: 2 in crash.status().jobs, 30, "the healed robot to see job 2")
            back = crash.status().jobs[2]
    finally:
        crash.stop()
        good.stop()
    res = out["res"]
    assert (back.decision, back.declined) == (Decision.DECLINED, DeclineReason.EXCLUDED)
    assert back.last_bid_microalgo is None
    # attempt 1: the crasher won and was liquidated; attempt 2 refused it and settled
    assert res.attempt == 1 and len(res.attempts) == 1, res
    first = res.attempts[0]
    assert (first.outcome, first.winner, first.excluded) == ("liquidated", crash.address, [])
    assert first.collateral_received_microalgo > 0
    assert res.outcome == "settled" and res.winner == good.address and res.asset_id
    assert res.excluded == [crash.address] and res.job_id == first.job_id + 1
    assert "reauctioned" in res.timeline_s
    assert tc.reputation(crash.address).failed == 1  # type: ignore[union-attr]
    assert tc.reputation(good.address).completed == 1  # type: ignore[union-attr]
    listed = read_order(sdir)
    assert listed is not None and listed.done and listed.job_id == res.job_id

    # the chain shows the chain of attempts (the audit reads the excluded argument back)
    from mob.robot_client.audit.flows import balance_report
    from mob.robot_client.audit.indexer import AuditIndex
    from mob.robot_client.audit.reports import attempts, cell_report

    idx = AuditIndex(tmp_path / "audit.sqlite")
    idx.sync(algod)
    chain = attempts(idx, tc.app_id, res.job_id)
    assert [(a["job_id"], a["status"], a["winner"], a["excluded"]) for a in chain] == [
        (first.job_id, "liquidated", crash.address, []),
        (res.job_id, "settled", good.address, [crash.address]),
    ]
    import h3

    assert cell_report(idx, tc.app_id, h3.str_to_int(cell))["reauctions"] == [chain]

    # the money: the client paid the second price, got the first collateral, paid its fees
    # and its escrows' fees, and keeps locked only its reputation box and the cell's pioneer
    # box (everything else was closed and withdrawn)
    after = int(algod.account_info(client.address)["amount"])  # type: ignore[call-overload]
    flows = balance_report(idx)
    assert flows.balanced
    fees = sum(flows.parties[a].fees for a in (client.address, first.escrow, res.escrow) if a)
    locked = box_mbr(rep_box_name(client.address), REP_BOX.fixed_size) + box_mbr(
        pioneer_box_name(h3.str_to_int(cell), 0), PIONEER_BOX.fixed_size
    )
    assert after - before == (
        -res.price_microalgo + first.collateral_received_microalgo - fees - locked
    )
    assert flows.parties[client.address].net == after  # its whole history is in the index


@pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")
def test_reauction_survives_kill9_at_the_switch(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    """`mob order run --retries 1` killed right after it switched attempts, then right after
    the second request was journalled (unsent): resumed, it posts exactly one more job."""
    import json
    import signal

    from mob.core.keys import write_key
    from mob.robot_client.chain.journal import TxnJournal
    from tests.robot_client.customer.test_order_resume import OrderCli

    assert ipfs_node.api
    api = str(ipfs_node.api)
    tc, _ = new_market(localnet)
    sk, _ = localnet.new_account(2_000_000_000)
    key = write_key(tmp_path / "client.key", sk)
    cell = cell_near(-15.0, 15.0)
    x, y = cell_xy(cell)
    crash, good = _crash_and_good(localnet, tmp_path, tc.app_id, api, (x, y))
    cli = OrderCli(localnet, api, tmp_path / "home", key, tc.app_id)
    sdir = tmp_path / "home" / "orders" / "r1"
    # a request journalled by a killed process is sent by the next one: a window long enough
    # for that restart and a bid on a loaded machine
    windows = {"bid-window": 15, "exec-window": 12, "review-window": 5, "retries": 1}
    try:
        code, _ = cli.finish(cli.run("r1", cell, crash_at="reauction:switched", **windows))
        assert code == -signal.SIGKILL, cli.logs[-1]
        st = read_order(sdir)
        assert st is not None and st.result is not None and st.result.attempt == 1
        assert st.result.attempts[0].outcome == "liquidated" and tc.job_counter() == 1
        assert st.result.excluded == [crash.address]
        code, _ = cli.finish(cli.resume("r1", crash_at="request:recorded"))
        assert code == -signal.SIGKILL, cli.logs[-1]
        assert tc.job_counter() == 1  # the second request is journalled, not sent
        code, out = cli.finish(cli.resume("r1"))
        assert code == 0, cli.logs[-1]
    finally:
        crash.stop()
        good.stop()
    res = json.loads(out)
    assert res["outcome"] == "settled" and res["winner"] == good.address, res
    assert res["attempt"] == 1 and res["resumes"] == 2 and tc.job_counter() == 2
    assert tc.reputation(good.address).completed == 1  # type: ignore[union-attr]
    j = TxnJournal(sdir / "journal.sqlite")
    try:
        reqs = {i.key: i.state for i in j.intents(purpose="request")}
        assert reqs == {"request:0": "confirmed", "request@1:0": "confirmed"}
        assert j.intents("pending") == []
    finally:
        j.close()
