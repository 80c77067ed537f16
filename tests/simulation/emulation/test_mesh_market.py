"""The market over the emulated mesh: a robot daemon on its own host loses its radio link to
the lander right after its first bid, across the award and the funding, and regains it; from
its journal it carries on, delivers and is paid, every transaction once."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from mob.simulation.emulation.emulator import Mesh
from mob.simulation.emulation.scenario import HostSpec, MeshScenario, TerrainSpec, WifiSpec
from tests.simulation.emulation.conftest import needs_mesh

pytestmark = needs_mesh


def test_a_robot_cut_off_mid_auction_delivers_once_when_its_link_returns(tmp_path: Path) -> None:
    scn = MeshScenario(
        name="link-loss",
        hosts=[HostSpec(name="lander", role="lander"), HostSpec(name="r1", x=40.0, y=0.0)],
        terrain=TerrainSpec(kind="flat", size_m=600.0),
        wifi=WifiSpec(pcap=False),
        earth=None,
    )
    mesh = Mesh(tmp_path / "mesh")
    mesh.up(scn)
    out = tmp_path / "result.json"
    try:
        p = subprocess.run(
            mesh.exec_argv(
                "lander",
                [
                    sys.executable,
                    "-m",
                    "mob.robot_client.tools.mesh_market",
                    "link-loss",
                    str(mesh.run_dir),
                    str(out),
                    "--cut-s",
                    "20",
                ],
            ),
            capture_output=True,
            text=True,
            timeout=400,
        )
        assert p.returncode == 0, p.stderr[-3000:]
        links = mesh.status()["mesh"]["links"]
    finally:
        mesh.down()
    r = json.loads(out.read_text())
    t = r["timeline_s"]
    # the cut came right after the first bid; the award and the funding happened while the
    # robot could not hear the chain, and it delivered only once its link was back
    assert t["cut"] <= t["awarded"] <= t["funded"] < t["restored"] < t["delivered"]
    assert r["outcome"] == "settled" and r["winner_is_robot"] and r["verify_ok"]
    facts = r["journal"]
    assert facts["duplicate_txids"] == [] and facts["pending"] == []
    assert facts["confirmed"].get("deliver") == 1
    assert all(not ln.get("cut") for ln in links)  # restored, back to the radio model
