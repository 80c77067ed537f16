"""Crash safety of the client: `mob order run` killed with SIGKILL at several points of one
lifecycle and continued each time with `mob order resume`; and concurrent clients racing for
the next job id on the Template.

The kills are real SIGKILLs of `mob order` subprocesses: some from this test when the chain
shows the order has reached a state (auction open with a bid, Job app funded), the others by
the process itself at a named point of the journal protocol (`MOB_ORDER_CRASH_AT`, e.g. right
after the request group was recorded but before it was sent), which no outside timing can hit
reliably. A real robot daemon process bids, drives, mints and delivers."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import h3
import pytest

from mob.contracts.clients.client_base import Signer, execute
from mob.contracts.clients.job_client import JobClient
from mob.contracts.clients.template_client import (
    JobRequest,
    TemplateClient,
    TemplateParams,
    job_id_taken,
)
from mob.contracts.constants import Status, TaskKind
from mob.contracts.errors import TransactionRejected
from mob.core.keys import write_key
from mob.core.net import free_port
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.chain.follower import EventFollower
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.chain.market import chain_now
from mob.robot_client.customer import CRASH_ENV, OrderRequest, read_order
from mob.robot_client.ipfs.node import NodeStatus
from tests.robot_client.robot.daemon_helpers import (
    cell_near,
    cell_xy,
    created_assets,
    make_robot,
    new_market,
    wait_until,
)

pytestmark = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")

ROOT = Path(__file__).resolve().parents[3]


class OrderCli:
    """`mob order run|resume` as subprocesses of one client against one market."""

    def __init__(
        self, ln: LocalnetHandle, ipfs_api: str, home: Path, key: Path, app_id: int
    ) -> None:
        self.env = {
            **os.environ,
            "ALGOD_SERVER": ln.algod_server,
            "ALGOD_TOKEN": ln.token,
            "IPFS_API": ipfs_api,
            "MOB_HOME": str(home),
        }
        self.env.pop(CRASH_ENV, None)
        self.key = key
        self.app_id = app_id
        self.logs: list[str] = []

    def start(self, args: list[str], crash_at: str | None = None) -> subprocess.Popen[str]:
        env = dict(self.env)
        if crash_at:
            env[CRASH_ENV] = crash_at
        cmd = [
            sys.executable,
            "-m",
            "mob.scripts.cli",
            "-v",
            "order",
            *args,
            "--key",
            str(self.key),
        ]
        return subprocess.Popen(
            [*cmd, "--json"],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
        )

    def run(self, name: str, cell: str, crash_at: str | None = None, **windows: int) -> Any:
        w = {"bid-window": 8, "exec-window": 120, "review-window": 30, **windows}
        args = ["run", "--cell", cell, "--reserve", "300", "--app-id", str(self.app_id)]
        for flag, v in w.items():
            args += [f"--{flag}", str(v)]
        return self.start([*args, "--auto", "--name", name], crash_at)

    def resume(self, name: str, crash_at: str | None = None) -> subprocess.Popen[str]:
        return self.start(["resume", name], crash_at)

    def finish(self, proc: subprocess.Popen[str], timeout: float = 90) -> tuple[int, str]:
        out, err = proc.communicate(timeout=timeout)
        self.logs.append(err)
        return proc.returncode, out

    def kill9(self, proc: subprocess.Popen[str]) -> None:
        assert proc.poll() is None, "the order process ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        assert self.finish(proc)[0] == -signal.SIGKILL


def _events(ln: LocalnetHandle, app_id: int, since: int) -> list[dict[str, Any]]:
    """Every market event of the Template and its Job apps from round `since`, from blocks."""
    return EventFollower(ln.algod(), app_id, since).poll(max_blocks=100_000)


def _round(ln: LocalnetHandle) -> int:
    return int(ln.algod().status()["last-round"])  # type: ignore[call-overload, index]


def _client(ln: LocalnetHandle, tmp: Path, name: str) -> tuple[Signer, Path]:
    sk, addr = ln.new_account(2_000_000_000)
    return Signer(addr, sk), write_key(tmp / f"{name}.key", sk)


def test_order_killed_at_every_stage_resumes_to_one_job_one_funding_one_payment(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    assert ipfs_node.api
    api = str(ipfs_node.api)
    since = _round(localnet)
    tc, _ = new_market(localnet)
    client, key = _client(localnet, tmp_path, "client")
    cell = cell_near(16.0, -12.0)
    cx, cy = cell_xy(cell)
    # close to the cell and slow enough to be killed while it drives; it never awards
    # itself (the client must), and it only claims after the 30 s review window
    robot = make_robot(
        localnet,
        tmp_path,
        "robot",
        "j100_0003",
        tc.app_id,
        api,
        (cx - 6.0, cy),
        time_scale=8.0,
        award_grace_s=120.0,
    )
    robot.start()
    cli = OrderCli(localnet, api, tmp_path / "home", key, tc.app_id)
    sdir = tmp_path / "home" / "orders" / "o1"
    t0 = time.monotonic()
    try:
        robot.wait_ready()
        # 1. killed right after the request group was journalled, before it was sent
        code, _ = cli.finish(cli.run("o1", cell, crash_at="request:recorded"))
        assert code == -signal.SIGKILL
        assert tc.job_counter() == 0  # nothing reached the chain
        st = read_order(sdir)
        assert st is not None and st.pending_intents == 1 and st.job_id == 0
        # 2. resumed: the recorded bytes are sent; killed by us once the robot has bid
        proc = cli.resume("o1")
        wait_until(lambda: tc.job_counter() == 1 and tc.job(1).bid_count >= 1, 30, "a bid")
        cli.kill9(proc)
        assert tc.job(1).status == Status.OPEN
        # 3. resumed: awards after the deadline, kills itself right after the award commits
        code, _ = cli.finish(cli.resume("o1", crash_at="award:confirmed"))
        assert code == -signal.SIGKILL, cli.logs[-1]
        job = tc.job(1)
        assert job.status != Status.OPEN and job.job_app
        jc = JobClient(localnet.algod(), job.job_app)
        assert jc.state().status == Status.AWARDED
        # 4. resumed: the escrow key is stored and the fund + rekey group recorded, not sent
        code, _ = cli.finish(cli.resume("o1", crash_at="fund:recorded"))
        assert code == -signal.SIGKILL, cli.logs[-1]
        assert jc.state().status == Status.AWARDED
        j = TxnJournal(sdir / "journal.sqlite")
        escrow = j.fact("escrow:1")["address"]
        assert [i.state for i in j.intents(purpose="fund")] == ["pending"]
        j.close()
        # 5. resumed: funds with those bytes; killed by us while it waits for the delivery
        proc = cli.resume("o1")
        wait_until(lambda: jc.state().status != Status.AWARDED, 30, "the funding")
        assert jc.state().escrow == escrow

        def fund_confirmed() -> bool:
            jr = TxnJournal(sdir / "journal.sqlite")
            try:
                return [i.state for i in jr.intents(purpose="fund")] == ["confirmed"]
            finally:
                jr.close()

        # it journals the funding as confirmed, then waits for the delivery: kill it there
        wait_until(fund_confirmed, 30, "the funding to be journalled")
        cli.kill9(proc)
        assert jc.state().status in (Status.FUNDED, Status.DELIVERED)
        # 6. resumed: verifies, journals the decision and the confirm group, dies unsent
        code, _ = cli.finish(cli.resume("o1", crash_at="confirm:recorded"), timeout=60)
        assert code == -signal.SIGKILL, cli.logs[-1]
        assert jc.state().status == Status.DELIVERED
        j = TxnJournal(sdir / "journal.sqlite")
        assert j.fact("decision:1") == {"accept": True, "reason": ""}
        j.close()
        # 7. resumed to the end: the recorded confirm pays, then close + withdraw
        code, out = cli.finish(cli.resume("o1"))
        assert code == 0, cli.logs[-1]
        res = json.loads(out)
        wait_until(lambda: robot.status().jobs[1].outcome, 20, "the robot to see the end")
    finally:
        robot.stop()
    elapsed = time.monotonic() - t0
    assert res["outcome"] == "settled" and res["verify_ok"] is True, res
    assert res["job_id"] == 1 and res["resumes"] == 6 and res["escrow"] == escrow
    assert res["winner"] == robot.address
    events = _events(localnet, tc.app_id, since)
    kinds = [e["event"] for e in events]
    # exactly one job requested, one award, the escrow funded once, one settlement
    assert tc.job_counter() == 1 and kinds.count("JobRequested") == 1
    assert kinds.count("JobAwarded") == 1
    (funded,) = [e for e in events if e["event"] == "Funded"]
    assert funded["escrow"] == escrow
    assert kinds.count("Delivered") == 1 and kinds.count("Settled") == 1
    # the robot was paid exactly once, minted one NFT, and the client holds it
    rep = tc.reputation(robot.address)
    assert rep is not None and (rep.completed, rep.earned) == (1, res["price_microalgo"])
    assert len(created_assets(localnet, robot.address)) == 1
    held: Any = localnet.algod().account_asset_info(client.address, res["asset_id"])
    assert held["asset-holding"]["amount"] == 1
    assert localnet.algod().account_info(escrow)["amount"] == 0  # type: ignore[index, call-overload]
    assert not tc.job_exists(1)  # closed; the MBR credits withdrawn
    crep = tc.reputation(client.address)
    assert crep is not None and crep.refundable == 0
    # the journal: nothing pending, one confirmed group per step
    j = TxnJournal(sdir / "journal.sqlite")
    try:
        assert j.intents("pending") == []
        for purpose in ("request", "award", "fund", "confirm", "close"):
            states = [i.state for i in j.intents(purpose=purpose)]
            assert states.count("confirmed") == 1, (purpose, states)
        assert [i.state for i in j.intents(purpose="request")] == ["confirmed"]
    finally:
        j.close()
    # a finished order just prints its result again
    code, out = cli.finish(cli.resume("o1"))
    assert code == 0 and json.loads(out)["outcome"] == "settled"
    print(f"order killed 6 times, finished in {elapsed:.1f} s")


def _request(tc: TemplateClient, cell: str, i: int) -> JobRequest:
    now = int(chain_now(tc.algod)) + 1
    return JobRequest(
        kind=TaskKind.MAP,
        cell=h3.str_to_int(cell),
        spec_hash=hashlib.sha256(f"spec {i}".encode()).digest(),
        spec_cid="bafkqaaa",
        reserve=1_000_000,
        bid_deadline=now + 60,
        exec_deadline=now + 120,
        review_window=10,
    )


def test_concurrent_clients_get_distinct_jobs(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    assert ipfs_node.api
    since = _round(localnet)
    tc, _ = new_market(localnet)
    cell = cell_near(-9.0, 4.0)
    # eight clients read the same counter and post at once: more than the 6 job ids one
    # request references, so the last ones are refused (id taken) and rebuilt
    clients = [_client(localnet, tmp_path, f"c{i}")[0] for i in range(8)]
    barrier = threading.Barrier(len(clients))
    got: dict[int, Any] = {}

    def post(i: int) -> None:
        req = _request(tc, cell, i)
        barrier.wait()
        try:
            got[i] = tc.request_job(clients[i], req)[0]
        except Exception as exc:  # the assertion below shows it
            got[i] = exc

    threads = [threading.Thread(target=post, args=(i,)) for i in range(len(clients))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert sorted(got.values()) == list(range(1, 9)), got
    for i, job_id in got.items():
        assert tc.job(job_id).client == clients[i].address
    # a request built when the counter was 0 references ids 1-6, all taken now: refused
    stale = tc.request_job_group(clients[0], _request(tc, cell, 50), first_id=1)
    with pytest.raises(TransactionRejected) as refused:
        execute(tc.algod, stale)
    assert job_id_taken(str(refused.value)) and tc.job_counter() == 8
    # two `mob order run` processes at once (nobody bids: both expire, each its own job)
    api = str(ipfs_node.api)
    home = tmp_path / "home"
    (_, ka), (sb, kb) = _client(localnet, tmp_path, "a"), _client(localnet, tmp_path, "b")
    a = OrderCli(localnet, api, home, ka, tc.app_id)
    b = OrderCli(localnet, api, home, kb, tc.app_id)
    pa = a.run("a", cell, **{"bid-window": 3})
    pb = b.run("b", cell, **{"bid-window": 3})
    (ca, oa), (cb, ob) = a.finish(pa), b.finish(pb)
    assert (ca, cb) == (0, 0), (a.logs, b.logs)
    ra, rb = json.loads(oa), json.loads(ob)
    assert ra["outcome"] == rb["outcome"] == "no_bids"
    assert {ra["job_id"], rb["job_id"]} == {9, 10}
    # a journalled request whose ids all went to other clients while it was down: the
    # refused group never commits, so the resumed order requests again - still one job
    c = OrderCli(localnet, api, home, kb, tc.app_id)
    # a 30 s window: the six requests below and the restart must land before the recorded
    # request's deadline, or it is refused for its deadline (`bid_window`), not for its ids
    # (10 s was too short on a loaded CI machine: two test workers beside the localnet)
    code, _ = c.finish(c.run("c", cell, crash_at="request:recorded", **{"bid-window": 30}))
    assert code == -signal.SIGKILL
    for i in range(6):
        tc.request_job(clients[i], _request(tc, cell, 100 + i))
    assert tc.job_counter() == 16
    code, out = c.finish(c.resume("c"))
    assert code == 0, c.logs
    rc = json.loads(out)
    assert rc["job_id"] == 17 and rc["outcome"] == "no_bids"
    j = TxnJournal(home / "orders" / "c" / "journal.sqlite")
    try:
        states = [i.state for i in j.intents(purpose="request")]
        assert states == ["failed", "confirmed"], states
        assert "invalid Box reference" in (j.intents(purpose="request")[0].error or "")
    finally:
        j.close()
    mine = [
        e
        for e in _events(localnet, tc.app_id, since)
        if e["event"] == "JobRequested" and e["client"] == sb.address
    ]
    assert sorted(e["job_id"] for e in mine) == [rb["job_id"], 17]


def test_order_cli_names_the_bad_field(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from mob.scripts.cli import app

    env = {"MOB_HOME": str(tmp_path)}
    cell = cell_near(1.0, 1.0)
    runner = CliRunner()
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    for args, field in (
        (["run", "--cell", cell, "--reserve", "-1"], "--reserve"),
        (["run", "--cell", cell, "--reserve", "1", "--bid-window", "0"], "--bid-window"),
        (["run", "--cell", cell, "--reserve", "1", "--name", "../x"], "--name"),
        (["run", "--cell", cell, "--reserve", "1", "--auto", "--policy", "maybe"], "--policy"),
        (["run", "--cell", cell, "--reserve", "1", "--policy", "accept"], "--policy"),
        (["run", "--cell", cell, "--reserve", "1", "--retry-no-bids"], "--retry-no-bids"),
        (["resume", "../escape"], "name"),
        (["run", "--cell", "zz", "--reserve", "1"], "--cell"),
        (["run", "--cell", cell, "--reserve", "1", "--state-dir", str(a_file)], "--state-dir"),
        (["resume", "nope"], "NAME"),
        (["resume", "--state-dir", str(tmp_path)], "--state-dir"),
        (["resume"], "NAME"),
    ):
        out = runner.invoke(app, ["order", *args], env=env)
        assert out.exit_code == 2, (args, out.output)
        assert field in out.output, (args, out.output)
    assert OrderRequest(cell=cell, reserve_microalgo=1).spec_bytes()


def test_an_order_the_chain_would_refuse_leaves_nothing_behind(
    localnet: LocalnetHandle, ipfs_node: NodeStatus, tmp_path: Path
) -> None:
    """Pre-flight: windows outside the Template's durations, a Template that does not exist and
    a dead IPFS node are refused with one line naming the flag before the journal exists."""
    assert ipfs_node.api
    sk, addr = localnet.new_account(100_000_000)
    key = write_key(tmp_path / "client.key", sk)
    tc = TemplateClient.deploy(
        localnet.algod(), Signer(addr, sk), TemplateParams(min_duration=10, max_duration=600)
    )
    home = tmp_path / "home"
    cli = OrderCli(localnet, str(ipfs_node.api), home, key, tc.app_id)
    cell = cell_near(3.0, 3.0)
    dead_ipfs = f"http://127.0.0.1:{free_port()}"
    for extra, flag, code in (
        (["--bid-window", "3"], "--bid-window", 2),  # shorter than min_duration
        (["--review-window", "900"], "--review-window", 2),  # longer than max_duration
        (["--exec-window", "601"], "--exec-window", 2),
        (["--app-id", "999999"], "--app-id", 2),
        (["--ipfs-api", dead_ipfs], "--ipfs-api ($IPFS_API): no IPFS RPC", 3),  # outage: 3
    ):
        args = ["run", "--cell", cell, "--reserve", "1", "--app-id", str(tc.app_id), "--auto"]
        proc = cli.start([*args, "--name", "refused", *extra])
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == code, (extra, out, err)
        refusal = json.loads(out)  # under --json the error is one JSON object on stdout
        assert refusal["ok"] is False and refusal["exit_code"] == code, refusal
        assert flag in refusal["error"] and "Traceback" not in err, (extra, refusal, err)
        assert not (home / "orders" / "refused").exists(), (extra, "an order dir was created")
    assert tc.job_counter() == 0  # nothing was posted
