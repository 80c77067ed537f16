"""Template.report: only the Job recorded at award reports its settlement."""

from __future__ import annotations

from mob.contracts.constants import Status, job_box_name
from tests.contracts.conftest import Market
from tests.contracts.helpers import fails


def test_fail_report_by_job(market: Market) -> None:
    """Only the Job app recorded at award may report a settlement (no forged reputation)."""
    job = market.awarded_job()
    with fails("report_by_job"):
        market.tc.call(
            job.client,
            "report",
            [job.job_id, int(Status.SETTLED), 5, 0],
            boxes=[job_box_name(job.job_id)],
        )
