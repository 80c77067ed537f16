"""Behaviour of the embedded node itself: persistence, crash safety, isolation, bad input,
batching mode and the process commands. These run only against the embedded localnet."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest
from algosdk import account, transaction
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient

from mob.localnet import process
from mob.localnet.accounts import genesis_accounts
from mob.localnet.phases import parse_prometheus
from mob.localnet.testing import embedded

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only"),
]  # localnet processes and the CLI


def _pay(client: AlgodClient, sk: str, sender: str, to: str, amount: int, note: bytes = b"") -> str:
    txn = transaction.PaymentTxn(sender, client.suggested_params(), to, amount, note=note)
    return str(client.send_transaction(txn.sign(sk)))


def test_state_survives_restart(tmp_path: Path) -> None:
    _, target = account.generate_account()
    with embedded(tmp_path) as h:
        client = h.algod()
        txid = _pay(client, h.dispenser_key, h.dispenser_address, target, 2_500_000)
        confirmed = transaction.wait_for_confirmation(client, txid, 5)["confirmed-round"]
        last = client.status()["last-round"]
    with embedded(tmp_path) as h:
        client = h.algod()
        assert client.status()["last-round"] == last
        assert client.account_info(target)["amount"] == 2_500_000
        assert client.pending_transaction_info(txid)["confirmed-round"] == confirmed
        # And the chain goes on from there.
        _pay(client, h.dispenser_key, h.dispenser_address, target, 1)
        assert client.status()["last-round"] > last


def test_kill9_during_blocks_leaves_a_consistent_ledger(tmp_path: Path) -> None:
    """Kill the node process at random moments while it writes blocks; every restart must come
    up, and the ledger must hold exactly the payments it confirmed (plus possibly the one in
    flight), never a half-applied one."""
    rng = random.Random(1234)
    _, target = account.generate_account()
    disp = genesis_accounts("mob-localnet", 1)[0]
    confirmed: list[str] = []
    base = 1_000_000
    for cycle in range(4):
        st = process.start(tmp_path, port=0)
        client = AlgodClient(st.token, st.algod_server)
        if cycle == 0:
            transaction.wait_for_confirmation(
                client, _pay(client, disp.private_key, disp.address, target, base), 5
            )
        stop_at = time.monotonic() + rng.uniform(0.3, 1.2)

        def killer(pid: int, at: float) -> None:
            time.sleep(max(0.0, at - time.monotonic()))
            os.kill(pid, signal.SIGKILL)

        assert st.pid is not None
        t = threading.Thread(target=killer, args=(st.pid, stop_at))
        t.start()
        while True:
            try:
                txid = _pay(client, disp.private_key, disp.address, target, 1000, os.urandom(8))
            except Exception:
                break
            confirmed.append(txid)
        t.join()
        while process.read_status(tmp_path).running:
            time.sleep(0.05)
    st = process.start(tmp_path, port=0)
    try:
        client = AlgodClient(st.token, st.algod_server)
        amount = client.account_info(target)["amount"] - base
        for txid in confirmed:
            assert client.pending_transaction_info(txid)["confirmed-round"] > 0
        # At most one payment per crash was in flight when its sender lost the connection.
        assert len(confirmed) * 1000 <= amount <= (len(confirmed) + 4) * 1000
        assert amount % 1000 == 0
        _pay(client, disp.private_key, disp.address, target, 1000)
        assert client.account_info(target)["amount"] == base + amount + 1000
    finally:
        process.stop(tmp_path)


def test_two_localnets_never_share_state(tmp_path: Path) -> None:
    _, target = account.generate_account()
    with embedded(tmp_path / "a") as a, embedded(tmp_path / "b") as b:
        ca, cb = a.algod(), b.algod()
        _pay(ca, a.dispenser_key, a.dispenser_address, target, 3_000_000)
        assert ca.account_info(target)["amount"] == 3_000_000
        assert cb.account_info(target)["amount"] == 0
        _pay(cb, b.dispenser_key, b.dispenser_address, target, 1_000_000)
        assert ca.account_info(target)["amount"] == 3_000_000
        assert cb.account_info(target)["amount"] == 1_000_000


def _raw(
    url: str, token: str, path: str, method: str = "GET", body: bytes | None = None
) -> tuple[int, dict]:  # type: ignore[type-arg]
    req = urllib.request.Request(url + path, data=body, method=method)
    req.add_header("X-Algo-API-Token", token)
    try:
        with urllib.request.urlopen(req, timeout=10) as resp:
            return resp.status, json.loads(resp.read() or b"{}")
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read() or b"{}")


@pytest.mark.parametrize(
    ("method", "path", "body", "code", "fragment"),
    [
        ("POST", "/v2/transactions", b"\xc1\xc1\xc1", 400, "malformed msgpack"),
        ("POST", "/v2/transactions", b"", 400, "empty request body"),
        ("POST", "/v2/transactions", b"\x81\xa1a\x01", 400, "not a signed transaction"),
        ("GET", "/v2/nope", None, 404, "Not Found"),
        ("GET", "/v2/applications/999999", None, 404, "application does not exist"),
        ("GET", "/v2/assets/999999", None, 404, "asset does not exist"),
        ("GET", "/v2/applications/abc", None, 400, "unsigned integer"),
        ("GET", "/v2/accounts/NOTANADDRESS", None, 400, "address"),
        ("GET", "/v2/blocks/99999999", None, 404, "failed to retrieve information from the ledger"),
        ("POST", "/v2/teal/compile", b"#pragma version 8\nnot_an_op\n", 400, ""),
        ("DELETE", "/v2/status", None, 405, "Method"),
    ],
)
def test_bad_input_gets_algod_style_errors_and_server_stays_up(
    localnet,
    method: str,
    path: str,
    body: bytes | None,
    code: int,
    fragment: str,  # type: ignore[no-untyped-def]
) -> None:
    status, payload = _raw(localnet.algod_server, localnet.token, path, method, body)
    assert status == code
    assert fragment in payload.get("message", "")
    assert localnet.algod().status()["last-round"] > 0


def test_oversized_body_refused(localnet) -> None:  # type: ignore[no-untyped-def]
    status, _payload = _raw(
        localnet.algod_server,
        localnet.token,
        "/v2/transactions",
        "POST",
        b"\x00" * (6 * 1024 * 1024),
    )
    assert status == 413
    assert localnet.algod().status()["last-round"] > 0


def test_batching_mode_shares_blocks_and_isolates_a_failing_group(tmp_path: Path) -> None:
    with embedded(tmp_path, block_interval_s=0.3) as h:
        client = h.algod()
        senders = [account.generate_account() for _ in range(6)]
        for _sk, addr in senders:
            h.fund(addr, 1_000_000)
        _, target = account.generate_account()
        results: dict[int, object] = {}

        def send(i: int) -> None:
            sk, addr = senders[i]
            amount = 5_000_000 if i == 3 else 200_000  # sender 3 cannot pay: overspend
            try:
                results[i] = _pay(client, sk, addr, target, amount)
            except AlgodHTTPError as exc:
                results[i] = exc

        threads = [threading.Thread(target=send, args=(i,)) for i in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert isinstance(results[3], AlgodHTTPError) and "overspend" in str(results[3])
        rounds = {
            client.pending_transaction_info(str(results[i]))["confirmed-round"]
            for i in range(6)
            if i != 3
        }
        assert len(rounds) < 5  # concurrent groups shared blocks
        assert client.account_info(target)["amount"] == 5 * 200_000
        # the refused group cost an evaluator run of its own, and /metrics says so
        raw = client.algod_request("GET", "/metrics", response_format="text")
        phases = parse_prometheus(raw.decode())
        assert phases["rejected"][0] >= 1 and phases["rejected"][1] > 0
        assert phases["evaluate"][0] >= len(rounds) + phases["rejected"][0]


def test_batching_mode_answers_a_refused_group_once_its_batch_is_in_a_block(
    tmp_path: Path,
) -> None:
    """Two payments that overspend together share a batch: the second is refused because the
    first got there first. Its sender's very next read must show the first payment (the
    refusal is answered after the batch's block), not the state the refusal contradicts."""
    with embedded(tmp_path, block_interval_s=1.0) as h:
        client = h.algod()
        sk, addr = account.generate_account()
        h.fund(addr, 1_000_000)
        _, target = account.generate_account()
        _pay(client, h.dispenser_key, h.dispenser_address, target, 100_000)  # opens a block
        seen: dict[str, object] = {}

        def send(note: bytes) -> None:
            try:
                _pay(client, sk, addr, target, 600_000, note)
                seen[note.decode()] = "confirmed"
            except AlgodHTTPError as exc:
                # the first thing the refused sender does: read what beat it
                seen[note.decode()] = (str(exc), client.account_info(target)["amount"])

        threads = [threading.Thread(target=send, args=(n,)) for n in (b"a", b"b")]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        refused = [v for v in seen.values() if v != "confirmed"]
        assert len(refused) == 1 and len(seen) == 2, seen
        error, amount = refused[0]  # type: ignore[misc]
        assert "overspend" in str(error)
        assert amount == 100_000 + 600_000


