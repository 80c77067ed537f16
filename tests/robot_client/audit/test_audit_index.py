"""The audit index follows real blocks, resumes after interruption, and money flows balance."""

from __future__ import annotations

from pathlib import Path

from algosdk import account, transaction

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.audit.flows import FEE_SINK, balance_report
from mob.robot_client.audit.indexer import AuditIndex


def test_sync_is_resumable_and_flows_balance(localnet: LocalnetHandle, tmp_path: Path) -> None:
    algod = localnet.algod()
    sk, a = localnet.new_account(5_000_000)
    _, b = account.generate_account()
    sp = algod.suggested_params()
    pay = transaction.PaymentTxn(a, sp, b, 1_234_567, note=b"audit me").sign(sk)
    txid = algod.send_transaction(pay)
    transaction.wait_for_confirmation(algod, txid, 5)
    # Close the rest of a's balance to b: closing amounts must be counted too.
    close = transaction.PaymentTxn(a, algod.suggested_params(), b, 0, close_remainder_to=b).sign(sk)
    transaction.wait_for_confirmation(algod, algod.send_transaction(close), 5)
    latest = int(algod.status()["last-round"])

    index = AuditIndex(tmp_path / "audit.sqlite")
    half = latest // 2
    first = index.sync(algod, until=half)
    assert first.last_round == half and index.last_round == half
    index.close()
    index = AuditIndex(tmp_path / "audit.sqlite")  # "interrupted", reopened
    second = index.sync(algod)
    assert second.first_round == half + 1
    assert index.rows("SELECT COUNT(*) n FROM blocks")[0]["n"] == latest
    row = index.rows("SELECT * FROM txns WHERE txid = ?", [txid])[0]
    assert (row["sender"], row["receiver"], row["amount"], row["note"]) == (
        a,
        b,
        1_234_567,
        b"audit me",
    )

    report = balance_report(index)
    assert report.balanced, report.total
    # Accounts created inside the indexed range hold exactly their net flow.
    assert report.parties[b].net == algod.account_info(b)["amount"]
    assert report.parties[a].net == 0 == algod.account_info(a)["amount"]
    assert report.parties[FEE_SINK].received >= 3000
