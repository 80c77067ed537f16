"""Template update / delete (bare): always refused."""

from __future__ import annotations

from algosdk import transaction

from mob.contracts.clients.client_base import suggested, twsig
from tests.contracts.conftest import Market
from tests.contracts.helpers import fails


def test_fail_no_update_no_delete(market: Market) -> None:
    tc = market.tc
    with fails("no_update"):
        _bare(market, transaction.OnComplete.UpdateApplicationOC)
    with fails("no_delete"):
        _bare(market, transaction.OnComplete.DeleteApplicationOC)
    assert tc.balance() > 0


def _bare(market: Market, oc: transaction.OnComplete) -> None:
    from algosdk.atomic_transaction_composer import AtomicTransactionComposer

    from mob.contracts.clients.client_base import execute

    prog = market.tc.prog
    if oc == transaction.OnComplete.UpdateApplicationOC:
        txn: transaction.Transaction = transaction.ApplicationUpdateTxn(
            market.admin.address,
            suggested(market.algod),
            market.tc.app_id,
            prog.approval,
            prog.clear,
        )
    else:
        txn = transaction.ApplicationDeleteTxn(
            market.admin.address, suggested(market.algod), market.tc.app_id
        )
    atc = AtomicTransactionComposer()
    atc.add_transaction(twsig(txn, market.admin))
    execute(market.algod, atc)