def test_batching_mode_stamps_a_block_with_the_time_its_batch_started(tmp_path: Path) -> None:
    """A batch whose evaluation takes long (here a 3 s wait before the real evaluator; at 100
    robots, refusals' reruns) is stamped when it was proposed, as an Algorand proposer
    stamps the block it assembles: the groups queued behind it are judged against the
    clock of their own batch, not pushed past their deadlines by this one's reruns."""
    import base64

    from algosdk import encoding

    from mob.localnet.node import LocalnetNode

    node = LocalnetNode(tmp_path, block_interval_s=0.2)
    real_eval = node.evaluator.eval

    def slow_eval(stxns: list[bytes]) -> object:
        if stxns:
            time.sleep(3.0)
        return real_eval(stxns)

    node.evaluator.eval = slow_eval  # type: ignore[method-assign, assignment]
    try:
        d = node.dispenser
        sp = node._suggested_params()
        txn = transaction.PaymentTxn(d.address, sp, d.address, 0, note=b"slow")
        body = base64.b64decode(encoding.msgpack_encode(txn.sign(d.private_key)))  # type: ignore[no-untyped-call]
        before = node._now()
        node.submit(body)
        after = node._now()
        ts = node.latest_timestamp()
        assert after - before >= 3
        assert before <= ts <= before + 1  # the batch's start, not its end
    finally:
        node.close()


