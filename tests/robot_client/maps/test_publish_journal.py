"""The publishing journal: durable, latest record wins, torn last line tolerated."""

from __future__ import annotations

from pathlib import Path

import pytest

from mob.robot_client.errors import PublishError
from mob.robot_client.maps.publish_journal import PublishJournal, PublishRecord, intent_key


def _rec(key: str = "k") -> PublishRecord:
    return PublishRecord(
        key=key, stage="intent", genesis_hash="g", provider="p", cell="c", kind="map", map_cid="m"
    )


def test_latest_record_wins_across_reopen(tmp_path: Path) -> None:
    j = PublishJournal(tmp_path / "j.jsonl")
    r = j.write(_rec())
    j.advance(r, "pinned")
    j.write(_rec("other"))
    again = PublishJournal(tmp_path / "j.jsonl")
    got = again.get("k")
    assert got is not None and got.stage == "pinned"
    assert {x.key for x in again.records()} == {"k", "other"}
    assert len((tmp_path / "j.jsonl").read_text().splitlines()) == 3


def test_torn_last_line_is_ignored_but_corruption_is_not(tmp_path: Path) -> None:
    p = tmp_path / "j.jsonl"
    PublishJournal(p).write(_rec())
    with p.open("a") as f:
        f.write('{"key": "k", "stage": "min')  # crash mid-write
    j = PublishJournal(p)
    got = j.get("k")
    assert got is not None and got.stage == "intent"
    # the next record gets a line of its own: the journal still reads after the torn line
    j.write(_rec("after"))
    again = PublishJournal(p)
    assert again.get("after") is not None and again.get("k") is not None
    p.write_text("garbage\n" + _rec().model_dump_json() + "\n")
    with pytest.raises(PublishError, match="line 1"):
        PublishJournal(p)


@pytest.mark.parametrize("text", ["hello\n", "hello", "a,b,c\n1,2,3\n", "{not json}\n"])
def test_another_file_given_as_the_journal_is_refused_and_left_alone(
    tmp_path: Path, text: str
) -> None:
    p = tmp_path / "notes.txt"
    p.write_text(text)
    with pytest.raises(PublishError, match="not a publish record"):
        PublishJournal(p)
    assert p.read_text() == text


def test_intent_key_separates_networks_and_maps() -> None:
    base = intent_key("g", "p", "c", "map", "m")
    assert base != intent_key("g2", "p", "c", "map", "m")
    assert base != intent_key("g", "p", "c", "map", "m2")
    assert base == intent_key("g", "p", "c", "map", "m")
