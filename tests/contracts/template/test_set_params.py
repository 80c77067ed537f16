"""Template.create / set_params: the market parameters and their ranges."""

from __future__ import annotations

import pytest
from algosdk import transaction
from algosdk.atomic_transaction_composer import AtomicTransactionComposer

from mob.contracts.clients.client_base import execute, program, suggested
from mob.contracts.constants import MAX_DURATION, MAX_PRICE
from tests.contracts.conftest import PARAMS, Market
from tests.contracts.helpers import fails


def test_pass_set_params_keeps_live_auction(market: Market) -> None:
    job = market.open_job([])
    from tests.contracts.conftest import PARAMS

    market.tc.set_params(market.admin, PARAMS.model_copy(update={"collateral_bps": 5_000}))
    try:
        assert market.tc.job(job.job_id).collateral_bps == 2_000  # snapshotted at request
    finally:
        market.tc.set_params(market.admin, PARAMS)


def test_fail_param_bps(market: Market) -> None:
    from tests.contracts.conftest import PARAMS

    args = PARAMS.args()
    args[2] = 10_001
    with fails("param_bps"):
        market.tc.call(market.admin, "set_params", args)


def _create_template(market: Market, args: list[int]) -> None:
    prog = program("MobTemplate")
    uints, byts = prog.global_schema
    atc = AtomicTransactionComposer()
    atc.add_method_call(
        app_id=0,
        method=prog.method("create"),
        sender=market.admin.address,
        sp=suggested(market.algod),
        signer=market.admin.signer,
        method_args=args,  # type: ignore[arg-type]
        approval_program=prog.approval,
        clear_program=prog.clear,
        global_schema=transaction.StateSchema(uints, byts),  # type: ignore[no-untyped-call]
        local_schema=transaction.StateSchema(0, 0),  # type: ignore[no-untyped-call]
        extra_pages=prog.extra_pages,
    )
    execute(market.algod, atc)


def _bad_params(market: Market, method: str, **over: int) -> None:
    args = PARAMS.model_copy(update=over).args()  # model_copy does not validate: raw values
    if method == "create":
        _create_template(market, args)
    else:
        try:
            market.tc.call(market.admin, "set_params", args)  # type: ignore[arg-type]
        finally:
            assert market.tc.params() == PARAMS


@pytest.mark.parametrize("method", ["create", "set_params"])
def test_fail_param_durations(market: Market, method: str) -> None:
    """A zero minimum window (a bid/review window of 0 s) or min above max is refused."""
    with fails("param_durations"):
        _bad_params(market, method, min_duration=0)
    with fails("param_durations"):
        _bad_params(market, method, min_duration=100, max_duration=99)


@pytest.mark.parametrize("method", ["create", "set_params"])
def test_fail_param_max_duration(market: Market, method: str) -> None:
    """Second re-audit (Low): an unbounded max_duration let a request put its deadlines near
    2**64 (a bidder's collateral locked indefinitely); above MAX_DURATION (30 days) is
    refused, MAX_DURATION itself is accepted."""
    with fails("param_max_duration"):
        _bad_params(market, method, max_duration=MAX_DURATION + 1)
    with fails("param_max_duration"):
        _bad_params(market, method, max_duration=2**64 - 1)
    if method == "create":
        _create_template(market, PARAMS.model_copy(update={"max_duration": MAX_DURATION}).args())


def test_pass_set_params_bumps_params_version(market: Market) -> None:
    """Every set_params (even with unchanged values) increments `params_version`; a refused
    one does not."""
    tc = market.tc
    old = tc.params_version()
    tc.set_params(market.admin, PARAMS)
    assert tc.params_version() == old + 1
    with fails("param_max_duration"):
        _bad_params(market, "set_params", max_duration=MAX_DURATION + 1)
    assert tc.params_version() == old + 1


@pytest.mark.parametrize("method", ["create", "set_params"])
def test_fail_param_step_floor(market: Market, method: str) -> None:
    """A step floor above MAX_PRICE would freeze every auction (and bound the arithmetic)."""
    with fails("param_step_floor"):
        _bad_params(market, method, step_floor=MAX_PRICE + 1)
