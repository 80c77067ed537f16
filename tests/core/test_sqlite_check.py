"""Every SQLite file the project keeps is checked on open (issue 14, item 5): a damaged journal,
block index or ledger is named in one line and never used; a sound or new one opens."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mob.core.errors import CorruptFileError
from mob.core.sqlite_check import SQLITE_MAGIC, check_database, database_problem
from mob.localnet.blockindex import BlockIndex
from mob.localnet.errors import NodeStateError
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.errors import JournalError
from mob.robot_client.health.failure_policy import classify


def _db(path: Path, rows: int = 2000) -> Path:
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE t (k INTEGER PRIMARY KEY, v TEXT)")
        db.execute("CREATE INDEX tv ON t (v)")
        db.executemany("INSERT INTO t VALUES (?, ?)", [(i, f"value {i}" * 5) for i in range(rows)])
    return path


def _damage(path: Path) -> None:
    """Overwrite pages in the middle of the file (a torn write, a bad sector)."""
    data = bytearray(path.read_bytes())
    assert len(data) > 5 * 4096
    data[2 * 4096 : 4 * 4096] = b"\xa5" * (2 * 4096)
    path.write_bytes(bytes(data))


def test_sound_new_and_empty_files_pass(tmp_path: Path) -> None:
    assert database_problem(_db(tmp_path / "ok.sqlite")) is None
    assert database_problem(tmp_path / "missing.sqlite") is None  # SQLite creates it
    (tmp_path / "empty.sqlite").write_bytes(b"")
    assert database_problem(tmp_path / "empty.sqlite") is None


def test_garbage_a_directory_and_damaged_pages_are_named(tmp_path: Path) -> None:
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database" * 100)
    assert database_problem(junk) == "is not an SQLite database"
    (tmp_path / "dir.sqlite").mkdir()
    assert "directory" in str(database_problem(tmp_path / "dir.sqlite"))
    bad = _db(tmp_path / "bad.sqlite")
    _damage(bad)
    why = str(database_problem(bad))
    assert why.startswith("is damaged") and "\n" not in why  # one line, like every error
    with pytest.raises(CorruptFileError, match=r"^audit index .*bad\.sqlite is damaged"):
        check_database(bad, "audit index")


@settings(max_examples=25, deadline=None)
@given(st.binary(min_size=1, max_size=4096))
def test_arbitrary_bytes_are_a_database_or_named_never_a_crash(
    tmp_path_factory: pytest.TempPathFactory, blob: bytes
) -> None:
    p = tmp_path_factory.mktemp("blob") / "x.sqlite"
    p.write_bytes(blob)
    why = database_problem(p)
    assert why is None or why.startswith(("is not", "is damaged"))
    p.write_bytes(SQLITE_MAGIC + blob)  # the right magic, then anything
    why = database_problem(p)
    assert why is None or why.startswith("is damaged")


def test_a_damaged_journal_is_refused_as_unhealable_and_left_as_it_was(tmp_path: Path) -> None:
    p = tmp_path / "journal.sqlite"
    j = TxnJournal(p)
    for i in range(400):
        j.set_fact(f"f{i}", {"pad": "x" * 200})
    j.close()
    _damage(p)
    before = p.read_bytes()
    with pytest.raises(JournalError, match="unreadable") as err:
        TxnJournal(p)
    fault = classify(err.value)
    assert fault is not None and not fault.transient and "journal is corrupt" in fault.reason
    assert p.read_bytes() == before


def test_a_damaged_block_index_is_named(tmp_path: Path) -> None:
    p = tmp_path / "blocks.sqlite"
    p.write_bytes(b"\0" * 8192)
    with pytest.raises(CorruptFileError, match="block index"):
        BlockIndex(p)


def test_the_localnet_refuses_a_ledger_the_evaluator_cannot_read(tmp_path: Path) -> None:
    from mob.localnet.node import LocalnetNode

    node = LocalnetNode(tmp_path / "ln")
    tracker = node.evaluator.tracker_db
    node.close()
    _damage(tracker)
    with pytest.raises(
        NodeStateError, match=r"ledger file .*tracker.* is damaged.*mob localnet reset"
    ):
        LocalnetNode(tmp_path / "ln")
    with pytest.raises(NodeStateError) as err:
        LocalnetNode(tmp_path / "ln")
    assert "\n" not in str(err.value)
