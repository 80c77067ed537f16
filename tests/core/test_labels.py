"""`core.labels`: addresses named from this machine's keys and robots, times a person reads."""

from __future__ import annotations

import json
import re
from pathlib import Path

from algosdk import account
from algosdk.logic import get_application_address
from hypothesis import given
from hypothesis import strategies as st

from mob.core.keys import write_key
from mob.core.labels import AddressBook, duration, humanize, is_epoch, short_address, utc

_UNIT = re.compile(r"^-?(\d+\.\d{1,2} s|\d+ min \d{2} s|\d+ h \d{2} min|\d+ d \d{2} h)$")


def _account() -> tuple[str, str]:
    sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
    return str(sk), str(addr)


def test_local_book_names_key_files_and_robots(tmp_path: Path) -> None:
    sk, addr = _account()
    write_key(tmp_path / "keys" / "client2.key", sk)
    (tmp_path / "keys" / "notes.key").write_text("not a mnemonic\n")  # skipped, no error
    (tmp_path / "keys" / "big.key").write_bytes(b"x" * 10_000)
    _, robot = _account()
    d = tmp_path / "robots" / "j100_0003"
    d.mkdir(parents=True)
    (d / "status.json").write_text(json.dumps({"robot": "j100_0003", "address": robot}))
    (tmp_path / "robots" / "broken").mkdir()
    (tmp_path / "robots" / "broken" / "status.json").write_text("{")
    book = AddressBook.local(tmp_path)
    assert book.names == {addr: "client2", robot: "j100_0003"}
    assert book.label(addr) == f"client2 {addr[:6]}…{addr[-6:]}"
    _, stranger = _account()
    assert book.label(stranger) == short_address(stranger)
    assert book.label(None) == "-" and book.label("not-an-address") == "not-an-address"


def test_app_accounts_are_named_by_app_id() -> None:
    book = AddressBook()
    book.add_app(1001, "Template")
    assert book.label(str(get_application_address(1001))).startswith("Template 1001 ")  # type: ignore[no-untyped-call]


def test_a_missing_home_gives_an_empty_book(tmp_path: Path) -> None:
    assert AddressBook.local(tmp_path / "nowhere").names == {}


def test_key_value_rows_name_addresses_and_read_epoch_times() -> None:
    _, addr = _account()
    book = AddressBook({addr: "j100_0005"})
    assert humanize("winner", addr, book) == f"{addr} (j100_0005)"
    assert humanize("winner", addr) == addr
    assert humanize("bid_deadline", 1_766_540_000) == "2025-12-24 01:33:20 UTC  (1766540000)"
    assert humanize("round", 1_766_540_000) == "1766540000"  # not a time field
    assert humanize("bid_deadline", 12) == "12"  # not an epoch
    assert not is_epoch("created", True)


def test_utc_and_none() -> None:
    assert utc(0) == "1970-01-01 00:00:00 UTC" and utc(None) == "-" and duration(None) == "-"


@given(st.floats(min_value=-1e9, max_value=1e9, allow_nan=False))
def test_durations_have_one_unit_form(s: float) -> None:
    assert _UNIT.match(duration(s)), duration(s)


@given(st.floats(min_value=0, max_value=1e7), st.floats(min_value=0, max_value=1e7))
def test_durations_keep_their_order_across_units(a: float, b: float) -> None:
    # a person comparing two durations by their text reaches the same order as the numbers
    def seconds(text: str) -> float:
        scale = {"s": 1, "min": 60, "h": 3600, "d": 86400}
        parts = text.split()
        return sum(float(parts[i]) * scale[parts[i + 1]] for i in range(0, len(parts), 2))

    lo, hi = sorted((a, b))
    assert seconds(duration(lo)) <= seconds(duration(hi)) + 1e-9
