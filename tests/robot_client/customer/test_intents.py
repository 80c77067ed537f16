"""`Intents.attempt` after a refusal whose cause is not readable yet (a test double for the
chain's answer beside the real-node tests of the same steps in test_order_resume.py)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest

from mob.robot_client.chain.journal import Intent, TxnJournal
from mob.robot_client.customer.intents import REFUSAL_SETTLE_S, Intents
from mob.robot_client.errors import OrderError


class _Refused(Intents):
    """Every group is refused by `rule` (default `job_open`, as a client's award is when the
    winner's own award of the same block got there first), from send `ok_from` on confirmed."""

    def __init__(
        self, journal: TxnJournal, rule: str = "job_open", ok_from: int = 0, algod: object = None
    ) -> None:
        super().__init__(algod, journal, None)  # type: ignore[arg-type]
        self.refused_by, self.ok_from = rule, ok_from
        self.sent = 0
        self.sent_at: list[float] = []

    def act(
        self,
        key: str,
        purpose: str,
        build: Callable[[], object],
        meta: dict[str, object] | None = None,
    ) -> Intent:
        self.sent += 1
        self.sent_at.append(time.monotonic())
        state = "confirmed" if self.ok_from and self.sent >= self.ok_from else "failed"
        return Intent(key, purpose, state, b"", [], 0, None, self.refused_by, meta or {})  # type: ignore[arg-type]

    def rule(self, intent: Intent) -> str | None:
        return self.refused_by


def _readable_after(delay_s: float) -> Callable[[], bool]:
    at = time.monotonic() + delay_s
    return lambda: time.monotonic() >= at


def test_a_refusal_whose_cause_shows_up_a_moment_later_is_the_step_done(tmp_path: Path) -> None:
    intents = _Refused(TxnJournal(tmp_path / "j.sqlite"))
    got = intents.attempt(
        "award:7",
        "award",
        lambda: None,
        job_id=7,
        done=_readable_after(0.6),  # type: ignore[arg-type, return-value]
    )
    assert got is None and intents.sent == 1  # done by the rival's award, not signed again


def test_a_refusal_whose_cause_never_shows_up_names_the_rule(tmp_path: Path) -> None:
    intents = _Refused(TxnJournal(tmp_path / "j.sqlite"))
    t0 = time.monotonic()
    with pytest.raises(OrderError, match="job_open"):
        intents.attempt("award:7", "award", lambda: None, job_id=7, done=lambda: False)  # type: ignore[arg-type, return-value]
    assert REFUSAL_SETTLE_S <= time.monotonic() - t0 < REFUSAL_SETTLE_S + 2.0
    assert intents.sent == 1


class _Chain:
    """`status()` of a node that makes its next block `after_s` from now."""

    def __init__(self, after_s: float) -> None:
        self.at = time.monotonic() + after_s

    def status(self) -> dict[str, int]:
        return {"last-round": 5 if time.monotonic() < self.at else 6}


def test_a_step_the_clock_refused_is_sent_again_only_after_the_next_block(tmp_path: Path) -> None:
    """Every evaluation of the same block refuses it again (each a whole evaluator run on a
    loaded node): the retry waits for a new block, here 1.5 s away, not the 0.5 s pause."""
    intents = _Refused(
        TxnJournal(tmp_path / "j.sqlite"), "expire_after_deadline", ok_from=2, algod=_Chain(1.5)
    )
    t0 = time.monotonic()
    got = _clock_step(intents, "expire", 7)
    assert got is not None and got.state == "confirmed" and intents.sent == 2
    assert intents.sent_at[1] - t0 >= 1.5


def _clock_step(intents: Intents, purpose: str, job_id: int) -> Intent | None:
    """One step that the chain's clock refuses (`<purpose>_after_deadline`) until it does not."""
    return intents.attempt(
        f"{purpose}:{job_id}",
        purpose,
        lambda: None,  # type: ignore[arg-type, return-value]
        job_id=job_id,
        retry_rule=f"{purpose}_after_deadline",
    )


class _Slow(_Refused):
    """Each send takes `send_s` before its answer (a loaded node's batch of reruns)."""

    def __init__(self, journal: TxnJournal, send_s: float, **kw: object) -> None:
        super().__init__(journal, **kw)  # type: ignore[arg-type]
        self.send_s = send_s

    def act(self, *args: object, **kw: object) -> Intent:
        time.sleep(self.send_s)
        return super().act(*args, **kw)  # type: ignore[arg-type]


def test_a_clock_refusal_after_a_slow_send_is_still_retried(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The clock's lag is timed from its first refusal: a send that itself took longer than
    TIME_RULE_WAIT_S (here 0.3 s against 0.2 s) still gets its retry, and it confirms."""
    import mob.robot_client.customer.intents as mod

    monkeypatch.setattr(mod, "TIME_RULE_WAIT_S", 0.2)
    monkeypatch.setattr(mod, "NEXT_BLOCK_WAIT_S", 0.1)
    intents = _Slow(
        TxnJournal(tmp_path / "j.sqlite"),
        0.3,
        rule="award_after_deadline",
        ok_from=2,
        algod=_Chain(0.0),
    )
    got = _clock_step(intents, "award", 7)
    assert got is not None and got.state == "confirmed" and intents.sent == 2
    # and a clock that never catches up still ends in one line naming the rule
    never = _Slow(
        TxnJournal(tmp_path / "k.sqlite"), 0.05, rule="award_after_deadline", algod=_Chain(0.0)
    )
    with pytest.raises(OrderError, match="award_after_deadline"):
        _clock_step(never, "award", 8)
    assert never.sent >= 2
