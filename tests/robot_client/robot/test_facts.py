"""A robot's facts in its journal (issue 19): one fact per job record, an unchanged fact never
written again, and the one-fact records of journals written before still read back."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.robot.facts import Facts
from mob.robot_client.robot.record import Decision, JobRecord


def _writes(path: Path) -> dict[str, float]:
    with sqlite3.connect(path) as db:
        return {k: u for k, u in db.execute("SELECT key, updated FROM facts")}


def test_a_record_is_its_own_fact_and_an_unchanged_one_is_not_written(tmp_path: Path) -> None:
    path = tmp_path / "journal.sqlite"
    journal = TxnJournal(path)
    facts = Facts(journal)
    a, b = JobRecord(job_id=1, cell="8cc0d5312b103ff"), JobRecord(job_id=2)
    facts.set_job(a)
    facts.set_job(b)
    first = _writes(path)
    assert set(first) == {"job:1", "job:2"}
    facts.set_job(a)  # the same record again: nothing written
    facts.set_job(JobRecord(job_id=2, decision=Decision.BID, bids=1))  # changed: written
    second = _writes(path)
    assert second["job:1"] == first["job:1"] and second["job:2"] > first["job:2"]
    journal.close()
    # a new process reads every record back, and writes again what it has not written
    journal = TxnJournal(path)
    again = Facts(journal)
    assert again.jobs() == {1: a, 2: JobRecord(job_id=2, decision=Decision.BID, bids=1)}
    again.set_job(a)
    assert _writes(path)["job:1"] > first["job:1"]
    journal.close()


def test_records_of_an_older_journal_read_back_and_newer_ones_win(tmp_path: Path) -> None:
    journal = TxnJournal(tmp_path / "journal.sqlite")
    old = {"1": JobRecord(job_id=1, bids=1).model_dump(mode="json"),
           "3": JobRecord(job_id=3).model_dump(mode="json")}  # fmt: skip
    journal.set_fact(Facts.JOBS, old)  # how records were kept before issue 19
    facts = Facts(journal)
    facts.set_job(JobRecord(job_id=1, bids=2))
    assert facts.jobs() == {1: JobRecord(job_id=1, bids=2), 3: JobRecord(job_id=3)}
    journal.close()


@settings(max_examples=30, deadline=None)
@given(
    keys=st.lists(
        st.sampled_from(["job:", "job:1", "job:12", "jo", "job", "jobs", "x:job:1"]), max_size=12
    )
)
def test_facts_under_a_prefix_are_exactly_those_keys(keys: list[str]) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        journal = TxnJournal(Path(d) / "journal.sqlite")
        for k in keys:
            journal.set_fact(k, k)
        assert journal.facts_under("job:") == {k: k for k in keys if k.startswith("job:")}
        journal.close()
