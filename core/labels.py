"""Labels for tables: who an Algorand address is, and times a person reads.

Tables show an address as its first and last six characters and, when this machine knows whose
it is, its name: the key files in `$MOB_HOME/keys` (their file name), the robots' status files
(their datasheet name), and application accounts (`Template 1001`, `Job app 1019`) a command
adds. Epoch timestamps print in UTC, durations in s / min / h. `--json` output keeps the raw
values; these are for the eyes only.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

_ADDRESS = re.compile(r"^[A-Z2-7]{58}$")
#: Epoch seconds between 2001 and 2286: an int in a time field outside this is not a time.
_EPOCH_RANGE = (1_000_000_000, 10_000_000_000)
#: Field names that hold epoch seconds (the Template's deadlines, records' created/updated).
_TIME_KEY = re.compile(r"(deadline|^created$|^updated$|^started$|^ts$|_at$|_time$|timestamp)")
_MAX_KEY_BYTES = 4096  # a mnemonic file is ~200 bytes: anything larger is not one


def is_address(text: object) -> bool:
    """Whether `text` has an Algorand address's shape (58 base32 characters)."""
    return isinstance(text, str) and bool(_ADDRESS.match(text))


def short_address(addr: str) -> str:
    """`ETQBJI…AXAOGI`: enough to tell addresses apart in a table."""
    return f"{addr[:6]}…{addr[-6:]}" if len(addr) > 14 else addr


class AddressBook:
    """Names of the addresses this machine knows; `label` falls back to the short address."""

    def __init__(self, names: dict[str, str] | None = None) -> None:
        self.names: dict[str, str] = dict(names or {})

    def add(self, address: str, name: str) -> None:
        self.names.setdefault(address, name)

    def add_app(self, app_id: int, name: str) -> None:
        """An application's account, e.g. `add_app(1001, "Template")` -> `Template 1001`."""
        from algosdk.logic import get_application_address

        self.add(str(get_application_address(app_id)), f"{name} {app_id}")  # type: ignore[no-untyped-call]

    def label(self, addr: str | None) -> str:
        """`j100_0005 ETQBJI…AXAOGI`, or the short address alone, or `-` for none."""
        if not addr:
            return "-"
        if not is_address(addr):
            return addr
        name = self.names.get(addr)
        return f"{name} {short_address(addr)}" if name else short_address(addr)

    @classmethod
    def local(cls, home: Path | None = None) -> AddressBook:
        """The names under `$MOB_HOME` (key files, robot status files). Unreadable or odd
        files are skipped: a label is a courtesy, never a reason for a command to fail."""
        if home is None:
            from mob.core.settings import mob_home

            home = mob_home()
        book = cls()
        for path in _globs(home / "keys", "*.key"):
            addr = _key_address(path)
            if addr:
                book.add(addr, path.stem)
        for root in (home / "robots", home / "demo" / "market" / "robots"):
            for path in _globs(root, "*/status.json"):
                try:
                    d = json.loads(path.read_text())
                    if is_address(d.get("address")):
                        book.add(d["address"], str(d.get("robot") or path.parent.name))
                except (OSError, ValueError, AttributeError):
                    continue
        return book


def _globs(root: Path, pattern: str) -> Iterable[Path]:
    try:
        return sorted(root.glob(pattern)) if root.is_dir() else []
    except OSError:
        return []


def _key_address(path: Path) -> str | None:
    """The address of the mnemonic in `path` (no permission warning: it is only read to name
    the account in a table), or None."""
    from algosdk import account, mnemonic

    try:
        if not path.is_file() or path.stat().st_size > _MAX_KEY_BYTES:
            return None
        words = " ".join(path.read_text().split())
        sk = mnemonic.to_private_key(words)  # type: ignore[no-untyped-call]
        return str(account.address_from_private_key(sk))  # type: ignore[no-untyped-call]
    except Exception:  # not a key file: no label
        return None


def utc(ts: float | int | None) -> str:
    """`2026-12-24 01:50:03 UTC` for epoch seconds (`-` for none)."""
    if ts is None:
        return "-"
    return dt.datetime.fromtimestamp(float(ts), dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def duration(seconds: float | None) -> str:
    """`0.27 s`, `11.6 s`, `2 min 05 s`, `1 h 02 min`, `3 d 04 h` (`-` for none)."""
    if seconds is None:
        return "-"
    s = float(seconds)
    sign = "-" if s < 0 else ""
    s = abs(s)
    if s < 1:
        return f"{sign}{s:.2f} s"
    if s < 60:
        return f"{sign}{s:.1f} s"
    m, sec = divmod(round(s), 60)
    if m < 60:
        return f"{sign}{m} min {sec:02d} s"
    h, m = divmod(m, 60)
    if h < 24:
        return f"{sign}{h} h {m:02d} min"
    d, h = divmod(h, 24)
    return f"{sign}{d} d {h:02d} h"


def is_epoch(key: str, value: object) -> bool:
    """Whether `value` under field `key` is an epoch timestamp (by name and range)."""
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and _EPOCH_RANGE[0] <= value < _EPOCH_RANGE[1]
        and bool(_TIME_KEY.search(key.lower()))
    )


def humanize(key: str, value: Any, book: AddressBook | None = None) -> str:
    """One value of a key/value table as a person reads it: an address with its name when
    known, an epoch time in UTC next to its raw value, everything else as it is."""
    if is_address(value):
        name = (book or AddressBook()).names.get(value)
        return f"{value} ({name})" if name else str(value)
    if is_epoch(key, value):
        return f"{utc(value)}  ({value})"
    return str(value)
