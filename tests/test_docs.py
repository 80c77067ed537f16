"""The docs name files that exist: every repository path in README.md and docs/*.md
(`robot_client/robot/daemon.py`, `tests/contracts/...`) is checked, so a move cannot leave a
dead reference behind."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOPS = ("contracts", "core", "engine", "goldberg", "localnet", "robot_client", "simulation",
        "scripts", "tests", "benchmarks", "docs")  # fmt: skip
PATH = re.compile(rf"(?<![\w/.-])((?:{'|'.join(TOPS)})/[\w./-]*\w)")


def test_every_path_in_the_docs_exists() -> None:
    missing = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for n, line in enumerate(doc.read_text().splitlines(), 1):
            for m in PATH.finditer(line):
                rel = m.group(1).split("#")[0]
                after = line[m.end() : m.end() + 1]
                if after in ("*", "{", "<") or any(c in rel for c in "*<{"):
                    continue  # a glob or a pattern, not one file
                if not (ROOT / rel).exists():
                    missing.append(f"{doc.name}:{n}: {rel}")
    assert missing == []
