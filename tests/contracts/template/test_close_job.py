"""Template.close_job: a final Job is deleted, its MBR back to the sponsor and the client."""

from __future__ import annotations

from mob.contracts.clients.client_base import Signer
from mob.contracts.constants import Status, job_box_name, rep_box_name
from tests.contracts.conftest import Job, Market
from tests.contracts.helpers import fails


def test_fail_close_job_app(market: Market, settled_a: Job, clean_funded: Job) -> None:
    """Closing a final job id while naming a *live* Job app (holding collateral and the
    escrow's key) must not delete that app."""
    tc, live = market.tc, clean_funded.app
    assert live is not None
    g_sponsor = live.state().sponsor
    with fails("close_job_app"):
        tc.call(
            settled_a.client,
            "close_job",
            [settled_a.job_id, live.app_id, g_sponsor],
            inner=2,
            boxes=[job_box_name(settled_a.job_id), rep_box_name(g_sponsor)],
        )
    assert live.state().status == Status.FUNDED and tc.job_exists(settled_a.job_id)


def test_fail_close_sponsor(market: Market, settled_a: Job, mallory: Signer) -> None:
    """The freed app MBR is credited to the sponsor recorded in the Job, not to whoever the
    caller names."""
    tc, jc = market.tc, settled_a.app
    assert jc is not None
    with fails("close_sponsor"):
        tc.call(
            mallory,
            "close_job",
            [settled_a.job_id, jc.app_id, mallory.address],
            inner=2,
            boxes=[
                job_box_name(settled_a.job_id),
                rep_box_name(mallory.address),
                rep_box_name(settled_a.client.address),
            ],
        )
    assert tc.job_exists(settled_a.job_id) and jc.balance() > 0
