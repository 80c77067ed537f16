"""`mob bench faults` (issue 20, item 4): the whole fault-injection matrix must be green, and the
command's options are validated before anything starts."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mob.robot_client.tools.fault_matrix import (
    COMPONENTS,
    EXTRAS,
    PHASES,
    MatrixOptions,
    command_line,
    placements,
    run_fault_matrix,
)
from mob.scripts.cli import app

SEED = 20_261_218


def test_same_seed_same_schedule() -> None:
    a, b = placements(SEED, 36), placements(SEED, 36)
    assert a == b and len({p.cell for p in a}) == 36
    assert placements(SEED + 1, 36) != a
    cmd = command_line(MatrixOptions(seed=3, components=("ipfs",), phases=("review",)))
    assert cmd == "mob bench faults --seed 3 --outage-s 3 --components ipfs --phases review"


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["--components", "robot,bogus"], "--components"),
        (["--phases", "driving,lunch"], "--phases"),
        (["--phases", ","], "--phases"),
        (["--quick", "--phases", "driving"], "--quick"),
    ],
)
def test_a_bad_subset_is_one_line_naming_the_option(args: list[str], option: str) -> None:
    res = CliRunner().invoke(app, ["bench", "faults", *args])
    assert res.exit_code == 2, res.output
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1 and option in lines[0], res.output


@pytest.mark.integration
@pytest.mark.timeout(1500)
@pytest.mark.skipif(bool(os.environ.get("ALGOD_SERVER")), reason="embedded node only")
def test_the_fault_matrix_is_green(tmp_path: Path) -> None:
    # every component x every phase: the job settles, nothing is duplicated, the audit balances;
    # beside them a repeat order on a mapped cell and a robot whose disk fills up
    report = run_fault_matrix(MatrixOptions(seed=SEED, root=tmp_path, keep=True))
    assert len(report.cells) == len(COMPONENTS) * len(PHASES) + len(EXTRAS) + 1  # + baseline
    failed = {
        f"{c.component} x {c.phase}": f"{c.reason}\n{c.excerpt}" for c in report.cells if not c.ok
    }
    print(f"seed {SEED}: {report.wall_s:.0f} s; reproduce: {report.command}")
    assert failed == {}, "\n\n".join(f"{k}: {v}" for k, v in failed.items())
