"""`mob bench market --robots N --jobs M --clients K` (issue 19): the market at scale, here at
the smallest size - a fleet process of robot agents, concurrent clients, every job final, the
audit balanced, and the row's figures consistent with the chain."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from mob.robot_client.tools.market_scale import ScaleOptions, _cells, place_robots, run_scale_row
from mob.scripts.cli import app


def test_clients_beyond_jobs_is_one_line_naming_clients() -> None:
    res = CliRunner().invoke(
        app, ["bench", "market", "--robots", "3", "--jobs", "2", "--clients", "5"]
    )
    assert res.exit_code == 2, res.output
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1 and "--clients" in lines[0], res.output


def test_more_daemons_than_robots_is_one_line_naming_daemons() -> None:
    res = CliRunner().invoke(
        app, ["bench", "market", "--robots", "3", "--jobs", "2", "--clients", "1", "--daemons", "4"]
    )
    assert res.exit_code == 2, res.output
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1 and "--daemons" in lines[0], res.output


@pytest.mark.integration
@pytest.mark.timeout(600)
@pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")
def test_a_small_market_settles_every_job_and_balances(tmp_path: Path) -> None:
    said: list[str] = []
    # one able robot in range of each job: the others decline it unpriced, out of range
    opts = ScaleOptions(
        robots=3,
        jobs=2,
        clients=2,
        seed=1,
        bid_window_s=10,
        review_window_s=3,
        min_in_range=1,
        retry_no_bids=1,
    )
    row = run_scale_row(opts, tmp_path, said.append)
    assert row.all_final and row.settled == 2, (row.outcomes, said[-5:])
    # every order's requests are counted; an attempt after an empty auction is still settled
    assert row.retry_no_bids == 1 and row.first_attempt_settled <= row.settled
    assert row.jobs <= row.requests <= 2 * row.jobs
    assert row.service_radius_m is not None and row.in_range_min == 1
    _declines_match_distances(tmp_path, row.service_radius_m)
    assert row.contention == "listen" and row.fleet_exit == 0, said[-5:]
    assert row.audit_balanced is True
    # each job is at least request, bids, award, funding, delivery, payment on chain
    assert row.txns >= 2 * 6 and row.blocks > 0 and row.txns_per_s > 0
    assert row.p50_settle_s is not None and row.p95_settle_s is not None
    assert 0 < row.p50_settle_s <= row.p95_settle_s <= row.wall_s
    roles = {u.role: u for u in row.processes}
    assert {"fleet", "daemon", "localnet", "clients"} <= set(roles)
    assert all(u.cpu_s > 0 and u.peak_rss_mb > 0 for u in row.processes)
    # one robot a daemon process of its own (the default), the others agents of the fleet
    assert any("fleet of 2 robot agents" in m for m in said)
    assert row.fleet_agents == 2 and row.daemon_exits == [0]
    assert row.daemon_peak_rss_mb == roles["daemon"].peak_rss_mb
    assert row.rss_per_agent_mb == round(roles["fleet"].peak_rss_mb / 2, 1)
    # the fleet's agents shared reads; the node's evaluator ran at least once per block
    assert row.shared_reads and (row.node_requests or 0) > 0 and (row.read_hits or 0) > 0
    assert row.eval_runs >= row.blocks and row.eval_s > 0
    assert 0 <= row.rejected_runs <= row.eval_runs
    assert not any(Path(tmp_path).glob("localnet/localnet.pid"))  # everything stopped


def _declines_match_distances(root: Path, radius_m: float) -> None:
    """Every robot declined `out_of_range` exactly the jobs whose cell centre lies beyond
    the radius from where it started (a metre of slack either way for its first moves)."""
    from mob.robot_client.robot.config import DEFAULT_LANDER
    from mob.robot_client.robot.executor import Frame
    from mob.robot_client.robot.state import read_status

    frame = Frame(DEFAULT_LANDER)
    seen = {"far": 0, "near": 0}
    daemons = [json.loads(p.read_text()) for p in root.glob("robots/*/config.json")]
    for robot in json.loads((root / "fleet.json").read_text())["robots"] + daemons:
        x0, y0 = frame.to_xy(*robot["start"])
        for rec in read_status(Path(robot["state_dir"])).jobs.values():
            away = math.dist(frame.to_xy(*frame.grid.centre(rec.cell)), (x0, y0))
            out = rec.decision_text == "declined:out_of_range"
            if away > radius_m + 1.0:
                assert out, (robot["state_dir"], rec.job_id, away, rec.decision_text)
                seen["far"] += 1
            elif away < radius_m - 1.0:
                assert not out, (robot["state_dir"], rec.job_id, away)
                seen["near"] += 1
    assert seen["far"] > 0 and seen["near"] > 0, seen


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    robots=st.integers(1, 60),
    jobs=st.integers(1, 40),
    k=st.integers(1, 10),
)
def test_the_automatic_radius_is_the_smallest_that_leaves_every_job_k_able_robots(
    seed: int, robots: int, jobs: int, k: int
) -> None:
    cams = [i % 3 != 2 for i in range(robots)]  # every third robot cannot image
    cells = _cells(seed, jobs)
    imaging = [j % 2 == 1 for j in range(jobs)]
    place = place_robots(seed, cams, cells, imaging, None, k)
    assert place == place_robots(seed, cams, cells, imaging, None, k)  # seeded
    able = [sum(1 for c in cams if c or not need) for need in imaging]
    assert all(n >= min(k, a) for n, a in zip(place.in_range, able, strict=True))
    tighter = place_robots(seed, cams, cells, imaging, place.service_radius_m - 1.0, k)
    if place.service_radius_m > 1.0:  # a metre less and some job falls short
        assert any(n < min(k, a) for n, a in zip(tighter.in_range, able, strict=True))
    # the starts lie on the jobs' disc, and a given radius is kept as it is
    assert len(place.starts) == robots
    assert place_robots(seed, cams, cells, imaging, 7.5, k).service_radius_m == 7.5


def test_the_marginal_rss_is_the_rows_difference_per_added_agent() -> None:
    from types import SimpleNamespace

    from mob.scripts.cli_bench import _marginal_rss

    def row(agents: int, fleet_mb: float | None) -> SimpleNamespace:
        use = [] if fleet_mb is None else [SimpleNamespace(role="fleet", peak_rss_mb=fleet_mb)]
        # one robot of each row a daemon of its own: the agents of the fleet are what count
        return SimpleNamespace(robots=agents + 1, fleet_agents=agents, processes=use)

    assert _marginal_rss([row(10, 221.2), row(100, 2343.4)]) == 23.6
    assert _marginal_rss([row(10, 221.2)]) is None  # no baseline row: nothing to subtract
    assert _marginal_rss([row(10, None), row(100, 2343.4)]) is None
    assert _marginal_rss([row(10, 221.2), row(10, 300.0)]) is None
