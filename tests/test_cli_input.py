"""Bad input at the CLI (issue 14): one line naming the flag the user typed, exit 2, and nothing
created, started or deleted - checked for the options whose model validation runs after the
flags are parsed (NaN, infinity, out of range)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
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
        (["demo", "--auction", "sealed"], "--auction"),
        (["demo", "--orders", "parallel"], "--orders"),
        (["demo", "--foundation", "--auction", "descending"], "--auction"),
        (["demo", "--mesh", "--orders", "concurrent"], "--orders"),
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
        (["--bidding", "sealed"], "--bidding"),
        (["--datasheet-file", "/nonexistent/robots.json"], "--datasheet-file"),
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


@pytest.mark.parametrize(
    "parts",
    [
        ["--kind", "map", "--part", "image"],
        ["--kind", "image", "--part", "process"],
        ["--kind", "process", "--part", "image", "--part", "image"],
        ["--kind", "process", "--part", "bogus"],
    ],
)
def test_an_order_with_a_part_it_cannot_have_is_refused(home: Path, parts: list[str]) -> None:
    line = _one_line_refusal(["order", "run", *parts, "--cell", "8cc0d5312b055ff", "--reserve",
                              "1"], home)  # fmt: skip
    assert line.startswith("error: --part: "), line


def test_a_datasheet_file_names_what_is_wrong_in_it(home: Path, tmp_path: Path) -> None:
    f = tmp_path / "robots.json"
    f.write_text('[{"name": "x"}]')
    line = _one_line_refusal(
        ["robot", "run", "--datasheet", "x", "--datasheet-file", str(f), "--key", "k"], home
    )
    assert "--datasheet-file" in line and "spawn_s" in line
    f.write_text("[]")
    line = _one_line_refusal(
        ["robot", "run", "--datasheet", "x", "--datasheet-file", str(f), "--key", "k"], home
    )
    assert line.startswith("error: --datasheet: ") and "is not in" in line


def test_an_order_for_a_coarse_cell_is_refused_before_anything(home: Path) -> None:
    line = _one_line_refusal(["order", "run", "--cell", "8001fffffffffff", "--reserve", "1"], home)
    assert "--cell" in line and "resolution-0" in line


# -- the generative sweep: every command, every option, hostile values of its type -------------
HOSTILE_FLOATS = ("nan", "inf", "-inf", "1e400", "", "x\u00e9")
HOSTILE_INTS = (str(2**64), str(-(2**64)), str(2**63), "", "1.5", "\u221e")


def _annotation(p: object) -> object:
    return p.type_descriptor.annotation  # type: ignore[attr-defined]


def _kind(p: object) -> tuple[bool, bool]:
    info = p.type_descriptor.parameter_info  # type: ignore[attr-defined]
    return bool(info.file_okay), bool(info.dir_okay)


def _placeholder(p: object, scratch: Path) -> str:
    """A value of the parameter's type that click accepts, for the required ones."""
    ann = _annotation(p)
    if ann is float or ann is int:
        return "1"
    if ann is Path or "Path" in str(ann):
        file_ok, _dir_ok = _kind(p)
        return str(scratch / ("a-file" if file_ok else "a-dir"))
    return "x"


def _invocation(
    path: list[str], cmd: object, target: object, value: str, scratch: Path
) -> list[str]:
    """`path` with `target` set to `value` and every other required parameter a placeholder
    (arguments in their order)."""
    args: list[str] = list(path)
    for p in cmd.params:  # type: ignore[attr-defined]
        v = value if p is target else (_placeholder(p, scratch) if p.required else None)
        if v is None:
            continue
        if p.param_type_name == "argument":
            args.append(v)
        else:
            args += [max(p.opts, key=len), v]
    return args


