"""Run tealer (Trail of Bits' TEAL static analyser) over the built TEAL.

Every finding that remains is deliberate and explained by a `# tealer: <check>` comment next to
the PyTeal code it points at; `EXPLAINED` lists them and the test suite fails on any other.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from mob.contracts.errors import BuildError
from mob.contracts.tools.build import APPS, BUILD_DIR

# (app, detector, method): see the `# tealer:` comment in contracts/programs/job/lifecycle.py `delete`
EXPLAINED: frozenset[tuple[str, str, str]] = frozenset(
    {
        ("MobJob", "unprotected-deletable", "delete"),
        ("MobJob", "is-deletable", "delete"),
    }
)

_LABEL = re.compile(r"\d+: ([a-z]+?)(?:caster)?(?:_\d+)?(?:_l\d+)?:$")


def tealer_binary() -> str:
    exe = Path(sys.executable).with_name("tealer")
    if exe.exists():
        return str(exe)
    found = shutil.which("tealer")
    if not found:
        raise BuildError("tealer is not installed (pip install tealer==0.1.2)")
    return found


def findings(build_dir: Path = BUILD_DIR) -> set[tuple[str, str, str]]:
    """(app, detector, method) for every path tealer reports, run in a scratch directory
    (tealer writes .dot files next to its input)."""
    out: set[tuple[str, str, str]] = set()
    with tempfile.TemporaryDirectory(prefix="mob-tealer-") as tmp:
        for app in APPS:
            src = Path(tmp) / f"{app}.teal"
            src.write_text((build_dir / app / "approval.teal").read_text())
            proc = subprocess.run(
                [tealer_binary(), "--json", "out.json", "detect", "--contracts", src.name],
                cwd=tmp,
                capture_output=True,
                text=True,
                timeout=600,
            )
            report = Path(tmp) / "tealer-export" / app.lower() / "out.json"
            if not report.exists():
                raise BuildError(f"tealer produced no report for {app}: {proc.stderr[-500:]}")
            data = json.loads(report.read_text())
            for result in data.get("result", []):
                for path in result.get("paths", []):
                    methods = {
                        m.group(1)
                        for block in path["blocks"]
                        for line in block
                        if (m := _LABEL.match(line)) and not m.group(1).startswith("main")
                    }
                    for method in methods or {"<main>"}:
                        out.add((app, str(result["check"]), method))
    return out


def unexplained(build_dir: Path = BUILD_DIR) -> set[tuple[str, str, str]]:
    return findings(build_dir) - EXPLAINED
