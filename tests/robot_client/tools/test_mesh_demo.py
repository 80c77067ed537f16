"""`mob demo --mesh` end to end (about 10 minutes with a 0.5 s Earth link; ~30 with the
thesis's 2.5 s): slow, so outside the CI run - `MOB_RUN_SLOW=1 pytest -m slow ...`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.simulation.emulation.conftest import needs_mesh


@pytest.mark.slow
@needs_mesh
def test_mesh_demo_shows_the_cutoff_the_hired_relay_and_the_blackout(
    tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    if "slow" not in (request.config.getoption("-m") or "") and not os.environ.get("MOB_RUN_SLOW"):
        pytest.skip("slow: run with -m slow or MOB_RUN_SLOW=1")
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "mob",
            "demo",
            "--mesh",
            "--earth-delay",
            "0.5",
            "--json",
            "--data-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    r = json.loads(p.stdout)
    kinds = [e.get("kind") for e in r["events"]]
    assert "blackout" in kinds and "cutoff" in kinds and "reconnect" in kinds
    assert any(e.get("kind") == "bp" and e.get("relay") for e in r["events"])
    assert [o["outcome"] for o in r["orders"]] == ["settled", "settled"]
    (relay,) = r["relay_orders"]
    assert relay["kind"] == "relay" and relay["outcome"] == "settled"
    assert r["names"][relay["winner"]] != r["names"][r["orders"][0]["winner"]]
    # the decision was the far robot's own daemon's, with the others' positions from Zenoh
    bp = next(e for e in r["events"] if e.get("kind") == "bp" and e.get("relay"))
    assert bp["host"] == relay["ordered_by"] == r["names"][r["orders"][0]["winner"]]
    assert relay["for_job"] == r["orders"][0]["job_id"]
    # its job over, the far robot drove back into reach (the relay is free to leave)
    assert any(e.get("kind") == "returned" and e["host"] == bp["host"] for e in r["events"])
    # then the market demo's plan over the mesh, and the far map resold (bought, not made)
    assert [o["outcome"] for o in r["market_orders"]] == ["settled"] * 5
    assert r["resale"]["outcome"] == "settled"
    assert r["resale"]["asset_id"] == r["resale"]["resold_asset"] == r["orders"][0]["asset_id"]
    reconnect = next(e for e in r["events"] if e.get("kind") == "reconnect")
    assert reconnect["hops"] >= 2
    assert all(Path(x).is_file() for x in r["pictures"]) and len(r["pictures"]) >= 3
    assert r["mesh_stats"]["relayed_flows"] > 0
