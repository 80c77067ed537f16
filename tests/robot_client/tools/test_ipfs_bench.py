"""A small run of `mob bench ipfs` (two 10 KB maps) so the benchmark cannot rot."""

from __future__ import annotations

import pytest

from mob.robot_client.tools.ipfs_bench import THESIS_PUBLISH_MINT_S, run_bench

pytestmark = pytest.mark.integration  # IPFS nodes


def test_bench_runs_and_reports_ratios() -> None:
    (row,) = run_bench(samples=2, seed=1, sizes=["10 KB"])
    assert row.n == 2 and row.size == "10 KB"
    assert 0 < row.publish_p50_s <= row.publish_p95_s
    assert 0 < row.verify_p50_s <= row.verify_p95_s
    assert row.x_thesis == THESIS_PUBLISH_MINT_S / row.publish_p50_s
