"""Is this file a sound SQLite database? Asked before a journal, an index or a ledger is used.

A damaged database that is opened anyway fails later, far from its cause (a bare Go stack line
from the evaluator, a `malformed` error in the middle of a sync), or worse is written to. So
every SQLite file the project keeps is checked on open: the header, then `PRAGMA quick_check`
(every page and index, without the cross-checks of `integrity_check`) for files up to
`QUICK_CHECK_MAX_BYTES`, and a read of the schema above that, where a full scan would cost
seconds on every start.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from mob.core.errors import CorruptFileError

QUICK_CHECK_MAX_BYTES = 256 * 2**20
SQLITE_MAGIC = b"SQLite format 3\x00"


def database_problem(path: Path | str) -> str | None:
    """Why `path` is not a usable SQLite database, or None when it is (or does not exist
    yet, or is empty: SQLite makes a new database of it)."""
    p = Path(path)
    if not p.exists():
        return None
    if p.is_dir():
        return "is a directory, not a database file"
    try:
        with p.open("rb") as f:
            head = f.read(len(SQLITE_MAGIC))
        size = p.stat().st_size
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    if not head:
        return None
    if head != SQLITE_MAGIC:
        return "is not an SQLite database"
    try:
        conn = sqlite3.connect(p, timeout=30)
        try:
            if size <= QUICK_CHECK_MAX_BYTES:
                # SQLite's report spans lines ("*** in database main ***\nPage 3: ..."): one
                # line, the way every error is shown
                rows = [
                    " ".join(str(r[0]).split())
                    for r in conn.execute("PRAGMA quick_check(3)").fetchall()
                ]
                if rows != ["ok"]:
                    return "is damaged (" + "; ".join(rows) + ")"
            else:
                conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        return f"is damaged ({' '.join(str(exc).split())})"
    return None


def check_database(path: Path | str, what: str = "database") -> None:
    """Raise `CorruptFileError` naming `what` and `path` when `database_problem` finds one."""
    why = database_problem(path)
    if why is not None:
        raise CorruptFileError(
            f"{what} {path} {why}; move it aside (or restore a backup) and start again"
        )
