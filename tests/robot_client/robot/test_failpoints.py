"""The fault switch in-process: `DaemonConfig.fault` arms at most one failpoint, `hit` tells
it, `crash` exits with the SIGKILL status (once per key when asked, remembered in the
journal's facts so a restarted daemon does not crash again)."""

from __future__ import annotations

from pathlib import Path
from typing import get_args

import pytest

from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.robot.config import Fault
from mob.robot_client.robot.facts import Facts
from mob.robot_client.robot.failpoints import CRASH_STATUS, Failpoint, Failpoints


class Exited(Exception):
    pass


def _exit(status: int) -> None:
    raise Exited(status)


def test_every_configured_fault_is_a_failpoint() -> None:
    assert {f.value for f in Failpoint} == set(get_args(Fault)) - {"none"}


def test_none_arms_nothing() -> None:
    fp = Failpoints("none", exit=_exit)
    assert fp.armed is None
    for name in Failpoint:
        assert not fp.hit(name)
        fp.crash(name, "never")  # does not exit


@pytest.mark.parametrize("fault", [f.value for f in Failpoint])
def test_one_fault_arms_its_failpoint_only(fault: Fault) -> None:
    fp = Failpoints(fault, exit=_exit)
    assert [n for n in Failpoint if fp.hit(n)] == [Failpoint(fault)]
    for other in Failpoint:
        if other.value != fault:
            fp.crash(other, "not armed")
    with pytest.raises(Exited) as exc:
        fp.crash(Failpoint(fault), "armed")
    assert exc.value.args == (CRASH_STATUS,)


def test_once_only_crash_is_remembered_across_restarts(tmp_path: Path) -> None:
    journal = TxnJournal(tmp_path / "journal.sqlite")
    try:
        fp = Failpoints("crash-after-buy", Facts(journal), exit=_exit)
        with pytest.raises(Exited):
            fp.crash(Failpoint.CRASH_AFTER_BUY, "after buying", once="buy:1")
        # the restarted daemon (a new Failpoints on the same journal) goes on
        again = Failpoints("crash-after-buy", Facts(journal), exit=_exit)
        again.crash(Failpoint.CRASH_AFTER_BUY, "after buying", once="buy:1")
        assert journal.fact("fault:buy:1") is True
        with pytest.raises(Exited):  # another job: crashes once more
            again.crash(Failpoint.CRASH_AFTER_BUY, "after buying", once="buy:2")
    finally:
        journal.close()


def test_once_only_crash_needs_a_store() -> None:
    with pytest.raises(ValueError, match="store"):
        Failpoints("crash-after-buy", exit=_exit).crash(
            Failpoint.CRASH_AFTER_BUY, "x", once="buy:1"
        )
