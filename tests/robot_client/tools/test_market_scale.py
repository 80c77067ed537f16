"""`mob bench market --robots N --jobs M --clients K` (issue 19): the market at scale, here at
the smallest size - a fleet process of robot agents, concurrent clients, every job final, the
audit balanced, and the row's figures consistent with the chain."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mob.robot_client.tools.market_scale import ScaleOptions, run_scale_row
from mob.scripts.cli import app


def test_clients_beyond_jobs_is_one_line_naming_clients() -> None:
    res = CliRunner().invoke(
        app, ["bench", "market", "--robots", "3", "--jobs", "2", "--clients", "5"]
    )
    assert res.exit_code == 2, res.output
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1 and "--clients" in lines[0], res.output


@pytest.mark.integration
@pytest.mark.timeout(600)
@pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")
def test_a_small_market_settles_every_job_and_balances(tmp_path: Path) -> None:
    said: list[str] = []
    opts = ScaleOptions(robots=3, jobs=2, clients=2, seed=1, bid_window_s=10, review_window_s=3)
    row = run_scale_row(opts, tmp_path, said.append)
    assert row.all_final and row.settled == 2, (row.outcomes, said[-5:])
    assert row.contention == "listen" and row.fleet_exit == 0, said[-5:]
    assert row.audit_balanced is True
    # each job is at least request, bids, award, funding, delivery, payment on chain
    assert row.txns >= 2 * 6 and row.blocks > 0 and row.txns_per_s > 0
    assert row.p50_settle_s is not None and row.p95_settle_s is not None
    assert 0 < row.p50_settle_s <= row.p95_settle_s <= row.wall_s
    roles = {u.role: u for u in row.processes}
    assert {"fleet", "localnet", "clients"} <= set(roles)
    assert all(u.cpu_s > 0 and u.peak_rss_mb > 0 for u in row.processes)
    assert any("fleet of 3 robot agents" in m for m in said)
    # the fleet's agents shared reads; the node's evaluator ran at least once per block
    assert row.shared_reads and (row.node_requests or 0) > 0 and (row.read_hits or 0) > 0
    assert row.eval_runs >= row.blocks and row.eval_s > 0
    assert 0 <= row.rejected_runs <= row.eval_runs
    assert not any(Path(tmp_path).glob("localnet/localnet.pid"))  # everything stopped
