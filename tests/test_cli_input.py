"""Bad input at the CLI (issue 14): one line naming the flag the user typed, exit 2, and nothing
created, started or deleted - checked for the options whose model validation runs after the
flags are parsed (NaN, infinity, out of range)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from mob.scripts.cli import app


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture
def home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    h = tmp_path / "home"
    (h / "demo" / "market").mkdir(parents=True)
    (h / "demo" / "market" / "previous-run.json").write_text('{"kept": true}')
    monkeypatch.setenv("MOB_HOME", str(h))
    return h


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["demo", "--time-scale", "inf"], "--time-scale"),
        (["demo", "--time-scale", "nan"], "--time-scale"),
        (["demo", "--time-scale", "0"], "--time-scale"),
        (["demo", "--robots", "0"], "--robots"),
        (["demo", "--tasks", "11"], "--tasks"),
        (["demo", "--mesh", "--robots", "9"], "--robots"),
        (["demo", "--mesh", "--tasks", "-1"], "--tasks"),
        (["demo", "--mesh", "--time-scale", "inf"], "--time-scale"),
    ],
)
def test_a_demo_with_a_bad_option_names_the_flag_and_changes_nothing(
    home: Path, args: list[str], flag: str
) -> None:
    if "--mesh" in args and (os.geteuid() != 0 or not Path("/dev/net/tun").exists()):
        pytest.skip("the mesh demo checks the machine first: needs root and /dev/net/tun")
    before = _tree(home)
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and flag in lines[0], r.output
    assert "Traceback" not in r.output
    assert _tree(home) == before  # the previous demo's data is still there


@pytest.mark.parametrize(
    ("extra", "flag"),
    [
        (["--relay-reserve", "nan"], "--relay-reserve"),
        (["--relay-reserve", "-3"], "--relay-reserve"),
        (["--relay-reserve", "10", "--relay-hold", "inf"], "--relay-hold"),
        (["--relay-reserve", "10"], "scenario"),  # relay planning needs the scenario
        (["--scenario", "/nonexistent/scenario.toml"], "--scenario"),
    ],
)
def test_robot_run_relay_options_are_checked_before_the_daemon_starts(
    home: Path, tmp_path: Path, extra: list[str], flag: str
) -> None:
    before = _tree(home)
    args = ["robot", "run", "--datasheet", "j100_0003", "--key", str(tmp_path / "k"), *extra]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and flag in lines[0], r.output
    assert _tree(home) == before


@given(
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
        lambda kids: (
            st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=4), kids, max_size=4)
        ),
        max_leaves=20,
    )
)
def test_json_output_is_always_valid_json(data: object) -> None:
    """`--json` output parses as strict JSON: NaN and infinities become null."""
    import io
    import json
    import math
    from contextlib import redirect_stdout

    from mob.scripts.common import print_json

    buf = io.StringIO()
    with redirect_stdout(buf):
        print_json(data)

    def strict(c: str) -> None:
        raise ValueError(f"non-standard JSON constant {c}")

    back = json.loads(buf.getvalue(), parse_constant=strict)

    def same(a: object, b: object) -> bool:
        if isinstance(a, float) and not math.isfinite(a):
            return b is None
        if isinstance(a, dict):
            return isinstance(b, dict) and all(same(v, b[str(k)]) for k, v in a.items())
        if isinstance(a, list):
            return isinstance(b, list) and len(a) == len(b) and all(map(same, a, b))
        return a == b

    assert same(data, back)


def test_the_dispenser_paying_is_said_and_a_named_key_is_not(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """No --key on the embedded localnet: its dispenser pays, and the CLI says so (a unit
    double for the chain lookup; `signer_from_key` itself is tested with the localnet)."""
    import mob.contracts.clients.deploy as dep
    from mob.core.keys import KEY_FILE_ENV, Signer
    from mob.scripts.common import client_signer

    monkeypatch.delenv(KEY_FILE_ENV, raising=False)
    monkeypatch.setattr(dep, "signer_from_key", lambda key: Signer("DISPENSERADDR", "sk"))
    assert client_signer(None).address == "DISPENSERADDR"
    err = capsys.readouterr().err
    assert "dispenser DISPENSERADDR pays" in err and "--key" in err
    client_signer(tmp_path / "mine.key")
    assert capsys.readouterr().err == ""
