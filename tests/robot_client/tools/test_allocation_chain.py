"""`--chain`: the in-process auctions and the Template contract's agree (embedded localnet)."""

from __future__ import annotations

import pytest

from mob.engine.datasheet import get_datasheet
from mob.engine.local_market import SimClock
from mob.engine.make_or_buy import Bid, Mode, NoBid
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.tools.allocation_chain import (
    ContractStepRebid,
    contract_step,
    run_chain_check,
)
from mob.simulation.allocation.experiment_heterogeneous import HeterogeneousConfig

pytestmark = pytest.mark.integration  # the localnet


def _bid(price: int, floor: int) -> Bid:
    return Bid(task_id="t", robot="r", price_microalgo=price, floor_microalgo=floor,
               mode=Mode.MAKE, cost_usd=1.0, dt_s=1.0, risk=0.5, submitted_s=0.0,
               deadline_s=None, components=())  # fmt: skip


def test_contract_step_rebid_mirrors_the_template_rule() -> None:
    assert contract_step(10_000_000) == 200_000 and contract_step(10_000) == 1_000
    pol = ContractStepRebid()
    out = pol.rebid(_bid(12_000_000, 9_000_000), 10_000_000, now_s=3.0)
    assert isinstance(out, Bid) and out.price_microalgo == 9_800_000 and out.submitted_s == 3.0
    assert pol.rebid(_bid(9_000_000, 8_000_000), 10_000_000, 0.0) is None  # already leads
    assert isinstance(pol.rebid(_bid(12_000_000, 9_900_000), 10_000_000, 0.0), NoBid)
    assert SimClock().now() == 0.0 and get_datasheet("a200_0001").spawn_s == 0


def test_chain_auctions_match_in_process(localnet: LocalnetHandle) -> None:
    cfg = HeterogeneousConfig(scenarios=1, runs=1, seed=1, n_tasks=3)
    report = run_chain_check(cfg, localnet=localnet)
    assert len(report.auctions) >= 3
    assert report.all_agree, [a for a in report.auctions if not a.same]
    for a in report.auctions:
        assert a.chain_winner is not None and a.job_app is not None and a.chain_bids >= 1
        assert a.chain_price is not None and a.local_price is not None
        # Same decrement rule on both sides: the final prices are within one step.
        assert abs(a.chain_price - a.local_price) <= contract_step(max(a.chain_price,
                                                                       a.local_price))  # fmt: skip
    assert report.transactions > len(report.auctions) * 3
