"""`mob demo` (foundation stage) runs end to end against a real localnet process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only"),
]  # the demo as a subprocess


def test_demo_prints_rounds_balances_and_app_state(tmp_path: Path) -> None:
    env = {**os.environ, "MOB_HOME": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-m", "mob.scripts.cli", "demo", "--foundation", "--json"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    result = json.loads(out.stdout)
    rounds = list(result["rounds"].values())
    assert rounds == sorted(rounds) and len(set(rounds)) == len(rounds)
    assert result["balances_microalgo"]["bob"] == 3_500_000
    # alice: 10 Algo - 2.5 Algo - 4 fees (payment, app create, two calls)
    assert result["balances_microalgo"]["alice"] == 10_000_000 - 2_500_000 - 4 * 1000
    assert result["app_global_state"] == {"count": 2, "last_caller": result["accounts"]["alice"]}
    assert "localnet stopped" in out.stderr
    # Every process it started is gone.
    assert not (tmp_path / "demo" / "localnet" / "localnet.pid").exists()
