"""`mob deploy` against the session localnet (as an external ALGOD_SERVER) and its record."""

from __future__ import annotations

import json

import pytest
from algosdk import mnemonic
from typer.testing import CliRunner

from mob.contracts.clients.deploy import load_deployment
from mob.contracts.clients.template_client import TemplateClient
from mob.localnet.testing import LocalnetHandle


# a just-created Template has a 0 balance until the next group funds it (see test_job_code)
@pytest.mark.solvency_known("mbr_explained", "template_solvent")
def test_deploy_json_records_app(localnet: LocalnetHandle, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from mob.scripts.cli import app

    sk, _addr = localnet.new_account(20_000_000)
    key = tmp_path / "creator.key"
    key.write_text(mnemonic.from_private_key(sk) + "\n")
    record = tmp_path / "deployment.json"
    monkeypatch.setenv("ALGOD_SERVER", localnet.algod_server)
    monkeypatch.setenv("ALGOD_TOKEN", localnet.token)
    monkeypatch.setenv("MOB_DEPLOYMENT", str(record))
    res = CliRunner().invoke(app, ["deploy", "--key", str(key), "--json", "--step-bps", "250"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["app_id"] > 0 and out["app_address"]
    assert out["params"]["step_bps"] == 250
    dep = load_deployment(out["genesis_hash"])
    assert dep.app_id == out["app_id"]
    assert TemplateClient(localnet.algod(), dep.app_id).params().step_bps == 250


def test_deploy_bad_input_names_field(localnet: LocalnetHandle, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from mob.scripts.cli import app

    monkeypatch.setenv("ALGOD_SERVER", localnet.algod_server)
    monkeypatch.setenv("MOB_DEPLOYMENT", str(tmp_path / "d.json"))
    res = CliRunner().invoke(app, ["deploy", "--key", str(tmp_path / "missing.key")])
    assert res.exit_code == 2
    assert not (tmp_path / "d.json").exists()
    sk, _ = localnet.new_account(0)
    key = tmp_path / "k"
    key.write_text(mnemonic.from_private_key(sk))
    res = CliRunner().invoke(app, ["deploy", "--key", str(key), "--collateral-bps", "20000"])
    assert res.exit_code == 2 and "--collateral-bps" in res.output