def _hostile_cases() -> list[tuple[list[str], str, str]]:
    cases = []
    for path, cmd in LEAVES:
        for p in getattr(cmd, "params", []):
            if getattr(p, "is_flag", False) or getattr(p, "count", False):
                continue
            ann = _annotation(p)
            name = p.name
            if ann is float:
                cases += [(path, name, v) for v in HOSTILE_FLOATS]
            elif ann is int:
                cases += [(path, name, v) for v in HOSTILE_INTS]
            elif ann is Path or "Path" in str(ann):
                _file_ok, dir_ok = _kind(p)
                cases.append((path, name, "<a-dir>" if not dir_ok else "<a-file>"))
    return cases


HOSTILE = _hostile_cases()


@pytest.fixture
def scratch(tmp_path: Path) -> Path:
    s = tmp_path / "scratch"
    (s / "a-dir").mkdir(parents=True)
    (s / "a-file").write_text("not a key, not a journal\n")
    return s


def _named(line: str, p: object) -> bool:
    names = [o for o in getattr(p, "opts", []) if o.startswith("--")] or [p.name]  # type: ignore[attr-defined]
    return any(n.lower() in line.lower() for n in names)


def _refused(
    path: list[str], name: str, value: str, home: Path, scratch: Path
) -> tuple[str, list[str]]:
    cmd = dict((tuple(p), c) for p, c in LEAVES)[tuple(path)]
    target = next(p for p in cmd.params if p.name == name)  # type: ignore[attr-defined]
    value = {"<a-dir>": str(scratch / "a-dir"), "<a-file>": str(scratch / "a-file")}.get(
        value, value
    )
    args = _invocation(path, cmd, target, value, scratch)
    before = (_tree(home), _tree(scratch))
    r = CliRunner().invoke(app, args)
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2, (args, r.output)
    assert len(lines) == 1 and "Traceback" not in r.output, (args, r.output)
    assert (_tree(home), _tree(scratch)) == before, args
    assert _named(lines[0], target), (args, lines[0])
    return lines[0], args


@pytest.mark.parametrize(
    ("path", "name", "value"), HOSTILE, ids=lambda v: " ".join(v) if isinstance(v, list) else v
)
def test_every_option_refuses_a_hostile_value_of_its_type_in_one_line_changing_nothing(
    home: Path, scratch: Path, path: list[str], name: str, value: str
) -> None:
    """NaN, infinities, numbers beyond 64 bits, empty and non-numeric text for every number; a
    directory for every file and a file for every directory: one line naming the option,
    exit 2, $MOB_HOME and the named paths untouched. New commands and options are swept too."""
    _refused(path, name, value, home, scratch)


def test_the_sweep_reaches_every_command_and_every_path_option_declares_its_kind() -> None:
    swept = {tuple(p) for p, _n, _v in HOSTILE}
    with_values = {
        tuple(p)
        for p, c in LEAVES
        if any(_annotation(q) in (int, float) or "Path" in str(_annotation(q)) for q in c.params)  # type: ignore[attr-defined]
    }
    assert swept == with_values and len(swept) > 40
    for path, cmd in LEAVES:
        for p in cmd.params:  # type: ignore[attr-defined]
            if "Path" in str(_annotation(p)):
                # a file or a directory, said in the option itself (click checks it on parse)
                assert _kind(p) != (True, True), (path, p.name)


NUMERIC = [(p, n) for p, n, v in HOSTILE if v == "nan" or v == str(2**64)]


@given(
    st.sampled_from(NUMERIC),
    st.floats(allow_nan=True, allow_infinity=True).filter(lambda x: x != x or abs(x) == math.inf)
    | st.integers(min_value=2**63).map(float),
    st.integers(min_value=2**63) | st.integers(max_value=-(2**63) - 1),
)
@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_any_non_finite_or_oversized_number_is_refused_anywhere(
    home: Path, scratch: Path, where: tuple[list[str], str], f: float, n: int
) -> None:
    path, name = where
    cmd = dict((tuple(p), c) for p, c in LEAVES)[tuple(path)]
    target = next(p for p in cmd.params if p.name == name)  # type: ignore[attr-defined]
    value = repr(f) if _annotation(target) is float else str(n)
    if _annotation(target) is float and math.isfinite(f):
        return  # a huge but finite float is a legal float; the option's own range decides
    _refused(path, name, value, home, scratch)


