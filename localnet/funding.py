"""The dispenser of a running localnet (or any funded key) paying an address."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

from algosdk import encoding, transaction
from algosdk.error import AlgodHTTPError
from algosdk.v2client.algod import AlgodClient

from mob.core.keys import load_key
from mob.localnet.accounts import genesis_accounts
from mob.localnet.errors import BadRequestError, NodeStateError, RejectedError
from mob.localnet.node import NodeConfig
from mob.localnet.process import read_status


def dispenser_key(data_dir: Path) -> str:
    """The dispenser's private key of the localnet in `data_dir` (derived from its seed)."""
    if not (data_dir / "node.json").exists():
        raise NodeStateError(f"no localnet in {data_dir} (start one with `mob localnet start`)")
    cfg = NodeConfig.load_or_create(data_dir)
    return genesis_accounts(cfg.seed, 1)[0].private_key


def fund_address(
    data_dir: Path, address: str, amount: int, key: Path | None = None
) -> dict[str, Any]:
    if not encoding.is_valid_address(address):
        raise BadRequestError(f"address: {address!r} is not a valid Algorand address")
    if amount <= 0:
        raise BadRequestError(f"amount: must be a positive number of µAlgo, got {amount}")
    st = read_status(data_dir)
    if not st.running:
        raise NodeStateError(
            f"no localnet runs in {data_dir} (start one with `mob localnet start`)"
        )
    sk = load_key(key).private_key if key else dispenser_key(data_dir)
    sender = encoding.encode_address(encoding.decode_address(_address_of(sk)))
    client = AlgodClient(st.token, st.algod_server)
    txn = transaction.PaymentTxn(sender, client.suggested_params(), address, amount)
    try:
        txid = client.send_transaction(txn.sign(sk))  # type: ignore[no-untyped-call]
        info = transaction.wait_for_confirmation(client, txid, 10)
    except AlgodHTTPError as exc:
        raise RejectedError(str(exc)) from None
    balance = cast(dict[str, Any], client.account_info(address))["amount"]
    return {
        "txid": txid,
        "round": info["confirmed-round"],
        "from": sender,
        "to": address,
        "amount": amount,
        "balance": balance,
    }


def _address_of(sk: str) -> str:
    from algosdk import account

    return str(account.address_from_private_key(sk))


def check_can_fund(data_dir: Path, amount: int) -> None:
    """Raise (naming the field) unless a localnet runs in `data_dir` and its dispenser holds
    `amount` µAlgo beyond its own minimum balance and the fee: asked before anything is
    created, so a refused top-up leaves nothing behind."""
    if not 0 < amount < 2**64:
        raise BadRequestError(f"fund: {amount} µAlgo is outside 1 .. 2^64 - 1")
    st = read_status(data_dir)
    if not st.running:
        raise NodeStateError(
            f"no localnet runs in {data_dir} (start one with `mob localnet start`)"
        )
    client = AlgodClient(st.token, st.algod_server)
    disp = _address_of(dispenser_key(data_dir))
    info = cast(dict[str, Any], client.account_info(disp))
    spendable = int(info["amount"]) - int(info.get("min-balance", 100_000)) - 1_000
    if amount > spendable:
        raise BadRequestError(
            f"fund: {amount:,} µAlgo is more than the dispenser can pay ({max(0, spendable):,})"
        )


def top_up(data_dir: Path, address: str, target: int) -> dict[str, Any]:
    """Pay `address` from the dispenser what it lacks to hold `target` µAlgo (nothing when it
    already does), so a set-up script can run again without paying twice."""
    st = read_status(data_dir)
    if not st.running:
        raise NodeStateError(
            f"no localnet runs in {data_dir} (start one with `mob localnet start`)"
        )
    client = AlgodClient(st.token, st.algod_server)
    balance = int(cast(dict[str, Any], client.account_info(address))["amount"])
    if balance >= target:
        return {"to": address, "amount": 0, "balance": balance}
    return fund_address(data_dir, address, target - balance)
