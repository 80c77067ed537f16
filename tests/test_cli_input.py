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


def _leaves() -> list[tuple[list[str], object]]:
    from typer.main import get_command

    out: list[tuple[list[str], object]] = []

    def walk(cmd: object, path: list[str]) -> None:
        subs = getattr(cmd, "commands", None)
        if subs:
            for name, sub in subs.items():
                walk(sub, [*path, name])
        else:
            out.append((path, cmd))

    walk(get_command(app), [])
    return out


LEAVES = _leaves()


def _one_line_refusal(args: list[str], home: Path) -> str:
    before = _tree(home)
    r = CliRunner().invoke(app, args)
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2, (args, r.output)
    assert len(lines) == 1 and "Traceback" not in r.output, (args, r.output)
    assert _tree(home) == before, args
    return lines[0]


@pytest.mark.parametrize(("path", "cmd"), LEAVES, ids=[" ".join(p) for p, _ in LEAVES])
def test_every_command_refuses_an_unknown_option_in_one_line(
    home: Path, path: list[str], cmd: object
) -> None:
    line = _one_line_refusal([*path, "--no-such-option-xyz"], home)
    if getattr(cmd, "context_settings", {}).get("ignore_unknown_options"):
        return  # passes its arguments on (`mesh exec ... -- CMD`): its own one-line refusal
    assert "--no-such-option-xyz" in line and f"mob {' '.join(path)} --help" in line


def _ranged_options() -> list[tuple[list[str], str, str]]:
    """(command, option, a value just outside its declared range) for every ranged option."""
    cases = []
    for path, cmd in LEAVES:
        for p in getattr(cmd, "params", []):
            opts = [o for o in getattr(p, "opts", []) if o.startswith("--")]
            if p.param_type_name != "option" or not opts:
                continue
            lo, hi = getattr(p, "min", None), getattr(p, "max", None)
            if lo is not None:
                cases.append((path, max(opts, key=len), str(lo - 1)))
            if hi is not None:
                cases.append((path, max(opts, key=len), str(hi + 1)))
    return cases


@pytest.mark.parametrize(
    ("path", "option", "value"),
    _ranged_options(),
    ids=lambda v: " ".join(v) if isinstance(v, list) else str(v),
)
def test_every_ranged_option_refuses_a_value_outside_it_in_one_line(
    home: Path, path: list[str], option: str, value: str
) -> None:
    line = _one_line_refusal([*path, option, value], home)
    assert option in line


def test_usage_errors_are_one_line(home: Path) -> None:
    for args, needle in (
        (["nosuch"], "nosuch"),
        (["robot", "run"], "--datasheet"),
        (["grid", "cell", "--lat", "x", "--lon", "1"], "--lat"),
    ):
        assert needle in _one_line_refusal(args, home)


def test_negative_coordinates_need_no_tricks_and_long_errors_stay_one_line(
    home: Path, tmp_path: Path
) -> None:
    line = _one_line_refusal(["mesh", "move", "h1", "-5", "-3.5", "--run-dir", str(tmp_path)], home)
    assert "no mesh" in line  # -5 and -3.5 were read as the coordinates
    line = _one_line_refusal(["robot", "run", "--datasheet", "nope", "--key", "k"], home)
    assert "unknown datasheet 'nope'" in line and "jackal_r3" in line  # the whole list, one line


def test_the_canonical_flag_names_work_beside_the_old_ones() -> None:
    for cmd, new, old in (
        (["audit", "job"], "--app-id", "--app"),
        (["ipfs", "cat"], "--ipfs-api", "--api"),
    ):
        out = CliRunner().invoke(app, [*cmd, "--help"]).output
        assert new in out and old in out, (cmd, out)


def test_an_order_for_a_coarse_cell_is_refused_before_anything(home: Path) -> None:
    line = _one_line_refusal(["order", "run", "--cell", "8001fffffffffff", "--reserve", "1"], home)
    assert "--cell" in line and "resolution-0" in line
