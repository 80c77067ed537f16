"""`Books.publish_status`: a changed status is written and announced at once, an unchanged one
only every STATUS_HEARTBEAT_S (a recording mesh double; the daemon tests run the real one)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from mob.robot_client.robot import bookkeeping
from mob.robot_client.robot.bookkeeping import STATUS_EVERY_S, STATUS_HEARTBEAT_S, Books
from mob.robot_client.robot.config import DEFAULT_LANDER
from mob.robot_client.robot.executor import Frame


class _Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def monotonic(self) -> float:
        return self.t

    def time(self) -> float:
        return self.t


class _Mesh:
    def __init__(self) -> None:
        self.sent: list[Any] = []
        self.drops = SimpleNamespace(total=0, stats=dict)
        self.dropped: list[str] = []

    def publish(self, key: str, kind: str, body: Any) -> None:
        self.sent.append(body)


def _books(tmp_path: Path, mesh: _Mesh) -> Books:
    facts = SimpleNamespace(
        pos=lambda: (0.0, 0.0),
        tracked=set,
        scanned=lambda: 0,
        distance_m=lambda: 0.0,
        bids_placed=lambda: 0,
        jobs=dict,
    )
    ctx = SimpleNamespace(
        facts=facts,
        frame=Frame(DEFAULT_LANDER),
        cfg=SimpleNamespace(start=None, state_dir=tmp_path),
        ds=SimpleNamespace(name="j100_0003"),
        me=SimpleNamespace(address="ME"),
        tc=SimpleNamespace(app_id=1001),
        outages=SimpleNamespace(waiting=list),
        mesh=mesh,
    )
    return Books(ctx)  # type: ignore[arg-type]


def test_an_unchanged_status_is_rewritten_only_on_the_heartbeat(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = _Clock()
    monkeypatch.setattr(bookkeeping, "time", clock)
    mesh = _Mesh()
    books = _books(tmp_path, mesh)
    status = tmp_path / "status.json"

    def written() -> float:
        return float(json.loads(status.read_text())["updated"])

    books.publish_status()  # the first one always goes out
    assert len(mesh.sent) == 1 and status.exists()
    first = written()
    for _ in range(3):  # unchanged: neither announced nor rewritten
        clock.t += STATUS_EVERY_S
        books.publish_status()
    assert len(mesh.sent) == 1 and written() == first

    clock.t += STATUS_EVERY_S
    books.state("driving", 7)  # a change goes out at once
    books.publish_status()
    assert [(m.state, m.job_id) for m in mesh.sent] == [("idle", None), ("driving", 7)]
    assert json.loads(status.read_text())["state"] == "driving"

    books.status.peers_heard = 3  # a file-only change: rewritten, not announced
    clock.t += STATUS_EVERY_S
    books.publish_status()
    assert len(mesh.sent) == 2 and json.loads(status.read_text())["peers_heard"] == 3

    clock.t += STATUS_HEARTBEAT_S  # nothing changed, but peers must not forget us
    before = written()
    books.publish_status()
    assert len(mesh.sent) == 3 and written() > before

    books.publish_status(force=True)  # forced: at once, whatever changed
    assert len(mesh.sent) == 4