def test_batching_mode_a_group_resent_while_queued_joins_its_first_copy(tmp_path: Path) -> None:
    """A client whose POST timed out sends the same bytes again; in batching mode both copies
    would otherwise share one block and the second be refused at the cost of an evaluator run."""
    with embedded(tmp_path, block_interval_s=1.0) as h:
        client = h.algod()
        sk, addr = account.generate_account()
        h.fund(addr, 1_000_000)
        _, target = account.generate_account()
        signed = transaction.PaymentTxn(addr, client.suggested_params(), target, 200_000).sign(sk)
        before = parse_prometheus(
            client.algod_request("GET", "/metrics", response_format="text").decode()
        )
        answers: list[object] = []

        def send() -> None:
            try:
                answers.append(client.send_transaction(signed))
            except AlgodHTTPError as exc:
                answers.append(exc)

        threads = [threading.Thread(target=send) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        after = parse_prometheus(
            client.algod_request("GET", "/metrics", response_format="text").decode()
        )
        assert answers == [signed.get_txid()] * 4, answers  # every copy answered as the first
        assert after["rejected"][0] == before["rejected"][0]  # no copy cost a refused run
        assert client.account_info(target)["amount"] == 200_000  # paid once
        # once committed, the same bytes are refused as algod refuses them
        with pytest.raises(AlgodHTTPError, match="already in ledger"):
            client.send_transaction(signed)


def test_cli_start_status_stop(tmp_path: Path) -> None:
    env = {**os.environ, "MOB_HOME": str(tmp_path)}
    mob = [sys.executable, "-m", "mob.scripts.cli"]
    out = subprocess.run(
        [*mob, "localnet", "start", "--port", "0", "--json"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    started = json.loads(out.stdout)
    try:
        out = subprocess.run(
            [*mob, "localnet", "status", "--json"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        st = json.loads(out.stdout)
        for key in ("algod_server", "kmd_server", "indexer_server", "token", "round", "pid"):
            assert st[key]
        # --port 0 puts KMD and the indexer on free ports too, never on AlgoKit's 4002/8980.
        assert st["kmd_port"] not in (4002, None) and st["indexer_port"] not in (8980, None)
        out = subprocess.run(
            [*mob, "localnet", "env"], env=env, capture_output=True, text=True, check=True
        )
        exported = dict(
            line.removeprefix("export ").split("=", 1) for line in out.stdout.splitlines()
        )
        assert exported["KMD_PORT"] == str(st["kmd_port"])
        assert exported["INDEXER_TOKEN"] == exported["ALGOD_TOKEN"] == st["token"]
        assert st["pid"] == started["pid"] and st["round"] >= 1
        assert st["data_dir"] == str(tmp_path / "localnet")
        _, addr = account.generate_account()
        out = subprocess.run(
            [*mob, "localnet", "fund", addr, "0.123456", "--json"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        assert json.loads(out.stdout)["balance"] == 123456
        out = subprocess.run(
            [*mob, "localnet", "reset", "--yes", "--json"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        after = json.loads(out.stdout)
        assert after["running"] is True and after["round"] == 1  # a fresh ledger, restarted
        out = subprocess.run(
            [*mob, "localnet", "fund", addr, "1", "--json"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        assert json.loads(out.stdout)["balance"] == 1000000  # the old balance is gone
        bad = subprocess.run(
            [*mob, "localnet", "fund", "nope", "1"], env=env, capture_output=True, text=True
        )
        assert bad.returncode == 2 and "address" in bad.stderr
        # a key file for a new owner, funded; a second run keeps the file (never overwrites)
        key = tmp_path / "owner.key"
        made = [
            json.loads(
                subprocess.run(
                    [*mob, "localnet", "account", str(key), "--fund", "0.25", "--json"],  # Algo
                    env=env,
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout
            )
            for _ in range(2)
        ]
        assert made[0]["created"] is True and made[1]["created"] is False
        assert made[0]["address"] == made[1]["address"]
        assert oct(key.stat().st_mode & 0o777) == "0o600"
        # --fund tops up: the second run paid nothing
        assert (made[0]["funded"], made[1]["funded"]) == (250000, 0)
        assert made[1]["balance"] == 250000
        # more than the dispenser holds, or beyond uint64: refused before the key is written
        for huge in ("9" * 13, "9" * 19, str(2**64), "9" * 30, "1e400", "0.0000001"):
            other = tmp_path / f"huge-{len(huge)}.key"
            bad = subprocess.run(
                [*mob, "localnet", "account", str(other), "--fund", huge],
                env=env,
                capture_output=True,
                text=True,
            )
            assert bad.returncode == 2, bad.stderr
            assert "--fund" in bad.stderr and "Traceback" not in bad.stderr
            assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr
            assert not other.exists()
    finally:
        subprocess.run(
            [*mob, "localnet", "stop", "--json"], env=env, capture_output=True, check=True
        )
    out = subprocess.run(
        [*mob, "localnet", "status", "--json"], env=env, capture_output=True, text=True, check=True
    )
    assert json.loads(out.stdout)["running"] is False


def test_simulate_under_concurrent_reads_and_writes_keeps_the_ledger_sound(localnet) -> None:  # type: ignore[no-untyped-def]
    """Simulations copy the ledger while other threads read it and blocks are written."""
    from algosdk.v2client import models

    client = localnet.algod()
    sk, a = localnet.new_account(5_000_000)
    _, b = account.generate_account()
    errors: list[BaseException] = []
    stop = time.monotonic() + 4

    def reader() -> None:
        while time.monotonic() < stop:
            try:
                client.status()
                client.account_info(a)
            except BaseException as exc:  # pragma: no cover - reported below
                errors.append(exc)

    def simulator() -> None:
        txn = transaction.PaymentTxn(a, client.suggested_params(), b, 100_001)
        req = models.SimulateRequest(
            txn_groups=[
                models.SimulateRequestTransactionGroup(
                    txns=[transaction.SignedTransaction(txn, None)]
                )
            ],
            allow_empty_signatures=True,
        )
        while time.monotonic() < stop:
            try:
                res = client.simulate_transactions(req)
                assert "failure-message" not in res["txn-groups"][0], res
            except BaseException as exc:
                errors.append(exc)

    threads = [threading.Thread(target=reader) for _ in range(3)] + [
        threading.Thread(target=simulator)
    ]
    for t in threads:
        t.start()
    paid = 0
    while time.monotonic() < stop:
        txid = _pay(client, sk, a, b, 100_000, os.urandom(4))
        transaction.wait_for_confirmation(client, txid, 5)
        paid += 100_000
    for t in threads:
        t.join()
    assert not errors, errors[:3]
    assert client.account_info(b)["amount"] == paid


def test_the_evaluator_no_longer_scans_for_asset_creators(tmp_path: Path) -> None:
    """The binary's driver looked up every index up to the txn counter after each block to
    report asset creators (evaluator._CREATOR_SCAN): blocks grew slower with every transaction
    ever made. Patched, a block reports only the accounts its transactions name, whatever the
    counter; the node probes the creators itself (test_conformance's manager test)."""
    import base64

    from algosdk import encoding

    from mob.localnet.evaluator import _CREATOR_SCAN, GENESIS_HASH, GENESIS_ID, Evaluator

    sk, creator = account.generate_account()
    ev = Evaluator(tmp_path)
    ev.init(1_700_000_000, [(encoding.decode_address(creator), 10**12)])
    binary = ev.install_binary().read_bytes()
    assert _CREATOR_SCAN not in binary
    sp = transaction.SuggestedParams(
        fee=1000,
        first=ev.latest_round(),
        last=ev.latest_round() + 1000,
        gh=base64.b64encode(GENESIS_HASH).decode(),
        gen=GENESIS_ID,
        flat_fee=True,
    )
    create = transaction.AssetConfigTxn(
        creator, sp, total=1, decimals=0, default_frozen=False, unit_name="A", asset_name="a",
        strict_empty_address_check=False,
    )  # fmt: skip
    made = ev.eval([base64.b64decode(encoding.msgpack_encode(create.sign(sk)))])
    assert encoding.decode_address(creator) in made.accounts
    # A counter far beyond any real one: the scan would take seconds and report the creator.
    ev._patch_header(ev.latest_round(), {"tc": 200_000})
    empty = ev.eval([])
    assert empty.accounts == {}
    assert int(ev.header(ev.latest_round())["tc"]) == 200_000


def test_deferred_submission_validates_at_once_and_answers_with_its_block(tmp_path: Path) -> None:
    from mob.localnet.errors import BadRequestError, NodeStateError, RejectedError
    from mob.localnet.node import LocalnetNode

    dev = LocalnetNode(tmp_path / "dev")
    with pytest.raises(NodeStateError, match="batching mode"):
        dev.submit_deferred(b"\x80")
    dev.close()
    node = LocalnetNode(tmp_path / "batch", block_interval_s=0.2)
    try:
        with pytest.raises(BadRequestError, match="malformed msgpack"):
            node.submit_deferred(b"\xc1")  # refused before anything is queued
        rnd = node.latest_round()
        polled = node.block_after(rnd)
        assert not polled.done() and node.block_after(rnd - 1).result(0) == rnd
        sp = node._suggested_params()
        _, target = account.generate_account()
        stxn = transaction.PaymentTxn(node.dispenser.address, sp, target, 200_000).sign(
            node.dispenser.private_key
        )
        import base64

        from algosdk import encoding

        body = base64.b64decode(encoding.msgpack_encode(stxn))
        fut = node.submit_deferred(body)
        assert fut.result(10) == stxn.get_txid()
        assert polled.result(10) > rnd and node.latest_round() > rnd
        with pytest.raises(RejectedError, match="already in ledger"):  # at once, as algod's pool
            node.submit_deferred(body)
    finally:
        node.close()
