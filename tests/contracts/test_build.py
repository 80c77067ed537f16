"""Build artefacts: fresh, AVM v8, every assert named, pc -> rule mapping (no chain needed)."""

from __future__ import annotations

import json
import re

import pytest
from typer.testing import CliRunner

from mob.contracts.clients.client_base import map_error, program
from mob.contracts.errors import BidStepError, RuleViolation, TransactionRejected, rule_error
from mob.contracts.events import EVENTS, decode_event, selector
from mob.contracts.tools import build

pytestmark = pytest.mark.integration  # compiles both programs with PyTeal


@pytest.mark.parametrize("name", ["MobTemplate", "MobJob"])
def test_build_is_fresh_and_v8(name: str) -> None:
    assert build.stale() == []
    teal = (build.BUILD_DIR / name / "approval.teal").read_text()
    assert teal.startswith("#pragma version 8")
    spec = json.loads((build.BUILD_DIR / name / "application.json").read_text())
    assert spec["contract"]["name"] == name  # ARC-32 app spec with the ARC-4 contract


@pytest.mark.parametrize("name", ["MobTemplate", "MobJob"])
def test_every_assert_names_its_rule(name: str) -> None:
    """Each `assert` is preceded by `// <rule>` (PyTeal puts the comment above the opcode),
    except the ABI router's own argument/type checks which carry no comment."""
    prog = program(name)
    named = 0
    for i, line in enumerate(prog.teal_lines):
        if line.strip() == "assert" or line.strip().startswith("assert "):
            prev = prog.teal_lines[i - 1].strip()
            if prev.startswith("//"):
                assert re.fullmatch(r"// [a-z0-9_]+", prev), prev
                named += 1
    assert named >= (60 if name == "MobTemplate" else 45)


def test_cli_build_check_passes_and_detects_staleness(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from mob.scripts.cli import app

    runner = CliRunner()
    res = runner.invoke(app, ["contracts", "build", "--check", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout) == {"stale": [], "ok": True}
    # a build dir with one file changed is reported stale
    for name in build.APPS:
        (tmp_path / name).mkdir()
        for f in (build.BUILD_DIR / name).iterdir():
            (tmp_path / name / f.name).write_text(f.read_text())
    (tmp_path / "MobJob" / "approval.teal").write_text("#pragma version 8\nint 1\n")
    assert build.stale(tmp_path) == ["MobJob/approval.teal"]


def test_pc_maps_to_rule() -> None:
    prog = program("MobTemplate")
    pcs = [pc for pc, line in prog.pc_to_line.items() if prog.teal_lines[line].strip() == "assert"]
    found = {prog.rule_at(pc)[0] for pc in pcs}
    assert {"bid_step", "collateral_amount", "report_by_job", "no_update"} <= found


def test_map_error_offline_names_rule() -> None:
    """The error text of a failed assert maps to the typed exception of its rule (here without
    a chain: the other-program fallback resolves the pc)."""
    prog = program("MobTemplate")
    pc = next(
        pc
        for pc, line in sorted(prog.pc_to_line.items())
        if prog.teal_lines[line].strip() == "assert" and prog.rule_at(pc)[0] == "bid_step"
    )
    err = map_error(
        None,  # type: ignore[arg-type]
        Exception(f"logic eval error: assert failed pc={pc}. Details: pc={pc}"),
        None,
    )
    # with no app id known, the first program whose pc is an assert is named
    assert isinstance(err, RuleViolation)
    assert rule_error("bid_step") is BidStepError
    assert rule_error("no_such_rule") is RuleViolation
    plain = map_error(None, Exception("overspend"), None)  # type: ignore[arg-type]
    assert type(plain) is TransactionRejected


def test_events_roundtrip() -> None:
    from algosdk import abi

    for name, sig in EVENTS.items():
        assert len(selector(name)) == 4
        types = sig[sig.index("(") :]
        if "string" in types or "address" in types or "byte[32]" in types:
            continue
        t = abi.ABIType.from_string(types)
        n = len(t.child_types)  # type: ignore[attr-defined]
        values = list(range(1, n + 1))
        ev = decode_event(selector(name) + t.encode(values))
        assert ev is not None and ev["event"] == name
    assert decode_event(b"\x00\x01\x02\x03rest") is None
