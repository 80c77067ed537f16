"""Template.set_admin (and set_params): admin only."""

from __future__ import annotations

from tests.contracts.conftest import Market
from tests.contracts.helpers import fails


def test_fail_admin_only(market: Market) -> None:
    (mallory,) = market.accounts(1)
    with fails("admin_only"):
        market.tc.set_params(mallory, market.tc.params())
    with fails("admin_only"):
        market.tc.call(mallory, "set_admin", [mallory.address])
