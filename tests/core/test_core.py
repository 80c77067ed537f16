"""The core: one data tree for every service, one signer type, one task-kind vocabulary."""

from __future__ import annotations

from pathlib import Path

import pytest

from mob.contracts.constants import TaskKind as ChainKind
from mob.core import errors, kinds
from mob.core.keys import Signer, load_key, write_key
from mob.core.net import free_port
from mob.core.settings import mob_home
from mob.engine.task import TaskKind as EngineKind
from mob.goldberg.encoding import ASSET_KINDS
from mob.localnet.settings import AlgodSettings
from mob.robot_client.ipfs.node import default_data_dir


def test_xdg_data_home_puts_localnet_and_ipfs_in_one_tree(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the IPFS node's data used to ignore XDG_DATA_HOME and land in ~/.local/share/mob
    monkeypatch.delenv("MOB_HOME", raising=False)
    monkeypatch.delenv("MOB_LOCALNET_DIR", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert mob_home() == tmp_path / "xdg" / "mob"
    assert AlgodSettings().localnet_dir == tmp_path / "xdg" / "mob" / "localnet"
    assert default_data_dir() == tmp_path / "xdg" / "mob" / "ipfs"


def test_mob_home_wins_over_xdg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("MOB_HOME", str(tmp_path / "home"))
    assert default_data_dir() == tmp_path / "home" / "ipfs"
    assert AlgodSettings().localnet_dir == tmp_path / "home" / "localnet"


def test_one_kind_vocabulary_everywhere() -> None:
    names = [k.value for k in kinds.TaskKind]
    assert tuple(names) == kinds.TASK_KINDS == ASSET_KINDS
    assert EngineKind is kinds.TaskKind
    # the chain's code of a kind is its position in the vocabulary
    assert [(k.name, k.value) for k in ChainKind] == [(k.name, k.code) for k in kinds.TaskKind]
    for k in kinds.TaskKind:
        assert kinds.TaskKind.from_code(k.code) is k


@pytest.mark.parametrize(
    ("alias", "kind"),
    [("exploration", "map"), ("Mapping", "map"), ("imaging", "image"), ("processing", "process")],
)
def test_kind_aliases(alias: str, kind: str) -> None:
    assert kinds.TaskKind.parse(alias) == kind


def test_unknown_kind_names_the_vocabulary() -> None:
    with pytest.raises(errors.KindError, match="map, image, process, relay"):
        kinds.TaskKind.parse("drill")
    with pytest.raises(ValueError):
        kinds.TaskKind.from_code(4)


def test_signer_roundtrip_through_a_key_file(tmp_path: Path) -> None:
    from algosdk import account

    sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
    path = write_key(tmp_path / "k" / "robot.key", sk)
    assert path.stat().st_mode & 0o777 == 0o600
    s = load_key(path)
    assert s == Signer(address=addr, private_key=sk)
    assert s.signer.private_key == sk  # type: ignore[attr-defined]


def test_bad_key_file_is_a_config_error(tmp_path: Path) -> None:
    (tmp_path / "bad.key").write_text("not a mnemonic\n")
    with pytest.raises(errors.KeyFileError, match="25-word") as exc:
        load_key(tmp_path / "bad.key")
    assert isinstance(exc.value, ValueError) and isinstance(exc.value, errors.MobError)


def test_a_binary_or_directory_key_file_is_named_and_an_open_one_is_warned(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from algosdk import account

    (tmp_path / "bin.key").write_bytes(b"\x00\xff\xfe\x80 not text")
    with pytest.raises(errors.KeyFileError, match="not text"):
        load_key(tmp_path / "bin.key")
    (tmp_path / "dir.key").mkdir()
    with pytest.raises(errors.KeyFileError, match=r"dir\.key"):
        load_key(tmp_path / "dir.key")
    sk, _ = account.generate_account()  # type: ignore[no-untyped-call]
    path = write_key(tmp_path / "open.key", sk)
    with caplog.at_level("WARNING", logger="mob.core.keys"):
        load_key(path)  # 0600: nothing to say
        assert not caplog.records
        path.chmod(0o644)
        load_key(path)
    assert "readable by others (mode 644)" in caplog.text and "chmod 600" in caplog.text


def test_every_package_error_tree_hangs_from_mob_error() -> None:
    from mob.contracts.errors import ContractsError
    from mob.contracts.errors import NotFoundError as ContractsNotFound
    from mob.goldberg.errors import GoldbergError
    from mob.localnet.errors import LocalnetError
    from mob.localnet.errors import NotFoundError as LocalnetNotFound
    from mob.robot_client.errors import RobotClientError
    from mob.simulation.errors import SimulationError

    for base in (ContractsError, GoldbergError, LocalnetError, RobotClientError, SimulationError):
        assert issubclass(base, errors.MobError)
    for nf in (ContractsNotFound, LocalnetNotFound):
        assert issubclass(nf, errors.NotFoundError) and issubclass(nf, LookupError)


def test_free_port_is_bindable() -> None:
    import socket

    port = free_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))


def test_lazy_surface_loads_a_module_only_when_a_name_is_used() -> None:
    import subprocess
    import sys

    code = (
        "import sys, mob.localnet as ln; "
        "assert 'mob.localnet.kmd' not in sys.modules; "
        "ln.Kmd; assert 'mob.localnet.kmd' in sys.modules; "
        "assert 'Kmd' in dir(ln); "
        "import mob.robot_client as rc; assert rc.maps.__name__ == 'mob.robot_client.maps'\n"
        "try:\n    ln.nope\nexcept AttributeError as e:\n    assert 'nope' in str(e)\n"
        "else:\n    raise SystemExit('no AttributeError')"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
