"""The crash-safe journal against the real localnet: no duplicate, no loss, no re-signing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from algosdk import account, transaction

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.errors import JournalError


def _payment(localnet: LocalnetHandle, sk: str, sender: str, to: str, amount: int, **sp_kw: Any):  # type: ignore[no-untyped-def]
    sp = localnet.algod().suggested_params()
    for k, v in sp_kw.items():
        setattr(sp, k, v)
    return transaction.PaymentTxn(sender, sp, to, amount).sign(sk)


def test_submit_is_idempotent_per_key(localnet: LocalnetHandle, tmp_path: Path) -> None:
    sk, a = localnet.new_account(5_000_000)
    _, b = account.generate_account()
    j = TxnJournal(tmp_path / "j.sqlite")
    algod = localnet.algod()
    first = j.submit(algod, "pay:1", "payment", [_payment(localnet, sk, a, b, 1_000_000)])
    assert first.state == "confirmed" and first.confirmed_round
    # A second call with a freshly signed (different) txn under the same key sends nothing.
    again = j.submit(algod, "pay:1", "payment", [_payment(localnet, sk, a, b, 1_000_001)])
    assert again.txids == first.txids
    assert algod.account_info(b)["amount"] == 1_000_000


def test_crash_after_intent_before_send_is_finished_by_settle(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    sk, a = localnet.new_account(5_000_000)
    _, b = account.generate_account()
    path = tmp_path / "j.sqlite"
    j = TxnJournal(path)
    j.record("bid:7:500", "bid", [_payment(localnet, sk, a, b, 200_000)])  # then "crash"
    j.close()
    reopened = TxnJournal(path)
    with pytest.raises(JournalError):
        reopened.resume(localnet.algod(), "bid:unknown")
    done = reopened.resume(localnet.algod(), "bid:7:500")
    assert done.state == "confirmed"
    assert localnet.algod().account_info(b)["amount"] == 200_000
    # Settling again changes nothing and sends nothing.
    assert reopened.settle(localnet.algod()) == []
    assert localnet.algod().account_info(b)["amount"] == 200_000


def test_crash_after_send_counts_already_in_ledger_as_success(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    sk, a = localnet.new_account(5_000_000)
    _, b = account.generate_account()
    j = TxnJournal(tmp_path / "j.sqlite")
    stxn = _payment(localnet, sk, a, b, 300_000)
    j.record("pay:x", "payment", [stxn])
    algod = localnet.algod()
    transaction.wait_for_confirmation(algod, algod.send_transaction(stxn), 5)  # sent, then crash
    [done] = j.settle(algod)
    assert done.state == "confirmed"
    assert algod.account_info(b)["amount"] == 300_000


def test_expired_intent_is_never_resent_and_can_be_replaced(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    sk, a = localnet.new_account(5_000_000)
    _, b = account.generate_account()
    algod = localnet.algod()
    last = int(algod.status()["last-round"])
    j = TxnJournal(tmp_path / "j.sqlite")
    j.record(
        "pay:old", "payment", [_payment(localnet, sk, a, b, 400_000, first=last, last=last + 1)]
    )
    localnet.fund(a, 1)
    localnet.fund(a, 1)  # two rounds later the txn can no longer commit
    [done] = j.settle(algod)
    assert done.state == "expired"
    assert algod.account_info(b)["amount"] == 0
    with pytest.raises(JournalError):
        j.forget_expired("pay:1-unknown")
    j.forget_expired("pay:old")
    assert (
        j.submit(algod, "pay:old", "payment", [_payment(localnet, sk, a, b, 400_000)]).state
        == "confirmed"
    )


def test_confirmed_intent_past_its_window_is_found_in_the_blocks(
    localnet: LocalnetHandle, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A real algod forgets a confirmed txn's pending info after a while; a restart long after
    must still see it as confirmed (the blocks say so), never as expired - which would let the
    caller sign a second payment / request."""
    import mob.robot_client.chain.journal as journal_mod

    sk, a = localnet.new_account(5_000_000)
    _, b = account.generate_account()
    algod = localnet.algod()
    last = int(algod.status()["last-round"])
    stxn = _payment(localnet, sk, a, b, 250_000, first=last, last=last + 2)
    j = TxnJournal(tmp_path / "j.sqlite")
    j.record("pay:sent", "payment", [stxn])
    sent = transaction.wait_for_confirmation(algod, algod.send_transaction(stxn), 5)  # then crash
    for _ in range(3):
        localnet.fund(a, 1)  # the window closes
    monkeypatch.setattr(journal_mod, "_confirmed_round", lambda algod, txid: None)  # forgotten
    [done] = j.settle(algod)
    assert done.state == "confirmed" and done.confirmed_round == sent["confirmed-round"]
    assert algod.account_info(b)["amount"] == 250_000


def test_rejected_intent_is_marked_failed_with_the_reason(
    localnet: LocalnetHandle, tmp_path: Path
) -> None:
    sk, a = localnet.new_account(300_000)
    _, b = account.generate_account()
    j = TxnJournal(tmp_path / "j.sqlite")
    res = j.submit(
        localnet.algod(), "pay:big", "payment", [_payment(localnet, sk, a, b, 10_000_000)]
    )
    assert res.state == "failed" and "overspend" in (res.error or "")


def test_facts_survive_reopen(tmp_path: Path) -> None:
    j = TxnJournal(tmp_path / "j.sqlite")
    j.set_fact("pin:bafy", {"size": 3})
    j.close()
    assert TxnJournal(tmp_path / "j.sqlite").fact("pin:bafy") == {"size": 3}
