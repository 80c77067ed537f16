"""The contracts benchmark: opcode measurement (fast) and a small end-to-end run (slow)."""

from __future__ import annotations

import pytest

from mob.contracts.clients.client_base import Signer, budget_probe, metered
from mob.contracts.tools.bench import _Env, run
from mob.contracts.tools.budget import Burner
from mob.localnet.testing import LocalnetHandle
from tests.contracts.conftest import PARAMS, Market


def test_budget_probe_measures_without_committing(market: Market) -> None:
    """The burner finds a plausible opcode count, the same twice, and changes no state."""
    (payer,) = market.accounts(1)
    burner = Burner.deploy(market.algod, payer)
    assert 0 < burner.fixed < 30
    counts = []
    for _ in range(2):
        rnd = market.algod.status()["last-round"]  # type: ignore[index, call-overload]
        with budget_probe(burner.used), metered() as m:
            market.tc.set_params(market.admin, PARAMS)
        counts.append(m.opcodes)
        # the probe's groups were all rejected: only the real call made a block
        assert market.algod.status()["last-round"] == rnd + 1  # type: ignore[index, call-overload]
    assert counts[0] == counts[1] and counts[0] is not None and 40 < counts[0] < 700


@pytest.mark.slow
def test_bench_small(localnet: LocalnetHandle) -> None:
    env = _Env(
        algod=localnet.algod(),
        funder=Signer(localnet.dispenser_address, localnet.dispenser_key),
        advance=localnet.advance_time,
        now=localnet.latest_timestamp,
    )
    report = run(env, seed=3, bids=2)
    flows = {f.flow: f for f in report.flows}
    assert flows["confirm"].txns == 8 and flows["confirm"].fees == 8_000
    assert flows["award"].mbr_locked > 0 and flows["close_job"].mbr_locked < 0
    ops = flows["bid (mean of 2)"].opcode_budget
    assert ops is not None and 50 < ops < 700
    life = flows["full lifecycle (2 bids)"]
    assert life.groups == 8 and life.opcode_budget and life.opcode_budget > ops
    assert report.baseline_s > 0 and report.lifecycle_s > 0
