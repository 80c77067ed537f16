"""The typed per-job record and the journal's facts in-process: enums round-trip through the
journal and `status.json` in the strings the robot always wrote (a journal written before the
types resumes), and each fact has one key."""

from __future__ import annotations

import json
from pathlib import Path

from mob.contracts.constants import FINAL_STATUSES, Status
from mob.engine.make_or_buy import DeclineReason
from mob.engine.task import TaskSpec
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.robot.executor import DriveResult
from mob.robot_client.robot.facts import Facts, IntentKeys, Purpose
from mob.robot_client.robot.record import Decision, JobRecord, Mode, Outcome
from mob.robot_client.robot.state import RobotStatusFile, read_status, write_status


def test_declined_is_one_string_on_disk_and_typed_in_memory() -> None:
    rec = JobRecord(job_id=3)
    rec.decline(DeclineReason.NO_CAMERA)
    d = rec.model_dump(mode="json")
    assert d["decision"] == rec.decision_text == "declined:no_hyperspectral_camera"
    assert "declined" not in d
    back = JobRecord.model_validate(d)
    assert back.decision is Decision.DECLINED and back.declined is DeclineReason.NO_CAMERA
    assert back.done_bidding and not back.working
    assert JobRecord.model_validate_json(rec.model_dump_json()) == back


def test_a_record_written_as_strings_reads_back_typed() -> None:
    old = {
        "job_id": 7,
        "kind": "map",
        "decision": "won",
        "mode": "buy",
        "buy_asset": 12,
        "outcome": "",
        "bids": 2,
    }
    rec = JobRecord.model_validate(old)
    assert (rec.decision, rec.mode, rec.outcome) == (Decision.WON, Mode.BUY, Outcome.OPEN)
    assert rec.working and not rec.done_bidding
    assert rec.model_dump(mode="json")["decision"] == "won"
    # the enums are strings: what `mob robot status` and the demo compare with
    assert rec.decision == "won" and rec.mode == "buy" and not rec.outcome
    fresh = JobRecord(job_id=1).model_dump(mode="json")
    assert (fresh["decision"], fresh["mode"], fresh["outcome"]) == ("", "", "")


def test_final_statuses_are_outcomes() -> None:
    assert [Outcome.of_status(s) for s in FINAL_STATUSES] == [
        Outcome.SETTLED,
        Outcome.REJECTED,
        Outcome.LIQUIDATED,
        Outcome.LAPSED,
    ]
    assert Outcome.of_status(int(Status.SETTLED)) == "settled"


def test_status_file_keeps_its_fields(tmp_path: Path) -> None:
    st = RobotStatusFile(robot="r", address="A", datasheet="r", pid=1, market=5)
    rec = JobRecord(job_id=2, decision=Decision.AT_FLOOR, mode=Mode.MAKE)
    st.jobs[2] = rec
    write_status(tmp_path, st)
    raw = json.loads((tmp_path / "status.json").read_text())
    assert raw["jobs"]["2"]["decision"] == "at_floor" and raw["jobs"]["2"]["mode"] == "make"
    assert set(raw["jobs"]["2"]) == set(JobRecord.model_fields) - {"declined"}
    assert read_status(tmp_path).jobs[2] == rec


def test_facts_round_trip_under_the_keys_the_daemon_always_used(tmp_path: Path) -> None:
    journal = TxnJournal(tmp_path / "journal.sqlite")
    try:
        facts = Facts(journal)
        assert (facts.pos(), facts.tracked(), facts.scanned(), facts.asset(1)) == (
            None,
            set(),
            0,
            0,
        )
        facts.set_pos((1.5, -2.0))
        facts.set_tracking({3, 1}, 4)
        facts.set_asset(1, 99)
        facts.set_spec(1, TaskSpec(resolution_m=0.5))
        drive = DriveResult(
            distance_m=10.0,
            time_s=5.0,
            energy_j=1.0,
            stationary_s=0.0,
            start=(0.0, 0.0),
            end=(1.0, 2.0),
            simulated=True,
        )
        facts.set_drive(1, drive)
        rec = JobRecord(job_id=1, decision=Decision.BID)
        facts.set_job(rec)
        assert journal.fact("pos") == [1.5, -2.0]
        assert (journal.fact("tracked"), journal.fact("scanned")) == ([1, 3], 4)
        assert journal.fact("asset:1") == 99 and journal.fact("exec:1")["distance_m"] == 10.0
        assert journal.fact("spec:1")["resolution_m"] == 0.5
        assert journal.fact("job:1") == rec.model_dump(mode="json")  # one fact per record
        assert facts.pos() == (1.5, -2.0) and facts.tracked() == {1, 3}
        assert facts.drive(1) == drive and facts.spec(1) == TaskSpec(resolution_m=0.5)
        assert facts.jobs() == {1: rec} and facts.drive(2) is None
    finally:
        journal.close()


def test_intent_keys() -> None:
    assert IntentKeys.bid(4, 1000, 2) == "bid:4:1000:2"
    # award / claim / liquidate: one key per 3-second bucket of the chain clock
    retried = IntentKeys.retried
    assert retried(Purpose.AWARD, 4, 301.9) == retried(Purpose.AWARD, 4, 300.0) == "award:4:100"
    assert retried(Purpose.CLAIM, 4, 303.0) == "claim:4:101"
    assert retried(Purpose.LIQUIDATE, 4, 2.0) == "liquidate:4:0"
    assert (IntentKeys.once(Purpose.BUY, 4), IntentKeys.once(Purpose.DELIVER, 4)) == (
        "buy:4",
        "deliver:4",
    )
    assert (IntentKeys.once(Purpose.WITHDRAW, 4), IntentKeys.withdraw_idle(12.7)) == (
        "withdraw:4",
        "withdraw:idle:12",
    )
