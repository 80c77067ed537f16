"""KMD beside the embedded algod, driven by the SDK's own `KMDClient` (and algokit-utils).

The conformance-marked tests only use KMD's REST API, so they also run against AlgoKit
LocalNet's kmd (KMD_SERVER/KMD_PORT/KMD_TOKEN); the rest look at how keys are kept on disk.
"""

from __future__ import annotations

import base64
import json
import secrets
from collections.abc import Iterator

import pytest
from algosdk import account, encoding, mnemonic, transaction
from algosdk.error import KMDHTTPError
from algosdk.kmd import KMDClient
from algosdk.transaction import LogicSig, LogicSigTransaction, Multisig, MultisigTransaction
from algosdk.v2client.algod import AlgodClient

from mob.localnet.testing import LocalnetHandle
from tests.localnet.conftest import send


@pytest.fixture
def kmd(localnet: LocalnetHandle) -> KMDClient:
    if not localnet.kmd_server:
        pytest.skip("no KMD (set KMD_SERVER)")
    return localnet.kmd()


@pytest.fixture
def wallet(kmd: KMDClient) -> Iterator[tuple[str, str, str]]:
    """A fresh wallet: (id, password, handle)."""
    password = secrets.token_hex(8)
    w = kmd.create_wallet(f"test-{secrets.token_hex(6)}", password)
    handle = kmd.init_wallet_handle(w["id"], password)
    yield w["id"], password, handle
    try:
        kmd.release_wallet_handle(handle)
    except KMDHTTPError:
        pass


@pytest.mark.conformance
def test_versions_and_default_wallet_holds_funded_accounts(
    kmd: KMDClient, algod: AlgodClient
) -> None:
    assert "v1" in kmd.versions()
    default = next(w for w in kmd.list_wallets() if w["name"] == "unencrypted-default-wallet")
    assert default["driver_name"] == "sqlite"
    handle = kmd.init_wallet_handle(default["id"], "")
    keys = kmd.list_keys(handle)
    assert keys
    funded = [a for a in keys if algod.account_info(a)["amount"] > 1_000_000_000]
    assert funded
    sk = kmd.export_key(handle, "", funded[0])
    assert account.address_from_private_key(sk) == funded[0]  # type: ignore[no-untyped-call]
    assert kmd.release_wallet_handle(handle)


@pytest.mark.conformance
def test_wallet_lifecycle(kmd: KMDClient, wallet: tuple[str, str, str]) -> None:
    wid, password, handle = wallet
    info = kmd.get_wallet(handle)
    assert info["wallet"]["id"] == wid and 0 < info["expires_seconds"] <= 60
    renewed = kmd.renew_wallet_handle(handle)
    assert renewed["wallet"]["id"] == wid
    new_name = f"renamed-{secrets.token_hex(4)}"
    assert kmd.rename_wallet(wid, password, new_name)["name"] == new_name
    assert new_name in [w["name"] for w in kmd.list_wallets()]
    with pytest.raises(KMDHTTPError, match="same name"):
        kmd.create_wallet(new_name, "x")
    assert kmd.release_wallet_handle(handle)
    with pytest.raises(KMDHTTPError, match="handle does not exist"):
        kmd.get_wallet(handle)


@pytest.mark.conformance
def test_keys_generate_import_export_delete(kmd: KMDClient, wallet: tuple[str, str, str]) -> None:
    _, password, handle = wallet
    assert kmd.list_keys(handle) == []
    generated = kmd.generate_key(handle)
    sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
    assert kmd.import_key(handle, sk) == addr
    with pytest.raises(KMDHTTPError, match="key already exists"):
        kmd.import_key(handle, sk)
    assert sorted(kmd.list_keys(handle)) == sorted([generated, addr])
    assert kmd.export_key(handle, password, addr) == sk
    assert kmd.delete_key(handle, password, addr)
    assert kmd.list_keys(handle) == [generated]
    with pytest.raises(KMDHTTPError, match="key does not exist"):
        kmd.export_key(handle, password, addr)


@pytest.mark.conformance
def test_master_key_recreates_generated_keys(kmd: KMDClient, wallet: tuple[str, str, str]) -> None:
    _, password, handle = wallet
    keys = [kmd.generate_key(handle) for _ in range(3)]
    mdk = kmd.export_master_derivation_key(handle, password)
    copy = kmd.create_wallet(f"copy-{secrets.token_hex(6)}", "pw", master_deriv_key=mdk)
    h2 = kmd.init_wallet_handle(copy["id"], "pw")
    assert [kmd.generate_key(h2) for _ in range(3)] == keys


