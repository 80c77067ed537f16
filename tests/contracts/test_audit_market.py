"""`mob audit` rebuilds a whole market lifecycle from blocks alone (real contracts, real chain)."""

from __future__ import annotations

from pathlib import Path

from algosdk import logic

from mob.robot_client.audit.flows import balance_report
from mob.robot_client.audit.indexer import AuditIndex
from mob.robot_client.audit.reports import cell_report, delivered_assets, job_timeline, robot_report
from tests.contracts.conftest import Market


def test_audit_rebuilds_job_cell_robot_and_balances(market: Market, tmp_path: Path) -> None:
    job = market.open_job([9_000_000, 8_000_000, 7_000_000])
    market.past_bid_deadline()
    app_id, _ = market.tc.award(job.client, job.job_id)
    from mob.contracts.clients.job_client import JobClient

    job.app = JobClient(market.algod, app_id)
    job.escrow = market.empty_account()
    job.app.fund(job.client, job.escrow)
    assert job.provider is not None
    job.nft = market.mint(job.provider, job.cell)
    job.app.deliver(job.provider, job.nft)
    job.app.confirm(job.client, 5)

    index = AuditIndex(tmp_path / "audit.sqlite")
    index.sync(market.algod)
    template = market.tc.app_id
    tl = job_timeline(index, template, job.job_id)
    names = [s["event"] for s in tl.steps]
    assert names[0] == "JobRequested"
    for expected in ("BidPlaced", "JobAwarded", "Funded", "Delivered", "Settled"):
        assert expected in names, names
    assert (
        names.index("JobAwarded")
        < names.index("Funded")
        < names.index("Delivered")
        < names.index("Settled")
    )
    assert [b["price"] for b in tl.bids] == [9_000_000, 8_000_000, 7_000_000]
    assert [b["bidder"] for b in tl.bids] == [p.address for p in job.providers]
    assert tl.status == "settled" and tl.job_app == app_id
    funded = next(s for s in tl.steps if s["event"] == "Funded")
    assert funded["rekey_proof"]["sender"] == job.escrow.address
    assert funded["rekey_proof"]["rekey_to"] == logic.get_application_address(app_id)
    delivered = next(s for s in tl.steps if s["event"] == "Delivered")
    assert delivered["asset"] == job.nft
    # The escrow paid the winner exactly the price.
    paid = [
        p
        for p in tl.payments
        if p.get("sender") == job.escrow.address and p.get("receiver") == job.provider.address
    ]
    assert sum(p["amount"] for p in paid) == 7_000_000

    winner = robot_report(index, template, job.provider.address)
    assert winner["jobs_won"] == [job.job_id] and winner["earned_microalgo"] == 7_000_000
    assert winner["outcomes"] == {"settled": 1}
    loser = robot_report(index, template, job.providers[0].address)
    assert loser["jobs_lost"] == [job.job_id] and loser["jobs_won"] == []

    cell = cell_report(index, template, job.cell)
    assert cell["pioneer"]["provider"] == job.provider.address
    assert cell["pioneer"]["asset"] == job.nft
    [nft] = cell["nfts"]
    assert nft["asset"] == job.nft and nft["minted"]["sender"] == job.provider.address
    assert nft["transfers"], "the NFT moved to the job and on to the client"

    assert any(d["asset"] == job.nft for d in delivered_assets(index, template))
    assert balance_report(index).balanced

    # The same answers through the CLI, against this algod, as JSON.
    import json
    import os
    import subprocess
    import sys

    env = {
        **os.environ,
        "ALGOD_SERVER": market.ln.algod_server,
        "ALGOD_TOKEN": market.ln.token,
        "MOB_HOME": str(tmp_path / "home"),
    }

    def mob(*args: str) -> dict:  # type: ignore[type-arg]
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "mob.scripts.cli",
                "audit",
                *args,
                "--json",
                "--index",
                str(tmp_path / "cli.sqlite"),
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout)  # type: ignore[no-any-return]

    assert mob("job", str(job.job_id), "--app", str(template))["status"] == "settled"
    assert mob("robot", job.provider.address, "--app", str(template))["jobs_won"] == [job.job_id]
    assert mob("cell", str(job.cell), "--app", str(template))["pioneer"]["asset"] == job.nft
    assert mob("balance")["balanced"] is True
    # tables name the addresses this machine knows: a key file's name, the Job app by its id
    from mob.core.keys import write_key
    from mob.core.labels import short_address

    write_key(tmp_path / "home" / "keys" / "pioneer.key", job.provider.private_key)

    def rendered(*args: str, columns: int) -> subprocess.CompletedProcess[str]:
        """A report as its table (no --json), from the index the JSON calls built."""
        return subprocess.run(
            [sys.executable, "-m", "mob.scripts.cli", "audit", *args, "--app", str(template),
             "--no-sync", "--index", str(tmp_path / "cli.sqlite")],
            env={**env, "COLUMNS": str(columns)},
            capture_output=True,
            text=True,
            timeout=60,
        )  # fmt: skip

    table = rendered("cell", str(job.cell), columns=150)
    assert table.returncode == 0, table.stderr
    assert f"asset {job.nft}" in table.stdout and "minted" in table.stdout
    assert "delivered (made)" in table.stdout and f"job {job.job_id}" in table.stdout
    assert f"pioneer {short_address(job.provider.address)}" in table.stdout
    assert "Job app " in table.stdout
    timeline = rendered("job", str(job.job_id), columns=200)
    assert timeline.returncode == 0, timeline.stderr
    assert " UTC " in timeline.stdout and "bid_deadline=20" in timeline.stdout  # a date, not epoch
    assert f"provider=pioneer {short_address(job.provider.address)}" in timeline.stdout
    assert "escrow=escrow of job" in timeline.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "mob.scripts.cli", "audit", "robot", "nope"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "ADDRESS" in bad.stderr
