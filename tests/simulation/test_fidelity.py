"""Issue 15: the faithful BackPropagation, terrain levels, real DEMs and robust summaries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.simulation import two_ray
from mob.simulation.backpropagation import BackPropagation, BPConfig
from mob.simulation.connectivity_experiment import (
    ConnectivityConfig,
    make_scenario,
    run_experiment,
)
from mob.simulation.kinematics import RobotSpec
from mob.simulation.metrics import (
    RunMetrics,
    beyond_thesis,
    bootstrap_interval,
    paired_difference,
    robust_table,
)
from mob.simulation.pds import parse_label, read_pds3
from mob.simulation.shadow import TERRAIN_LEVELS, shadow_fraction
from mob.simulation.terrain import DemChunk, Terrain, load_dem
from mob.simulation.two_ray import Antenna, RadioParams
from mob.simulation.world import World

from .conftest import wall_terrain

RADIO = RadioParams()
TR = two_ray.link_range_m(RADIO, Antenna(), Antenna())


def _pushed_out(cfg: BPConfig) -> BackPropagation:
    """R_o alone, heading for a waypoint 100 m out, is pushed beyond L's range mid-drive."""
    world = World(
        Terrain.flat(1200.0), RADIO, [RobotSpec(name="ro", speed_m_s=1.0)], [(0.0, -10.0)], dt=0.1
    )
    ctrl = BackPropagation(world, np.array([[100.0, -10.0]]), cfg)
    for step in range(int(200 / 0.1)):
        if step == int(20 / 0.1):
            world.fleet.set_goal(0, (-400.0, -10.0))  # something else drives it away
        ctrl.on_step()
        world.step()
    return ctrl


def test_bp_calls_backpropagation_once_per_waypoint_bp_plus_retries() -> None:
    # Algorithm 3 has no retry: after the fail-safe BP gives the waypoint up.
    bp = _pushed_out(BPConfig())
    assert bp.stats.failsafes == 1
    assert bp.science.request == 1 and bp.science.skipped == 1 and bp.tasks == 0
    # BP+ stops at the edge of range instead (its look-ahead gate) and plans the waypoint
    # again, forced to add a relay (none is free here -> abort).
    plus = _pushed_out(BPConfig(improved=True))
    assert plus.science.request == 2 and plus.stats.aborts == 1


def test_bp_retry_limit_is_ignored_by_faithful_bp() -> None:
    a = _pushed_out(BPConfig(max_retries=5))
    assert a.science.request == 1


def test_decision_latency_default_and_measured() -> None:
    assert BPConfig().decision_latency_s == 0.5
    world = World(
        Terrain.flat(1200.0), RADIO, [RobotSpec(name="ro", speed_m_s=1.0)], [(0.0, -10.0)], dt=0.1
    )
    ctrl = BackPropagation(world, np.array([[50.0, -10.0]]), BPConfig(measured_latency=True))
    for _ in range(int(120 / 0.1)):
        ctrl.on_step()
        world.step()
    assert ctrl.tasks == 1  # the wall-time delay is milliseconds: R_o starts at once
    assert all(0 <= d < 0.5 for d in ctrl.decision_times_s)


def test_shadow_fraction_flat_wall_and_levels() -> None:
    assert shadow_fraction(Terrain.flat(1000.0)) == 0.0
    walled = shadow_fraction(wall_terrain(5.0, x=50.0), radius_m=190.0, spacing_m=10.0)
    # Everything east of the wall (~a third of the disc) is hidden from L.
    assert 0.2 < walled < 0.5
    cfg = {k: ConnectivityConfig(terrain=v) for k, v in TERRAIN_LEVELS.items()}
    low = np.mean([shadow_fraction(make_scenario(cfg["low"], i).terrain) for i in range(2)])
    high = np.mean([shadow_fraction(make_scenario(cfg["high"], i).terrain) for i in range(2)])
    assert low < high


def _pds_label(lines: int, samples: int, record: str, rec_bytes: int) -> str:
    return (
        "PDS_VERSION_ID = PDS3\r\nRECORD_TYPE = FIXED_LENGTH\r\n"
        f"RECORD_BYTES = {rec_bytes}\r\n^IMAGE = {record}\r\nOBJECT = IMAGE\r\n"
        f"  LINES = {lines}\r\n  LINE_SAMPLES = {samples}\r\n  SAMPLE_TYPE = LSB_INTEGER\r\n"
        "  SAMPLE_BITS = 16\r\n  SCALING_FACTOR = 0.5 <METERS>\r\n  OFFSET = 1737400 <METERS>\r\n"
        "END_OBJECT = IMAGE\r\nEND\r\n"
    )