@pytest.mark.conformance
def test_wrong_password_and_bad_handle_get_kmd_errors(
    localnet: LocalnetHandle, kmd: KMDClient, wallet: tuple[str, str, str]
) -> None:
    wid, password, handle = wallet
    with pytest.raises(KMDHTTPError, match="wrong password"):
        kmd.init_wallet_handle(wid, password + "x")
    addr = kmd.generate_key(handle)
    with pytest.raises(KMDHTTPError, match="wrong password"):
        kmd.export_key(handle, password + "x", addr)
    with pytest.raises(KMDHTTPError, match="invalid token"):
        kmd.list_keys(handle[:-1] + ("0" if handle[-1] != "0" else "1"))
    with pytest.raises(KMDHTTPError, match="token parts"):
        kmd.list_keys("nonsense")
    with pytest.raises(KMDHTTPError, match="wallet not found"):
        kmd.init_wallet_handle("00" * 16, "")
    # The error body is kmd's envelope.
    import urllib.error
    import urllib.request

    req = urllib.request.Request(
        localnet.kmd_server + "/v1/wallet/init",
        data=json.dumps({"wallet_id": wid, "wallet_password": "nope"}).encode(),
        method="POST",
        headers={"X-KMD-API-Token": localnet.kmd_token},
    )
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(req, timeout=30)
    assert err.value.code == 401
    body = json.loads(err.value.read())
    assert body["error"] is True and "wrong password" in body["message"]
    bad = KMDClient("b" * 64, localnet.kmd_server)  # type: ignore[no-untyped-call]
    with pytest.raises(KMDHTTPError):
        bad.list_wallets()


@pytest.mark.conformance
def test_sign_transaction_and_program(
    kmd: KMDClient, wallet: tuple[str, str, str], algod: AlgodClient, localnet: LocalnetHandle
) -> None:
    _, password, handle = wallet
    addr = kmd.generate_key(handle)
    localnet.fund(addr, 1_000_000)
    txn = transaction.PaymentTxn(addr, algod.suggested_params(), addr, 0, note=b"kmd")
    signed = kmd.sign_transaction(handle, password, txn)
    assert send(algod, signed)["confirmed-round"] > 0
    # A delegated logic signature signed by KMD (POST /v1/program/sign).
    program = base64.b64decode(algod.compile("#pragma version 8\nint 1")["result"])
    import urllib.request

    req = urllib.request.Request(
        localnet.kmd_server + "/v1/program/sign",
        data=json.dumps(
            {
                "wallet_handle_token": handle,
                "wallet_password": password,
                "address": addr,
                "data": base64.b64encode(program).decode(),
            }
        ).encode(),
        method="POST",
        headers={"X-KMD-API-Token": localnet.kmd_token},
    )
    with urllib.request.urlopen(req, timeout=30) as resp:
        sig = json.loads(resp.read())["sig"]
    lsig = LogicSig(program)
    lsig.sig = sig
    pay = transaction.PaymentTxn(addr, algod.suggested_params(), addr, 0, note=b"lsig")
    assert send(algod, LogicSigTransaction(pay, lsig))["confirmed-round"] > 0


@pytest.mark.conformance
def test_multisig_import_and_sign(
    kmd: KMDClient, wallet: tuple[str, str, str], algod: AlgodClient, localnet: LocalnetHandle
) -> None:
    _, password, handle = wallet
    a, b = kmd.generate_key(handle), kmd.generate_key(handle)
    msig = Multisig(1, 2, [a, b])
    assert kmd.import_multisig(handle, msig) == msig.address()
    assert kmd.list_multisig(handle) == [msig.address()]
    exported = kmd.export_multisig(handle, msig.address())
    assert exported.address() == msig.address()
    localnet.fund(msig.address(), 1_000_000)
    txn = transaction.PaymentTxn(msig.address(), algod.suggested_params(), msig.address(), 0)
    mtx = MultisigTransaction(txn, msig)
    mtx = kmd.sign_multisig_transaction(handle, password, a, mtx)
    mtx = kmd.sign_multisig_transaction(handle, password, b, mtx)
    assert send(algod, mtx)["confirmed-round"] > 0
    assert kmd.delete_multisig(handle, password, msig.address())
    assert kmd.list_multisig(handle) == []


def test_keys_at_rest_are_sealed_under_the_password(
    localnet: LocalnetHandle, kmd: KMDClient, wallet: tuple[str, str, str]
) -> None:
    if not localnet.embedded or localnet.data_dir is None:
        pytest.skip("looks at the embedded node's data directory")
    wid, password, handle = wallet
    sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
    kmd.import_key(handle, sk)
    path = localnet.data_dir / "kmd" / "wallets" / f"{wid}.json"
    assert path.stat().st_mode & 0o777 == 0o600
    text = path.read_text()
    seed = base64.b64decode(sk)[:32]
    for secret in (sk, base64.b64encode(seed).decode(), seed.hex(), mnemonic.from_private_key(sk)):
        assert secret not in text
    assert addr not in text  # even which accounts a wallet holds is sealed
    stored = json.loads(text)
    assert stored["kdf"]["alg"] == "argon2id"
    assert len(base64.b64decode(stored["kdf"]["salt"])) == 16
    # The sealed box opens with the password only.
    from mob.localnet.kmd import KdfParams, WalletFile, _derive

    wf = WalletFile.model_validate(stored)
    import nacl.exceptions
    import nacl.secret

    box = base64.b64decode(wf.sealed)
    plain = json.loads(
        nacl.secret.SecretBox(_derive(password, KdfParams(**stored["kdf"]))).decrypt(box)
    )
    assert addr in plain["keys"]
    with pytest.raises(nacl.exceptions.CryptoError):
        nacl.secret.SecretBox(_derive(password + "x", wf.kdf)).decrypt(box)
    assert encoding.is_valid_address(addr)
