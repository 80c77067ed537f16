"""Real third-party client code against the node: algokit-utils 2.4.0 (with a Beaker-built ARC-32
app), as an AlgoKit user would write it. Runs unchanged against AlgoKit LocalNet."""

# No `from __future__ import annotations`: PyTeal reads the ABI types from real annotations.
import secrets
from collections.abc import Iterator

import algokit_utils
import beaker
import pyteal as pt
import pytest
from algokit_utils import (
    ApplicationClient,
    ApplicationSpecification,
    EnsureBalanceParameters,
    OperationPerformed,
)
from algosdk import account
from algosdk.v2client.algod import AlgodClient

from mob.localnet.testing import LocalnetHandle

pytestmark = pytest.mark.conformance


def _hello_app(name: str) -> ApplicationSpecification:
    app = beaker.Application(name, state=None)

    @app.external(read_only=True)
    def hello(who: pt.abi.String, *, output: pt.abi.String) -> pt.Expr:
        return output.set(pt.Concat(pt.Bytes("Hello, "), who.get()))

    @app.external
    def add(a: pt.abi.Uint64, b: pt.abi.Uint64, *, output: pt.abi.Uint64) -> pt.Expr:
        return output.set(a.get() + b.get())

    return ApplicationSpecification.from_json(app.build().to_json())


@pytest.fixture
def algokit_env(localnet: LocalnetHandle, monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """AlgoKit's environment for this node (KMD_PORT is what algokit-utils reads for KMD)."""
    for key, value in localnet.env().items():
        monkeypatch.setenv(key, value)
    yield


def test_clients_from_algokit_env(algokit_env: None, localnet: LocalnetHandle) -> None:
    algod = algokit_utils.get_algod_client()
    assert algokit_utils.is_localnet(algod)
    kmd = algokit_utils.network_clients.get_kmd_client()
    assert "unencrypted-default-wallet" in [w["name"] for w in kmd.list_wallets()]
    indexer = algokit_utils.get_indexer_client()
    assert indexer.health()["round"] >= 0


def test_deploy_is_idempotent_and_calls_work(algokit_env: None, algod: AlgodClient) -> None:
    indexer = algokit_utils.get_indexer_client()
    creator = algokit_utils.get_localnet_default_account(algod)
    # A fresh creator per run, so the deploy lookup starts from nothing even on a reused node.
    owner = algokit_utils.get_account(algod, f"mob{secrets.token_hex(4)}", fund_with_algos=10)
    assert owner.address != creator.address
    spec = _hello_app("MobHello")

    first = ApplicationClient(algod, spec, creator=owner, indexer_client=indexer)
    deployed = first.deploy(version="1.0")
    assert deployed.action_taken == OperationPerformed.Create
    assert first.app_id > 0

    # A new client finds the app through the Indexer and does nothing.
    again = ApplicationClient(algod, spec, creator=owner, indexer_client=indexer)
    redeployed = again.deploy(version="1.0")
    assert redeployed.action_taken == OperationPerformed.Nothing
    assert again.app_id == first.app_id

    assert again.call("hello", who="mob").return_value == "Hello, mob"  # read-only: simulate
    result = again.call("add", a=2, b=40)
    assert result.return_value == 42 and result.confirmed_round


def test_ensure_funded_tops_up_an_unfunded_account(algokit_env: None, algod: AlgodClient) -> None:
    _, addr = account.generate_account()  # type: ignore[no-untyped-call]
    funder = algokit_utils.get_localnet_default_account(algod)
    algokit_utils.ensure_funded(
        algod,
        EnsureBalanceParameters(
            account_to_fund=addr, min_spending_balance_micro_algos=1, funding_source=funder
        ),
    )
    info = algod.account_info(addr)
    assert info["amount"] >= info["min-balance"] == 100_000