def test_pds3_attached_and_detached_labels(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    raw = rng.integers(-200, 200, size=(30, 40)).astype("<i2")
    # Attached: the label padded to whole records, then the raster.
    rec = 80
    head = _pds_label(30, 40, "5", rec).encode()
    assert len(head) <= 4 * rec
    img = tmp_path / "tile.img"
    img.write_bytes(head.ljust(4 * rec, b" ") + raw.tobytes())
    got = read_pds3(img)
    assert np.array_equal(got, raw.astype(float) * 0.5 + 1737400.0)
    # Detached: a .lbl beside the data file (upper-case name, as archives have).
    (tmp_path / "TILE2.IMG").write_bytes(raw.tobytes())
    lbl = tmp_path / "tile2.lbl"
    lbl.write_text(_pds_label(30, 40, '("tile2.img", 1)', 80))
    assert np.array_equal(read_pds3(lbl), got)
    assert parse_label('A = 1 <M>\nB = "x"\nEND\nC = 2')["B"] == "x"
    # load_dem flips north-up: PDS line 1 (north) becomes the last row.
    chunk = DemChunk(dem_resolution=5.0, chunk_size_x=100.0, chunk_size_y=100.0)
    np.save(tmp_path / "north_up.npy", got[::-1])  # .npy rows are taken as they are
    t = load_dem(img, chunk)
    assert np.array_equal(t.heights, load_dem(tmp_path / "north_up.npy", chunk).heights)


def test_connectivity_on_a_real_dem_file(tmp_path: Path) -> None:
    # A gentle synthetic "LOLA tile" written as PDS3: one site, waypoints differ per scenario.
    n = 241
    y, x = np.mgrid[0:n, 0:n]
    h = (np.sin(x / 15.0) + np.cos(y / 20.0)) * 2.0  # metres, < 3 deg slopes at 5 m/px
    path = tmp_path / "site.img"
    path.write_bytes(_pds_label(n, n, "2", 1024).encode().ljust(1024, b" ")
                     + np.rint(h / 0.5).astype("<i2").tobytes())  # fmt: skip
    cfg = ConnectivityConfig(scenarios=2, runs=1, duration_s=30.0, approaches=("BP", "FBA1"),
                             dem_path=path, site_size_m=1000.0)  # fmt: skip
    s0, s1 = make_scenario(cfg, 0), make_scenario(cfg, 1)
    assert s0.terrain is s1.terrain
    assert not np.array_equal(s0.waypoints, s1.waypoints)
    a = run_experiment(cfg)
    assert len(a.runs) == 4


def _strip(runs: list[RunMetrics]) -> list[dict[str, object]]:
    wall = {"decision_ms_mean", "decision_ms_max"}
    return [r.model_dump(exclude=wall) for r in runs]


def test_quick_connectivity_is_deterministic_per_seed_at_both_levels() -> None:
    for level, tp in TERRAIN_LEVELS.items():
        cfg = ConnectivityConfig(scenarios=1, runs=1, duration_s=90.0, terrain=tp,
                                 terrain_label=level, seed=1)  # fmt: skip
        a, b = run_experiment(cfg), run_experiment(cfg)
        assert _strip(a.runs) == _strip(b.runs)
        assert {r.approach for r in a.runs} == {"BP", "BP+", "FBA1", "FBA2", "FBA3"}


def _run(approach: str, scenario: int, disc: int, tasks: int) -> RunMetrics:
    return RunMetrics(approach=approach, scenario=scenario, run=0, seed=0, disconnections=disc,
                      total_distance_m=100.0, science_distance_m=50.0, tasks=tasks,
                      reachability=1.0, mean_capacity_mbps=1.0, min_capacity_mbps=1.0,
                      energy_j=1.0, decisions=1, decision_ms_mean=0.0, decision_ms_max=0.0)  # fmt: skip


def test_robust_table_exposes_one_bad_scenario() -> None:
    runs = [_run("BP", s, 18 if s == 2 else 0, 3) for s in range(5)]
    runs += [_run("BP+", s, 0, 3 + (s == 0)) for s in range(5)]
    runs += [_run("FBA1", s, 1, 3) for s in range(5)]
    rows = {(r.approach, r.metric): r for r in robust_table(runs)}
    bp = rows[("BP", "disconnections")]
    assert bp.mean.value == pytest.approx(3.6) and bp.median.value == 0.0
    assert bp.worst_share == 1.0 and bp.per_scenario == [0, 0, 18, 0, 0]
    bt = beyond_thesis(runs)
    assert bt is not None and bt.met
    assert bt.tasks_vs_bp.value == pytest.approx(0.2)
    assert bt.disconnections_vs_fba["FBA1"].value == pytest.approx(-1.0)
    assert paired_difference(runs, "BP", "FBA1", "disconnections").value == pytest.approx(2.6)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=40),
    st.sampled_from(["mean", "median"]),
    st.integers(0, 2**31),
)
def test_bootstrap_interval_properties(values: list[float], stat: str, seed: int) -> None:
    iv = bootstrap_interval(values, stat, seed, n_resamples=200)
    # Every resampled mean / median lies within the sample's range, so the interval does too.
    eps = 1e-9 * (1 + max(abs(v) for v in values))
    assert min(values) - eps <= iv.low <= iv.high <= max(values) + eps
    assert iv.n == len(values)
    again = bootstrap_interval(values, stat, seed, n_resamples=200)
    assert again == iv  # seeded: same seed, same interval


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(
        [
            ("LSB_INTEGER", 16, "<i2"),
            ("MSB_INTEGER", 16, ">i2"),
            ("LSB_UNSIGNED_INTEGER", 16, "<u2"),
            ("PC_REAL", 32, "<f4"),
            ("IEEE_REAL", 32, ">f4"),
            ("MSB_INTEGER", 32, ">i4"),
        ]
    ),
    st.integers(2, 9),
    st.integers(2, 9),
    st.floats(0.01, 10.0),
    st.integers(0, 2**31),
)
def test_pds3_round_trip_of_every_sample_type(
    kind: tuple[str, int, str], lines: int, samples: int, scale: float, seed: int
) -> None:
    import tempfile

    name, bits, dtype = kind
    raw = np.random.default_rng(seed).integers(0, 1000, size=(lines, samples)).astype(dtype)
    label = (f"PDS_VERSION_ID = PDS3\nRECORD_BYTES = 512\n^IMAGE = 2\nLINES = {lines}\n"
             f"LINE_SAMPLES = {samples}\nSAMPLE_TYPE = {name}\nSAMPLE_BITS = {bits}\n"
             f"SCALING_FACTOR = {scale!r}\nEND\n")  # fmt: skip
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "t.img"
        p.write_bytes(label.encode().ljust(512, b" ") + raw.tobytes())
        got = read_pds3(p)
    assert np.allclose(got, raw.astype(np.float64) * scale)
