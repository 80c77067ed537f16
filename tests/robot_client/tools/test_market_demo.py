"""`mob demo` (the market demo) runs end to end in a subprocess and stops everything it started;
plus the input checks of the robot / order CLIs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from mob.robot_client.customer.order import OrderRequest
from mob.robot_client.errors import DaemonError
from mob.robot_client.robot.config import parse_latlon
from mob.robot_client.tools.market_demo import (
    DemoOptions,
    repeatable_view,
    robot_starts,
    task_plan,
)
from mob.scripts.cli import app

pytestmark = pytest.mark.integration  # the demo as a subprocess

embedded_only = pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded only")


SMALL = ["--robots", "3", "--tasks", "2", "--seed", "7"]
#: The first small run's summary, for the second run to compare with (same module, same worker).
_FIRST: dict[str, Any] = {}


def _demo(home: Path, *args: str) -> tuple[subprocess.CompletedProcess[str], dict[str, Any]]:
    env = {**os.environ, "MOB_HOME": str(home)}
    out = subprocess.run(
        [sys.executable, "-m", "mob.scripts.cli", "demo", *args, "--json"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out, json.loads(out.stdout)


@embedded_only
def test_market_demo_small_runs_and_cleans_up(tmp_path: Path) -> None:
    out, result = _demo(tmp_path, *SMALL, "--moves")
    _FIRST.update(result)
    _check_moves(result["moves"])
    assert result["auction"] == "once" and result["orders"] == "sequential"
    assert result["repeatable"] is True and result["seed"] == 7
    assert [j["outcome"] for j in result["jobs"]] == ["settled"] * 3
    assert all(j["verified"] for j in result["jobs"])
    made, bought = result["jobs"][:2], result["jobs"][2]
    assert all(j["distance_m"] > 0 and j["mode"] == "make" for j in made)
    # make or buy: the third order is of a cell already mapped, whose map is listed for
    # less than driving there costs - the winner buys that NFT and delivers it again
    assert bought["mode"] == "buy" and bought["distance_m"] == 0
    assert bought["asset"] in {j["asset"] for j in made}
    assert result["nfts_minted"] == 2
    rs = result["resale"]
    assert rs["delivered_same_nft"] and rs["outcome"] == "settled" and rs["bought_by"]
    assert rs["commission_algo"] == pytest.approx(rs["list_price_algo"] * 0.05)
    winners = {j["winner"] for j in result["jobs"]}
    assert winners <= {"a200_0001", "j100_0002", "j100_0003"}
    money = result["money"]
    if "audit_balanced" in money:  # the audit index balances every µAlgo, fees included
        assert money["audit_balanced"] is True and money["audit_total_net_microalgo"] == 0
    # what the client paid the robots received (minus the robots' own fees and MBRs)
    assert money["client_net_algo"] < 0 < money["robots_net_algo"] <= -money["client_net_algo"]
    for step in (
        "robot daemons stopped",
        "Zenoh router stopped",
        "IPFS node stopped",
        "localnet stopped",
    ):
        assert step in out.stderr
    root = tmp_path / "demo" / "market"
    assert not (root / "localnet" / "localnet.pid").exists()
    for d in (root / "robots").iterdir():
        pid = json.loads((d / "status.json").read_text())["pid"]
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def _check_moves(moves: dict[str, Any]) -> None:
    """`--moves`: one re-auctioned job and one region order finished as a mosaic."""
    ra = moves["reauction"]
    first, second = ra["attempts"]
    # the seventh robot was the nearest, won, died once funded and was liquidated
    assert (first["winner"], first["outcome"]) == ("lost_robot", "liquidated")
    assert first["collateral_received_algo"] > 0 and ra["lost_robot_exit"] is not None
    # the re-auction refused it on chain and another robot delivered
    assert ra["excluded"] == ["lost_robot"]
    assert second["outcome"] == ra["outcome"] == "settled" and ra["verified"]
    assert second["winner"] not in ("lost_robot", "-") and second["job"] > first["job"]
    rg = moves["region"]
    assert [c["fate"] for c in rg["cells"]] == ["settled", "settled"]
    assert all(c["winner"] and c["asset"] for c in rg["cells"]) and rg["missing_cells"] == []
    m = rg["mosaic"]
    assert m is not None and m["sources"] == 2 and m["gap_pixels"] == 0
    assert Path(m["files"]["geotiff"]).is_file() and m["cids"]["geotiff"]


@embedded_only
def test_market_demo_is_the_same_for_the_same_seed(tmp_path: Path) -> None:
    """Algorithm 1's single bids and one order after another: a second run of the seed gives
    the same winners, prices, offers, distances, NFT ids and earnings (what depends on which
    bid reached the chain first - bids on chain, fees - is outside `repeatable_view`)."""
    if not _FIRST:
        _, first = _demo(tmp_path / "a", *SMALL, "--moves")
    else:
        first = dict(_FIRST)
    _, again = _demo(tmp_path / "b", *SMALL, "--moves")
    assert repeatable_view(again) == repeatable_view(first)
    # every robot priced every job under the reserve, and each job had several offers
    assert all(j["offers"] >= 2 for j in again["jobs"])


def test_demo_plan_is_seeded_and_near_the_lander() -> None:
    opts = DemoOptions(seed=3)
    assert task_plan(opts) == task_plan(DemoOptions(seed=3))
    assert task_plan(opts) != task_plan(DemoOptions(seed=4))
    kinds = [k.value for k, _ in task_plan(opts)]
    assert kinds == ["map", "image", "map", "image", "map"]
    starts = robot_starts(opts, 6)
    assert len(set(starts)) == 6
    assert all(abs(lat - opts.lander[0]) < 0.002 for lat, _ in starts)


def test_bad_inputs_name_the_field() -> None:
    with pytest.raises(DaemonError, match="start"):
        parse_latlon("12;3")
    with pytest.raises(DaemonError, match="outside"):
        parse_latlon("95,0")
    with pytest.raises(ValueError, match="valid H3"):
        OrderRequest.model_validate({"cell": "nothex", "reserve_microalgo": 1})
    with pytest.raises(ValueError, match="task kind"):
        OrderRequest.model_validate(
            {"kind": "dance", "cell": "8cc0d5312b2e5ff", "reserve_microalgo": 1}
        )
    runner = CliRunner()
    r = runner.invoke(app, ["order", "run", "--reserve", "1"])
    assert r.exit_code == 2 and "exactly one of --cell" in r.output
    r = runner.invoke(app, ["robot", "run", "--datasheet", "nope", "--key", "/nonexistent.key"])
    assert r.exit_code == 2 and "unknown datasheet 'nope'" in r.output
    r = runner.invoke(app, ["robot", "status", "--state-dir", "/nonexistent/robot", "--json"])
    assert r.exit_code == 2 and "status.json" in r.output


def test_seeded_demo_accounts_repeat_with_the_seed_and_sign() -> None:
    from algosdk import account, encoding
    from algosdk.transaction import PaymentTxn, SuggestedParams

    from mob.robot_client.tools.market_demo import seeded_account

    assert seeded_account(7, 0) == seeded_account(7, 0)
    assert len({seeded_account(7, i)[1] for i in range(8)} | {seeded_account(8, 0)[1]}) == 9
    sk, addr = seeded_account(7, 3)
    assert account.address_from_private_key(sk) == addr and encoding.is_valid_address(addr)  # type: ignore[no-untyped-call]
    sp = SuggestedParams(
        fee=1000,
        first=1,
        last=100,
        gh="SGO1GKSzyE7IEPItTxCByw9x8FmnrCDexi9/cOUJOiI=",
        flat_fee=True,
    )
    signed = PaymentTxn(addr, sp, addr, 0).sign(sk)  # type: ignore[no-untyped-call]
    assert signed.transaction.sender == addr


def test_a_second_sigterm_does_not_cut_the_cleanup_short(tmp_path: Path) -> None:
    # `timeout` forwards a SIGTERM of its own and `pkill -f` hits parent and child: the
    # first signal starts the cleanup, the next ones must not interrupt it
    import subprocess
    import sys
    import textwrap

    done = tmp_path / "cleaned"
    script = textwrap.dedent(
        f"""
        import os, signal, time
        from mob.robot_client.tools.market_demo import sigterm_as_ctrl_c
        try:
            with sigterm_as_ctrl_c():
                try:  # as run_scale_row: the cleanup is the `finally` inside the block
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(5)
                finally:
                    os.kill(os.getpid(), signal.SIGTERM)  # during the cleanup
                    time.sleep(0.2)
                    open({str(done)!r}, "w").write("ok")
        except KeyboardInterrupt:
            pass
        """
    )
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert res.returncode == 0, res.stderr.decode()[-500:]
    assert done.read_text() == "ok"
