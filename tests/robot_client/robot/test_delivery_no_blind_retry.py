"""A delivery that cannot succeed is never retried blindly (issue 20): the robot checks it
holds the NFT before signing; a stale asset it did not mint for the job is forgotten so the job's
own map is minted, anything else - and a refused or repeatedly failing delivery - makes it give
up once, with the reason in the log and in its journal."""

from __future__ import annotations

import logging
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import h3
import pytest

from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.robot import delivery as delivery_mod
from mob.robot_client.robot.delivery import MAX_DELIVER_ATTEMPTS, Delivery
from mob.robot_client.robot.facts import Facts
from mob.robot_client.robot.record import JobRecord, Mode

CELL = "8c754e649929dff"
JOB = 7
ASSET = 77


class _Market:
    def __init__(self, outcome: Any = None) -> None:
        self.calls = 0
        self.outcome = outcome

    def send(self, key: str, purpose: Any, build: Any, meta: Any = None) -> Any:
        self.calls += 1
        if isinstance(self.outcome, Exception):
            raise self.outcome
        return self.outcome

    def events(self, intent: Any) -> list[dict[str, Any]]:
        return []


class _Books:
    def __init__(self) -> None:
        self.saved: list[JobRecord] = []

    def state(self, *_a: Any) -> None:
        pass

    def save_record(self, rec: JobRecord) -> None:
        self.saved.append(rec)


def _delivery(tmp_path: Path, market: _Market) -> tuple[Delivery, Facts]:
    journal = TxnJournal(tmp_path / "journal.sqlite")
    facts = Facts(journal)
    ctx = SimpleNamespace(
        journal=journal, facts=facts, market=market, algod=None, me=SimpleNamespace(address="ME")
    )
    return Delivery(ctx, _Books()), facts  # type: ignore[arg-type]


def _run(d: Delivery, mode: Mode) -> JobRecord:
    rec = JobRecord(job_id=JOB, mode=mode, job_app=1000)
    st = SimpleNamespace(cell=h3.str_to_int(CELL), kind=0, app_id=1000, price=1)
    d._execute(JOB, rec, None, st)  # type: ignore[arg-type]
    return rec


def test_nft_not_held_gives_up_once_with_the_reason(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(delivery_mod, "asset_holding", lambda *_a: 0)
    market = _Market()
    d, facts = _delivery(tmp_path, market)
    facts.set_asset(JOB, ASSET)
    facts.set_minted(JOB, ASSET)  # the job's own NFT, gone: never mint twice for one job
    with caplog.at_level(logging.ERROR):
        _run(d, Mode.MAKE)
    assert market.calls == 0  # nothing signed that the ledger must refuse
    assert "no longer held" in facts.gave_up(JOB)
    assert [r.message for r in caplog.records if "giving up" in r.message] == [
        f"job {JOB}: giving up the delivery: asset {ASSET} minted for this job is no longer held "
        "(the client liquidates at the deadline)"
    ]


def test_stale_asset_not_minted_for_the_job_is_replanned(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The asset fact names an NFT not minted for this job (the pre-fix reuse of a previous
    job's map): it is forgotten, so the next look mints the job's own map."""
    monkeypatch.setattr(delivery_mod, "asset_holding", lambda *_a: 0)
    market = _Market()
    d, facts = _delivery(tmp_path, market)
    facts.set_asset(JOB, ASSET)
    rec = _run(d, Mode.MAKE)
    assert market.calls == 0 and facts.asset(JOB) == 0 and rec.asset_id == 0
    assert facts.gave_up(JOB) == ""


def test_bought_nft_not_held_gives_up(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(delivery_mod, "asset_holding", lambda *_a: 0)
    market = _Market()
    d, facts = _delivery(tmp_path, market)
    facts.set_asset(JOB, ASSET)
    _run(d, Mode.BUY)
    assert market.calls == 0 and "bought for this job" in facts.gave_up(JOB)


def test_failing_delivery_is_tried_a_bounded_number_of_times(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(delivery_mod, "asset_holding", lambda *_a: 1)
    market = _Market(RuntimeError("logic eval error: underflow"))
    d, facts = _delivery(tmp_path, market)
    facts.set_asset(JOB, ASSET)
    for _ in range(MAX_DELIVER_ATTEMPTS):
        assert facts.gave_up(JOB) == ""
        _run(d, Mode.MAKE)
    assert market.calls == MAX_DELIVER_ATTEMPTS
    assert "underflow" in facts.gave_up(JOB)


def test_refused_delivery_gives_up(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(delivery_mod, "asset_holding", lambda *_a: 1)
    market = _Market(SimpleNamespace(state="failed", error="overspend"))
    d, facts = _delivery(tmp_path, market)
    facts.set_asset(JOB, ASSET)
    _run(d, Mode.MAKE)
    assert market.calls == 1 and "overspend" in facts.gave_up(JOB)


def test_a_robot_restarted_after_the_job_closed_finds_its_nft_in_its_journal(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Killed right after delivering, the record had no asset yet while the journal's facts
    had it; restarted after the client closed the job (CI run 9's `robot x delivered` cell),
    the robot tells where its NFT went instead of reporting `closed`."""
    d, facts = _delivery(tmp_path, _Market())
    facts.set_asset(JOB, ASSET)
    held = {("CLIENT", ASSET): 1}
    monkeypatch.setattr(
        delivery_mod, "asset_holding", lambda _a, who, asset: held.get((who, asset))
    )
    rec = JobRecord(job_id=JOB, client="CLIENT")
    assert d._closed_outcome(rec).value == "settled" and rec.asset_id == ASSET
    held = {("ME", ASSET): 1}  # rejected: the NFT came back to us
    assert d._closed_outcome(JobRecord(job_id=JOB, client="CLIENT")).value == "rejected"
    held = {}
    assert d._closed_outcome(JobRecord(job_id=JOB)).value == "closed"  # nowhere we can tell
    assert d._closed_outcome(JobRecord(job_id=JOB + 1)).value == "closed"  # nothing delivered
