"""Issue 15: the thesis's 4.5.3 protocol, C_T units, static ORT, MB+ and determinism."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mob.engine.cost_model import CostModel
from mob.engine.datasheet import get_datasheet
from mob.scripts.cli import app
from mob.simulation.allocation.approaches import PathLengths, RobotView, RoutingAllocator, jobs_of
from mob.simulation.allocation.errors import AllocationConfigError
from mob.simulation.allocation.experiment_heterogeneous import (
    HeterogeneousConfig,
    concentration,
    fleet_for,
    protocol_settings,
    run_heterogeneous,
)
from mob.simulation.allocation.scenarios import Order, Site

HEX = Site().hexagons(2)


def _view(name: str, pos: tuple[float, float]) -> RobotView:
    return RobotView(name=name, datasheet=get_datasheet(name), spawned=True, pos=pos,
                     plan_start=pos, has_current=False)  # fmt: skip


def test_thesis_protocol_six_robots_exploration_and_imaging_only() -> None:
    cfg = HeterogeneousConfig.for_protocol("thesis", scenarios=4, runs=1, seed=1,
                                           approaches=("MB", "Random"))  # fmt: skip
    assert cfg.n_robots == 6 and cfg.kind_weights.processing == 0.0
    spawns = sorted(m.spawn_s for m in fleet_for(cfg))
    assert spawns == [0.0, 0.0, 20.0, 40.0, 60.0, 80.0]  # two at start, four every 20 s
    res = run_heterogeneous(cfg)
    kinds = {j.order_kind for j in res.jobs}
    assert kinds <= {"exploration", "imaging"} and kinds
    assert {r.robot for r in res.robots} == {m.name for m in fleet_for(cfg)}
    ext = HeterogeneousConfig.for_protocol("extended", scenarios=6, runs=1, seed=1,
                                           approaches=("MB",))  # fmt: skip
    assert ext.n_robots == 9 and "processing" in {j.order_kind for j in run_heterogeneous(ext).jobs}
    with pytest.raises(AllocationConfigError):
        protocol_settings("gazebo")  # type: ignore[arg-type]


def test_ct_per_hour_divides_the_time_rate_and_lowers_cost() -> None:
    base = HeterogeneousConfig(scenarios=1, runs=1, seed=0, approaches=("MB",))
    per_h = base.model_copy(update={"ct_unit": "h"})
    for a, b in zip(fleet_for(base), fleet_for(per_h), strict=True):
        assert b.datasheet.c_t == pytest.approx(a.datasheet.c_t / 3600.0)
    cost_s = run_heterogeneous(base).runs[0].operational_cost
    cost_h = run_heterogeneous(per_h).runs[0].operational_cost
    assert 0 < cost_h < cost_s  # the time term no longer dominates


def test_static_ort_never_moves_a_queued_job() -> None:
    paths = PathLengths(None)
    far = _view("j100_0002", (60.0, 0.0))
    near = _view("j100_0003", HEX[3].centre)
    static = RoutingAllocator("euclidean", CostModel(), paths, mode="static")
    first = static.decide(0.0, jobs_of(Order(order_id="x", kind="exploration", client="c",
                                             arrival_s=0.0, hexagon=HEX[3])), [far])  # fmt: skip
    assert not first.replace_queues and [a.robot for a in first.assignments] == ["j100_0002"]
    far.queue = list(first.assignments)
    second = static.decide(5.0, jobs_of(Order(order_id="y", kind="exploration", client="c",
                                              arrival_s=5.0, hexagon=HEX[4])), [far, near])  # fmt: skip
    assert not second.replace_queues
    assert [a.job.job_id for a in second.assignments] == ["y"]  # x stays where it was
    with pytest.raises(AllocationConfigError):
        RoutingAllocator("market", CostModel(), paths, mode="sometimes")  # type: ignore[arg-type]


def test_quick_heterogeneous_is_deterministic_per_seed_with_mb_plus() -> None:
    cfg = HeterogeneousConfig(scenarios=2, runs=1, seed=7)
    assert cfg.approaches[-1] == "MB+"
    a, b = run_heterogeneous(cfg), run_heterogeneous(cfg)
    strip = [r.model_dump(exclude={"decision_ms"}) for r in a.runs]
    assert strip == [r.model_dump(exclude={"decision_ms"}) for r in b.runs]
    assert {r.approach for r in a.runs} == {"MB", "ORT_euc", "ORT_mb", "Random", "MB+"}
    robot, share = concentration(a.robots, "ORT_mb")
    mine = [r for r in a.robots if r.approach == "ORT_mb"]
    top = sum(r.tasks_assigned for r in mine if r.robot == robot)
    assert share == pytest.approx(top / sum(r.tasks_assigned for r in mine))
    assert all(
        sum(r.tasks_assigned for r in mine if r.robot == x) <= top for x in {r.robot for r in mine}
    )


def test_cli_heterogeneous_protocol_flags(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["sim", "allocation", "--experiment", "heterogeneous",
                                   "--scenarios", "1", "--runs", "1", "--seed", "3",
                                   "--ct-unit", "h", "--ort", "static", "--out", str(tmp_path),
                                   "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["protocol"] == "thesis" and data["robots"] == 6
    assert data["ct_unit"] == "h" and data["ort_mode"] == "static"
    assert "--ct-unit h --ort static" in data["command"] and "--seed 3" in data["command"]
    assert set(data["concentration"]) == {"MB", "MB+", "ORT_euc", "ORT_mb", "Random"}
    assert {"MB_vs_ORT_mb_pct", "MBplus_vs_MB_pct", "gap_closed_pct"} <= set(data["gaps"])
    bad = CliRunner().invoke(app, ["sim", "allocation", "--experiment", "heterogeneous",
                                   "--protocol", "gazebo"])  # fmt: skip
    assert bad.exit_code == 2 and "--protocol" in bad.output
