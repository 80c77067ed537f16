"""`mob ipfs|map|nft` commands end to end (IPFS_API, ALGOD_SERVER/ALGOD_TOKEN, MOB_KEY_FILE)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mob.core.keys import write_key
from mob.localnet.testing import LocalnetHandle
from mob.robot_client.ipfs.node import NodeStatus
from mob.scripts.cli import app

CELL = "8c754e649929dff"


@pytest.fixture
def env(
    tmp_path: Path, localnet: LocalnetHandle, ipfs_node: NodeStatus, monkeypatch: pytest.MonkeyPatch
) -> Path:
    sk, _ = localnet.new_account(3_000_000)
    key = write_key(tmp_path / "robot.mnemonic", sk)
    for k, v in {
        "IPFS_API": str(ipfs_node.api),
        "ALGOD_SERVER": localnet.algod_server,
        "ALGOD_TOKEN": localnet.token,
        "MOB_KEY_FILE": str(key),
        "MOB_HOME": str(tmp_path),
    }.items():
        monkeypatch.setenv(k, v)
    return tmp_path


def test_publish_show_verify(env: Path) -> None:
    r = CliRunner()
    out = r.invoke(
        app, ["map", "publish", "--cell", CELL, "--kind", "map", "--mpp", "0.1", "--json"]
    )
    assert out.exit_code == 0, out.output
    pub = json.loads(out.stdout)
    assert pub["asset_id"] > 0 and pub["metadata_cid"] and pub["map_cid"]
    again = json.loads(
        r.invoke(app, ["map", "publish", "--cell", CELL, "--mpp", "0.1", "--json"]).stdout
    )
    assert again["asset_id"] == pub["asset_id"] and again["reused"]
    shown = json.loads(r.invoke(app, ["nft", "show", str(pub["asset_id"]), "--json"]).stdout)
    assert shown["metadata"]["properties"]["cell"] == CELL
    spec = env / "spec.json"
    spec.write_text(json.dumps({"cell": CELL, "kind": "map", "metres_per_pixel": 0.1}))
    ver = r.invoke(app, ["nft", "verify", str(pub["asset_id"]), "--spec", str(spec), "--json"])
    assert ver.exit_code == 0, ver.output
    assert json.loads(ver.stdout)["ok"] is True
    walk = r.invoke(app, ["nft", "verify", str(pub["asset_id"]), "--blocks", "--json"])
    assert walk.exit_code == 0 and json.loads(walk.stdout)["ok"] is True
    spec.write_text(json.dumps({"cell": "8c754e649929bff"}))
    bad = r.invoke(app, ["nft", "verify", str(pub["asset_id"]), "--spec", str(spec), "--json"])
    assert bad.exit_code == 1 and json.loads(bad.stdout)["failed"] == ["spec.cell"]


def test_ipfs_status_and_bad_input(env: Path, ipfs_node: NodeStatus) -> None:
    r = CliRunner()
    st = json.loads(
        r.invoke(app, ["ipfs", "status", "--data-dir", ipfs_node.data_dir, "--json"]).stdout
    )
    assert st["running"] and st["api"] == ipfs_node.api and st["peer_id"] == ipfs_node.peer_id
    out = r.invoke(app, ["map", "publish", "--cell", "nonsense", "--json"])
    assert out.exit_code == 2 and "cell" in out.output
    out = r.invoke(app, ["nft", "verify", "0", "--json"])
    assert out.exit_code == 1 and json.loads(out.stdout)["failed"] == ["asset.exists"]
    (env / "k").write_text("only three words")
    out = r.invoke(app, ["map", "publish", "--cell", CELL, "--key", str(env / "k"), "--json"])
    assert out.exit_code == 2 and "25-word" in out.output


def test_map_build_writes_files(tmp_path: Path) -> None:
    out = CliRunner().invoke(
        app, ["map", "build", "--cell", CELL, "--mpp", "0.1", "-o", str(tmp_path), "--json"]
    )
    assert out.exit_code == 0, out.output
    files = json.loads(out.stdout)["files"]
    assert {Path(f["path"]).name for f in files.values()} == {
        f"{CELL}-elevation.png",
        f"{CELL}-elevation.json",
        f"{CELL}-elevation-preview.png",
    }
