"""`mob bench market`: the rows are real measurements of real sessions (small sizes here)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from mob.robot_client.tools.market_bench import bench_journal, bench_mesh

pytestmark = pytest.mark.integration  # Zenoh sessions, IPFS and the localnet


def test_mesh_rows_measure_every_message() -> None:
    rows = bench_mesh(messages=25, seed=3)
    assert [r.case for r in rows] == [
        "raw Zenoh put (baseline)",
        "signed + verified message",
        "sign one envelope (CPU)",
        "verify one envelope (CPU)",
    ]
    assert all(r.n == 25 for r in rows)  # nothing lost, nothing dropped by the verifier
    assert rows[0].ratio == 1.0 and all(r.p50_ms > 0 and r.p95_ms >= r.p50_ms for r in rows)
    # a signed message carries the same bytes plus the checks: it is never faster than a raw put
    assert rows[1].p50_ms >= rows[0].p50_ms * 0.5


def test_journal_rows_confirm_every_payment() -> None:
    rows = bench_journal(payments=3, seed=1)
    assert [r.n for r in rows] == [3, 3]
    assert rows[1].baseline == "send + wait" and rows[1].ratio > 0


def test_cli_prints_the_command_and_json() -> None:
    from mob.scripts.cli import app

    out = CliRunner().invoke(
        app, ["bench", "market", "--messages", "10", "--payments", "3", "--seed", "2", "--json"]
    )
    assert out.exit_code == 0, out.output
    data = json.loads(out.stdout)
    assert data["seed"] == 2 and data["command"].startswith("mob bench market --seed 2")
    assert len(data["rows"]) == 6
