"""Scenario validation, run naming, the Earth link's blackout schedule and the agreement of
the emulator's per-pair loss with the offline radio model (no root needed)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from mob.simulation.emulation.radio_link import LinkModel
from mob.simulation.emulation.scenario import (
    Blackout,
    EarthLinkSpec,
    HostSpec,
    MeshScenario,
    Ridge,
    TerrainSpec,
    line_scenario,
    load_scenario,
    resolve,
)
from mob.simulation.errors import SimulationParameterError


def test_line_scenario_resolves_distinct_names_and_addresses(tmp_path: Path) -> None:
    scn = line_scenario(100.0, 5, earth=EarthLinkSpec())
    run = resolve(scn, tmp_path / "a")
    assert [h.mesh_ip for h in run.hosts if h.mesh_ip] == [f"10.77.0.{i}" for i in range(1, 6)]
    ground = run.host("ground")
    assert ground.mesh_ip is None and ground.earth_ip == "10.78.0.2"
    assert run.host("h0").earth_ip == "10.78.0.1"
    names = [h.netns for h in run.hosts] + [
        t for h in run.hosts for t in (h.mesh_tap, h.earth_tap) if t
    ]
    assert len(set(names)) == len(names)  # every namespace and device name is distinct
    assert all(len(t) <= 15 for h in run.hosts for t in (h.mesh_tap, h.earth_tap) if t)
    other = resolve(scn, tmp_path / "b")
    assert other.run_id != run.run_id
    assert {h.netns for h in other.hosts}.isdisjoint({h.netns for h in run.hosts})


@pytest.mark.parametrize(
    ("hosts", "field"),
    [
        ([{"name": "a"}], "at least two"),
        ([{"name": "a"}, {"name": "a"}], "duplicate"),
        ([{"name": "A1"}, {"name": "b"}], "name"),
        ([{"name": "toolongname"}, {"name": "b"}], "name"),
        ([{"name": "a", "role": "lander"}, {"name": "b", "role": "lander"}], "one lander"),
        ([{"name": "a"}, {"name": "g", "role": "ground"}], "ground station needs a lander"),
        ([{"name": "a", "x": float("nan")}, {"name": "b"}], "finite"),
        ([{"name": "a", "role": "pilot"}, {"name": "b"}], "role"),
    ],
)
def test_bad_scenarios_are_refused_naming_the_problem(hosts: list[dict], field: str) -> None:
    with pytest.raises(ValidationError) as exc:
        MeshScenario.model_validate({"hosts": hosts})
    assert field in str(exc.value)


def test_scenario_files_toml_and_json(tmp_path: Path) -> None:
    toml = tmp_path / "s.toml"
    toml.write_text(
        'name = "ridge"\nseed = 3\n[[hosts]]\nname = "lander"\nrole = "lander"\n'
        '[[hosts]]\nname = "r1"\nx = 90.0\n[earth]\ndelay_s = 1.0\n'
        "[[earth.blackouts]]\nstart_s = 5\nduration_s = 2\n"
    )
    scn = load_scenario(toml)
    assert scn.seed == 3 and scn.host("r1").x == 90.0 and scn.earth is not None
    assert scn.earth.schedule(scn.seed) == [(5.0, 7.0)]
    js = tmp_path / "s.json"
    js.write_text(json.dumps(scn.model_dump(mode="json")))
    assert load_scenario(js) == scn
    bad = tmp_path / "bad.toml"
    bad.write_text("hosts = [")
    with pytest.raises(SimulationParameterError, match="does not parse"):
        load_scenario(bad)
    with pytest.raises(SimulationParameterError, match="no host named"):
        scn.host("nobody")


def test_blackout_schedule_is_seeded_sorted_and_merged() -> None:
    spec = EarthLinkSpec(
        blackouts=[Blackout(start_s=100, duration_s=50), Blackout(start_s=120, duration_s=10)],
        random_blackouts_per_hour=30,
        random_blackout_mean_s=10,
    )
    a = spec.schedule(seed=7, horizon_s=3600)
    assert a == spec.schedule(seed=7, horizon_s=3600)
    assert a != spec.schedule(seed=8, horizon_s=3600)
    assert all(s < e for s, e in a)
    assert all(a[k][1] < a[k + 1][0] for k in range(len(a) - 1))  # disjoint, in order
    assert any(s <= 100 and e >= 150 for s, e in a)  # the scheduled one survives merging
    assert 10 <= len(a) <= 60  # ~30 per hour


def test_link_model_agrees_with_the_offline_radio_model() -> None:
    scn = line_scenario(100.0, 4)
    model = LinkModel(scn)
    pos = [(0.0, 0.0), (100.0, 0.0), (200.0, 0.0), (300.0, 0.0)]
    table = model.table(pos)
    pairs = model.losses(pos)
    assert [(p.a, p.b) for p in pairs] == list(zip(table.i.tolist(), table.j.tolist(), strict=True))
    assert [p.up for p in pairs] == table.up.tolist()
    up = {(p.a, p.b) for p in pairs if p.up}
    assert up == {(0, 1), (1, 2), (2, 3)}  # neighbours only: 100 m in range, 200 m not
    tx = model.tx_dbm[0]
    thr = scn.radio.threshold_dbm
    for p in pairs:
        if p.up:  # ns-3 receives tx - loss = the model's power, above its sensitivity
            assert math.isclose(tx - p.loss_db, p.rx_dbm, abs_tol=1e-9) and p.rx_dbm >= thr
        else:
            assert tx - p.loss_db < thr


def test_a_ridge_cuts_the_link_it_stands_across() -> None:
    ridge = Ridge(x0=50.0, y0=-30.0, x1=50.0, y1=30.0, height_m=15.0, width_m=6.0)
    scn = MeshScenario(
        hosts=[HostSpec(name="a", role="lander"), HostSpec(name="b", x=100.0)],
        terrain=TerrainSpec(kind="flat", size_m=400.0, ridges=[ridge]),
    )
    model = LinkModel(scn)
    (blocked,) = model.losses([(0.0, 0.0), (100.0, 0.0)])
    assert not blocked.los and not blocked.up
    assert blocked.loss_db >= scn.wifi.nlos_loss_db
    (clear,) = model.losses([(0.0, 0.0), (0.0, 100.0)])  # around the ridge's end
    assert clear.los and clear.up


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-400, 400), st.floats(-400, 400)), min_size=2, max_size=6))
def test_pair_up_iff_model_power_clears_threshold_on_flat_ground(
    pos: list[tuple[float, float]],
) -> None:
    hosts = [HostSpec(name=f"h{i}", role="lander" if i == 0 else "robot") for i in range(len(pos))]
    scn = MeshScenario(hosts=hosts, terrain=TerrainSpec(kind="flat", size_m=1000.0))
    model = LinkModel(scn)
    pairs = model.losses(pos)
    assert len(pairs) == len(pos) * (len(pos) - 1) // 2
    for p in pairs:
        d = float(np.hypot(pos[p.a][0] - pos[p.b][0], pos[p.a][1] - pos[p.b][1]))
        assert p.up == (p.rx_dbm >= scn.radio.threshold_dbm)  # flat: nothing blocks the ray
        assert 0 <= p.loss_db <= 500
        if d > 1.0 and p.up:
            assert p.loss_db > 0
