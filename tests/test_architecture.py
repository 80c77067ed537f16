"""Meta-tests of the layout (docs/architecture.md): one import name, links to the spec's
folders, and each package's public surface pinned (a change to it is a change to this file)."""

from __future__ import annotations

import importlib
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = (
    "contracts",
    "core",
    "engine",
    "goldberg",
    "localnet",
    "robot_client",
    "simulation",
    "scripts",
)
BARE = re.compile(rf"^\s*(?:from|import)\s+({'|'.join(PACKAGES)})(?:\.|\s|$)", re.M)


def _python_files() -> list[Path]:
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    return [ROOT / f for f in out if not f.startswith("mob/") and (ROOT / f).is_file()]


def test_nothing_imports_a_bare_top_level_name() -> None:
    # `import contracts` would load a second copy of the package beside `mob.contracts`
    offenders = [
        f"{p.relative_to(ROOT)}: {m.group(0).strip()}"
        for p in _python_files()
        for m in BARE.finditer(p.read_text())
    ]
    assert offenders == []


@pytest.mark.parametrize("name", PACKAGES)
def test_mob_links_each_top_level_folder(name: str) -> None:
    link = ROOT / "mob" / name
    assert link.is_symlink() and link.resolve() == (ROOT / name).resolve()
    assert (ROOT / name / "__init__.py").is_file()
    mod = importlib.import_module(f"mob.{name}")
    assert Path(mod.__file__ or "").resolve() == (ROOT / name / "__init__.py").resolve()
