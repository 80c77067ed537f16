"""The kept-alive algod client answers like algosdk's own, error for error, over one
connection."""

from __future__ import annotations

import urllib.error

import pytest
from algosdk import transaction
from algosdk.error import AlgodHTTPError

from mob.localnet.testing import LocalnetHandle
from mob.robot_client.chain.keepalive import KeepAliveAlgodClient
from mob.robot_client.health.failure_policy import Service, classify


def test_same_answers_as_algosdk_and_one_connection(localnet: LocalnetHandle) -> None:
    stock = localnet.algod()
    kept = KeepAliveAlgodClient(localnet.token, localnet.algod_server)
    try:
        assert kept.genesis()["network"] == stock.genesis()["network"]
        sp = kept.suggested_params()
        assert sp.gh == stock.suggested_params().gh
        sk, addr = localnet.new_account(1_000_000)
        pay = transaction.PaymentTxn(addr, sp, addr, 0).sign(sk)
        txid = kept.send_transaction(pay)
        info = transaction.wait_for_confirmation(kept, txid, 10)
        assert info["confirmed-round"] > 0
        assert stock.pending_transaction_info(txid)["confirmed-round"] == info["confirmed-round"]
        raw = kept.algod_request(
            "GET",
            f"/blocks/{info['confirmed-round']}",
            params={"format": "msgpack"},
            response_format="msgpack",
        )
        assert isinstance(raw, bytes) and len(raw) > 0
        for _ in range(5):
            kept.status()
        assert kept._pool.opened == 1  # every request above on one kept-alive connection
        with pytest.raises(AlgodHTTPError) as exc:
            kept.account_info("NOT-AN-ADDRESS")
        with pytest.raises(AlgodHTTPError) as stock_exc:
            stock.account_info("NOT-AN-ADDRESS")
        assert exc.value.code == stock_exc.value.code == 400
        assert classify(exc.value) is None  # a refusal, not an outage
    finally:
        kept.close()


def test_an_unreachable_algod_is_an_outage() -> None:
    kept = KeepAliveAlgodClient("x" * 64, "http://127.0.0.1:9", timeout_s=2.0)
    try:
        with pytest.raises(urllib.error.URLError) as exc:
            kept.status()
        fault = classify(exc.value)
        assert fault is not None and fault.service == Service.ALGOD
    finally:
        kept.close()


def test_a_connection_the_server_closed_meanwhile_is_replaced_once() -> None:
    """A server may drop an idle kept-alive connection; the next request on it fails at once
    and goes again on a fresh connection. A server that never answers stays an outage."""
    import socket
    import threading

    served: list[int] = []
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def serve() -> None:
        while True:
            try:
                conn, _ = listener.accept()
            except OSError:
                return
            with conn:
                if conn.recv(65536):
                    served.append(1)
                    body = b'{"last-round": %d}' % len(served)
                    conn.sendall(
                        b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                        b"Content-Length: %d\r\n\r\n%s" % (len(body), body)
                    )
                # then close without saying so: the client kept the connection for reuse

    threading.Thread(target=serve, daemon=True).start()
    kept = KeepAliveAlgodClient("x" * 64, f"http://127.0.0.1:{port}", timeout_s=2.0)
    try:
        assert kept.status()["last-round"] == 1
        assert kept.status()["last-round"] == 2  # the first connection was gone: a second one
        assert kept._pool.opened == 2
    finally:
        kept.close()
        listener.close()