def test_under_json_an_error_is_one_json_object_on_stdout(home: Path) -> None:
    import json

    for args, field in (
        (["grid", "cell", "--lat", "nan", "--lon", "1", "--json"], "--lat"),
        (["grid", "cell", "--lat", "100", "--lon", "1", "--json"], "--lat"),
        (["grid", "cell", "--lat", "1", "--lon", "1", "--json", "--nosuch"], None),
    ):
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 2, r.output
        assert r.stderr == "", r.stderr  # the object is the whole answer
        obj = json.loads(r.stdout)
        assert obj["ok"] is False and obj["exit_code"] == 2 and obj["error"], obj
        assert obj["field"] == field, obj


def test_a_bug_is_one_line_with_its_traceback_in_a_file_and_exit_1(
    home: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mob.goldberg.moon_grid import MoonGrid

    def boom(*_a: object, **_k: object) -> None:
        raise ZeroDivisionError("an unforeseen case")

    monkeypatch.setattr(MoonGrid, "info", boom)  # a unit double: a bug inside a command
    r = CliRunner().invoke(app, ["grid", "cell", "--lat", "1", "--lon", "1"])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 1 and len(lines) == 1, r.output
    assert "internal error" in lines[0] and "ZeroDivisionError" in lines[0]
    crash = Path(lines[0].split("the traceback is in ")[1].split()[0])
    assert crash.is_file() and "an unforeseen case" in crash.read_text()
    assert "Traceback" in crash.read_text() and "Traceback" not in r.output


def test_every_command_speaks_json_but_the_pass_through_one() -> None:
    """`--json` everywhere; `mesh exec` replaces itself with the user's command, whose output
    is the answer."""
    without = {
        " ".join(p)
        for p, c in LEAVES
        if not any("--json" in getattr(q, "opts", []) for q in c.params)
    }  # type: ignore[attr-defined]
    assert without == {"mesh exec"}


def test_every_amount_is_typed_in_algo() -> None:
    """One unit on input: no option or argument asks for µAlgo (they are for output)."""
    for path, cmd in LEAVES:
        for p in cmd.params:  # type: ignore[attr-defined]
            text = f"{getattr(p, 'help', '') or ''} {p.name}"
            assert "µAlgo" not in text.replace("= 250000 µAlgo", ""), (path, p.name, text)
            assert "microalgo" not in text.lower(), (path, p.name)


@given(st.integers(min_value=1, max_value=10**15), st.integers(min_value=0, max_value=6))
def test_an_algo_amount_with_up_to_six_decimals_is_exact_micro_algo(
    micro: int, places: int
) -> None:
    from mob.scripts.common import algo_amount

    micro -= micro % 10 ** (6 - places)  # a number with at most `places` decimals in Algo
    if micro == 0:
        return
    text = f"{micro // 10**6}.{micro % 10**6:06d}"
    assert algo_amount(float(text), "--x") == micro


@pytest.mark.parametrize("algo", [-1.0, 0.0, 1e-7, 0.1234567, 1e14, math.nan])
def test_an_algo_amount_finer_than_a_micro_algo_or_out_of_range_is_one_line(
    algo: float, capsys: pytest.CaptureFixture[str]
) -> None:
    import typer

    from mob.scripts.common import algo_amount

    with pytest.raises(typer.Exit) as e:
        algo_amount(algo, "--reserve")
    assert e.value.exit_code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--reserve" in err, err


def test_a_negative_amount_argument_is_refused_as_one_not_as_an_option(home: Path) -> None:
    line = _one_line_refusal(["localnet", "fund", "X" * 58, "-1"], home)
    assert "AMOUNT" in line and "positive number of Algo" in line, line
    line = _one_line_refusal(["localnet", "fund", "X" * 58, "1", "--jsn"], home)
    assert "No such option: --jsn" in line and "--json" in line, line


def test_a_port_in_use_is_one_line_naming_the_flag_and_nothing_is_created(home: Path) -> None:
    import socket
    import subprocess
    import sys

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = str(taken.getsockname()[1])
        for args, flag in (
            (["localnet", "start", "--port", port], "--port"),
            (["localnet", "start", "--port", "0", "--indexer-port", port], "--indexer-port"),
            (["ipfs", "start", "--api-port", port, "--swarm-port", "0"], "--api-port"),
        ):
            line = _one_line_refusal(args, home)
            assert flag in line and "in use" in line and "Traceback" not in line, line
        # the router in its own process (it installs signal handlers)
        r = subprocess.run(
            [sys.executable, "-m", "mob", "mesh", "router", "--listen", f"tcp/127.0.0.1:{port}"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2 and r.stdout == "", (r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "in use" in lines[0] and ".rs:" not in lines[0], r.stderr


def test_a_goldberg_grid_too_fine_to_hold_is_refused_before_the_memory_is_asked(
    home: Path,
) -> None:
    line = _one_line_refusal(["grid", "goldberg", "--edge-m", "1e-9"], home)
    assert line.startswith("error: --edge-m") and "ask for a larger edge" in line, line
    assert "MemoryError" not in line


@pytest.mark.parametrize("server", ["garbage", "ftp://host:4001", "http://", "localhost:4001"])
def test_a_malformed_algod_server_is_one_line_naming_it(
    home: Path, monkeypatch: pytest.MonkeyPatch, server: str
) -> None:
    monkeypatch.setenv("ALGOD_SERVER", server)
    line = _one_line_refusal(["audit", "job", "1", "--app-id", "1"], home)
    assert "ALGOD_SERVER" in line and "http(s)://" in line, line


def test_an_ipfs_endpoint_that_cannot_be_dialled_names_the_flag(home: Path) -> None:
    line = _one_line_refusal(["ipfs", "cat", "x", "--ipfs-api", "\u00e9\u221e" * 20], home)
    assert "--ipfs-api" in line and "internal error" not in line, line


#: Commands that start a service or a long run when their input is legal: the sweep below gives
#: them only the number and path cases above (which are refused before the command starts).
LONG_RUNNING = (
    "demo", "bench", "sim", "mesh up", "mesh router", "mesh exec", "localnet start",
    "localnet reset", "ipfs start", "robot run",
)  # fmt: skip
ODD_TEXT = ("\u00e9\u221e" * 50, "-", " ")


def _text_cases() -> list[tuple[list[str], str, str]]:
    cases = []
    for path, cmd in LEAVES:
        if any(" ".join(path).startswith(s) for s in LONG_RUNNING):
            continue
        for p in cmd.params:  # type: ignore[attr-defined]
            if _annotation(p) is str and not getattr(p, "is_flag", False):
                cases += [(path, p.name, v) for v in ODD_TEXT]
    return cases


@pytest.mark.parametrize(
    ("path", "name", "value"),
    _text_cases(),
    ids=lambda v: " ".join(v) if isinstance(v, list) else repr(v)[:12],
)
def test_odd_text_in_any_option_is_never_a_bug(
    home: Path,
    scratch: Path,
    monkeypatch: pytest.MonkeyPatch,
    path: list[str],
    name: str,
    value: str,
) -> None:
    """Unicode, a lone dash, a blank: refused in one line or taken - never exit 1 (a bug) or a
    traceback. The services are dead endpoints, so a command that gets that far fails fast."""
    monkeypatch.setenv("ALGOD_SERVER", "http://127.0.0.1:9")
    monkeypatch.setenv("IPFS_API", "http://127.0.0.1:9")
    cmd = dict((tuple(p), c) for p, c in LEAVES)[tuple(path)]
    target = next(p for p in cmd.params if p.name == name)  # type: ignore[attr-defined]
    args = _invocation(path, cmd, target, value, scratch)
    before = _tree(scratch)
    r = CliRunner().invoke(app, args)
    assert r.exit_code != 1 and "Traceback" not in r.output, (args, r.output)
    if r.exit_code != 0:
        assert len([ln for ln in r.output.splitlines() if ln.strip()]) == 1, (args, r.output)
        assert _tree(scratch) == before, args
