"""The fleet's shared algod client: one request per read per round, never an answer older than
what the caller has seen confirmed, writes and waits never cached."""

from __future__ import annotations

import threading
from typing import Any

import pytest
from algosdk import transaction
from algosdk.error import AlgodHTTPError

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.chain.shared_reads import RoundCachedAlgod


def _pay(ln: LocalnetHandle, algod: Any, sk: str, addr: str, to: str, amt: int) -> int:
    txn = transaction.PaymentTxn(addr, algod.suggested_params(), to, amt).sign(sk)
    txid = algod.send_transaction(txn)
    return int(transaction.wait_for_confirmation(algod, txid, 10)["confirmed-round"])


def test_same_round_reads_are_shared_and_a_confirmed_write_is_seen_at_once(
    localnet: LocalnetHandle,
) -> None:
    # refresh_s of an hour: only the confirmed-round of our own write can move the round on
    c = RoundCachedAlgod(localnet.token, localnet.algod_server, refresh_s=3600)
    sk, addr = localnet.new_account(5_000_000)
    _, other = localnet.new_account(0)
    try:
        first = c.account_info(addr)["amount"]
        sent = c.stats.requests
        for _ in range(20):
            assert c.account_info(addr)["amount"] == first
        assert c.stats.requests == sent  # 20 reads, no request
        assert c.stats.hits >= 20
        rnd = _pay(localnet, c, sk, addr, other, 1_000_000)
        # the wait saw confirmed-round: the next read is of that round, not the cached one
        after = c.account_info(addr)
        assert after["amount"] == first - 1_000_000 - 1_000
        assert after["round"] >= rnd
        assert c.account_info(other)["amount"] == 1_000_000
    finally:
        c.close()


def test_the_latest_round_is_reread_every_refresh(localnet: LocalnetHandle) -> None:
    c = RoundCachedAlgod(localnet.token, localnet.algod_server, refresh_s=0.0)
    stock = localnet.algod()
    sk, addr = localnet.new_account(5_000_000)
    try:
        before = c.account_info(addr)["amount"]
        _pay(localnet, stock, sk, addr, addr, 0)  # a block the cache's caller did not see
        assert c.account_info(addr)["amount"] == before - 1_000
    finally:
        c.close()


def test_concurrent_misses_make_one_request(localnet: LocalnetHandle) -> None:
    c = RoundCachedAlgod(localnet.token, localnet.algod_server, refresh_s=3600)
    _, addr = localnet.new_account(1_000_000)
    try:
        c.status()
        sent = c.stats.requests
        barrier = threading.Barrier(16)
        answers: list[int] = []

        def read() -> None:
            barrier.wait()
            answers.append(c.account_info(addr)["amount"])

        threads = [threading.Thread(target=read) for _ in range(16)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        assert answers == [1_000_000] * 16
        assert c.stats.requests - sent == 1  # one flight for all sixteen
    finally:
        c.close()


def test_callers_get_copies_and_errors_are_kept_only_when_404(localnet: LocalnetHandle) -> None:
    c = RoundCachedAlgod(localnet.token, localnet.algod_server, refresh_s=3600)
    try:
        st = c.status()
        st["last-round"] = -5  # one caller scribbling on its answer
        assert c.status()["last-round"] >= 0
        sent = c.stats.requests
        for _ in range(3):
            with pytest.raises(AlgodHTTPError) as err:
                c.application_info(10**12)  # no such app: a 404, the answer of this round
            assert err.value.code == 404
        assert c.stats.requests == sent + 1
        # a block not made yet is a 404 too, but blocks are kept only once they exist
        latest = int(c.status()["last-round"])
        with pytest.raises(AlgodHTTPError):
            c.block_info(latest + 50)
        with pytest.raises(AlgodHTTPError):
            c.block_info(latest + 50)
        assert c.stats.requests == sent + 3
        raw = c.block_info(latest, response_format="msgpack")
        assert c.block_info(latest, response_format="msgpack") == raw
        assert c.stats.requests == sent + 4
    finally:
        c.close()


def test_writes_pending_and_waits_always_go_to_the_node(localnet: LocalnetHandle) -> None:
    c = RoundCachedAlgod(localnet.token, localnet.algod_server, refresh_s=3600)
    sk, addr = localnet.new_account(5_000_000)
    try:
        sp = c.suggested_params()
        txn = transaction.PaymentTxn(addr, sp, addr, 0, note=b"once").sign(sk)
        sent = c.stats.requests
        txid = c.send_transaction(txn)
        assert c.stats.requests == sent + 1
        info = transaction.wait_for_confirmation(c, txid, 10)
        before = c.stats.requests
        assert c.pending_transaction_info(txid)["confirmed-round"] == info["confirmed-round"]
        assert c.pending_transaction_info(txid)["confirmed-round"] == info["confirmed-round"]
        assert c.stats.requests == before + 2
        with pytest.raises(AlgodHTTPError):
            c.send_transaction(txn)  # the same signed txn again: the node refuses it, uncached
    finally:
        c.close()


def test_the_clock_offset_is_kept_refresh_s_and_then_read_again(localnet: LocalnetHandle) -> None:
    import time

    # the offset is not moved here: the localnet is shared with tests running beside this one,
    # and a clock pushed ahead stays ahead (block timestamps never go back)
    c = RoundCachedAlgod(localnet.token, localnet.algod_server, refresh_s=0.5)
    path = "/devmode/blocks/offset"
    try:
        first = c.algod_request("GET", path)["offset"]
        sent = c.stats.requests
        for _ in range(10):
            assert c.algod_request("GET", path)["offset"] == first
        assert c.stats.requests == sent  # ten reads of every agent's clock, no request
        time.sleep(0.6)  # refresh_s is over: the node is asked again
        assert c.algod_request("GET", path)["offset"] == first
        assert c.stats.requests == sent + 1
        assert c.algod_request("GET", path)["offset"] == first
        assert c.stats.requests == sent + 1
    finally:
        c.close()


def test_a_block_is_decoded_once_for_every_follower_and_equals_a_plain_read(
    localnet: LocalnetHandle,
) -> None:
    """`fetch_block` through the fleet's client decodes each block once (the same dict for
    every agent's follower) and gives exactly what a plain client decodes."""
    from mob.localnet.blockindex import fetch_block

    c = RoundCachedAlgod(localnet.token, localnet.algod_server, refresh_s=3600)
    sk, addr = localnet.new_account(5_000_000)
    try:
        rnd = _pay(localnet, c, sk, addr, addr, 0)
        first = fetch_block(c, rnd)
        sent = c.stats.requests
        assert fetch_block(c, rnd) is first  # decoded once, shared
        assert c.stats.requests == sent
        assert first == fetch_block(localnet.algod(), rnd)  # what every other client reads
        assert any(stib["txn"]["snd"] for stib in first["txns"])
    finally:
        c.close()
