"""Listen before bidding: which bids wait behind a rival's announced one, for how long, and
what a flood of fake intents can (not) do."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from algosdk import account
from hypothesis import given
from hypothesis import strategies as st

from mob.contracts.clients.template_client import min_step
from mob.robot_client.mesh.transport import (
    BidIntent,
    MessageRejected,
    Verifier,
    sign_message,
)
from mob.robot_client.robot import bid_intents
from mob.robot_client.robot.bid_intents import BidIntents

MARKET = 1001
ME = "ME" + "A" * 56
RIVAL = "RIVAL" + "B" * 53


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def step(p: int) -> int:
    return min_step(p, 300, 1_000)  # 3 %, at least 0.001 Algo


def intents(clock: Clock, hold_s: float = 3.0) -> BidIntents:
    return BidIntents(ME, MARKET, hold_s, clock=clock)


def hear(bi: BidIntents, sender: str, job: int, count: int, price: int) -> None:
    body = BidIntent(market=MARKET, job_id=job, bid_count=count, price_microalgo=price)
    bi.heard(SimpleNamespace(sender=sender), body)


def test_a_bid_the_rivals_would_make_refused_waits_until_the_state_moves() -> None:
    clock = Clock()
    bi = intents(clock)
    hear(bi, RIVAL, 7, 4, 1_000_000)
    assert bi.hold(7, 4, 1_000_000, step) is not None  # the same price: refused behind it
    assert bi.hold(7, 4, 1_000_000 - step(1_000_000) + 1, step) is not None  # not a step under
    assert bi.hold(7, 4, 1_000_000 - step(1_000_000), step) is None  # a step under: valid after
    assert bi.hold(7, 5, 1_000_000, step) is None  # the rival's bid landed: a new state
    assert bi.hold(8, 4, 1_000_000, step) is None  # another job
    assert bi.holds == 1


def test_a_hold_lasts_at_most_hold_s_once_per_state_whatever_is_heard() -> None:
    clock = Clock()
    bi = intents(clock, hold_s=3.0)
    hear(bi, RIVAL, 7, 0, 500_000)
    assert bi.hold(7, 0, 600_000, step) is not None
    clock.t += 2.0
    for k in range(50):  # a flood of fresh fakes from many keys in the same state
        hear(bi, f"FAKE{k:02d}" + "C" * 52, 7, 0, 400_000)
    assert bi.hold(7, 0, 600_000, step) is not None
    clock.t += 1.01
    assert bi.hold(7, 0, 600_000, step) is None  # 3 s after the first hold: send
    hear(bi, RIVAL, 7, 0, 300_000)
    assert bi.hold(7, 0, 600_000, step) is None  # never a second hold in one state
    assert bi.holds == 1


def test_stale_own_and_foreign_market_intents_do_not_hold() -> None:
    clock = Clock()
    bi = intents(clock)
    hear(bi, ME, 7, 0, 1_000)  # our own, echoed by the router
    assert bi.hold(7, 0, 5_000, step) is None
    hear(bi, RIVAL, 7, 0, 1_000)
    clock.t += 3.5
    assert bi.hold(7, 0, 5_000, step) is None  # older than hold_s: that bid was refused or lost
    with pytest.raises(MessageRejected, match="market"):
        bi.heard(
            SimpleNamespace(sender=RIVAL),
            BidIntent(market=MARKET + 1, job_id=7, bid_count=0, price_microalgo=1_000),
        )


def test_memory_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bid_intents, "MAX_JOBS", 50)
    monkeypatch.setattr(bid_intents, "MAX_RIVALS", 4)
    clock = Clock()
    bi = intents(clock)
    for job in range(1, 200):
        for k in range(10):
            hear(bi, f"R{k}" + "D" * 56, job, 0, 10_000 + k)
        bi.hold(job, 0, 20_000, step)
    assert len(bi._heard) <= 50 and all(len(v) <= 4 for v in bi._heard.values())
    assert len(bi._held) <= 50
    assert bi.hold(199, 0, 20_000, step) is not None  # the newest job is remembered


@given(
    rival=st.integers(min_value=1, max_value=10**12),
    mine=st.integers(min_value=1, max_value=10**12),
    count=st.integers(min_value=0, max_value=1000),
)
def test_holds_exactly_the_bids_the_contract_would_refuse_after_the_rival(
    rival: int, mine: int, count: int
) -> None:
    bi = intents(Clock())
    hear(bi, RIVAL, 3, count, rival)
    refused_after_rival = mine > rival - step(rival)  # the Template's undercut rule
    assert (bi.hold(3, count, mine, step) is not None) == refused_after_rival


def test_every_message_kind_has_a_key_and_a_body() -> None:
    from typing import get_args

    from mob.robot_client.mesh.transport import BODY_TYPES, MessageKind, key_expr

    for kind in get_args(MessageKind):
        assert key_expr(MARKET, kind, 1).startswith(f"mob/v1/{MARKET}/") and kind in BODY_TYPES


def test_an_intent_is_a_signed_mesh_message_with_checked_fields() -> None:
    sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
    body = BidIntent(market=MARKET, job_id=3, bid_count=2, price_microalgo=9)
    env, back = Verifier().verify(sign_message("intent", body, sk), "intent")
    assert env.sender == addr and back == body
    with pytest.raises(ValueError):
        BidIntent(market=MARKET, job_id=3, bid_count=-1, price_microalgo=9)
    with pytest.raises(MessageRejected):  # a bid notice is not an intent
        Verifier().verify(sign_message("intent", body, sk), "bid")


def test_rivals_are_who_announced_on_the_job_newest_first_each_once() -> None:
    clock = Clock()
    bi = intents(clock)
    other = "OTHER" + "C" * 53
    assert bi.rivals(7) == []
    hear(bi, RIVAL, 7, 0, 900)
    hear(bi, other, 7, 0, 950)
    hear(bi, other, 8, 0, 800)  # another job
    hear(bi, ME, 7, 0, 700)  # our own echo is not heard
    hear(bi, RIVAL, 7, 1, 850)
    assert bi.rivals(7) == [RIVAL, other]
    assert bi.rivals(8) == [other]


def test_listening_after_an_announcement_hears_a_lower_rival_before_sending() -> None:
    """`intent_listen_s`: announce, listen, then send - unless a rival announced a lower bid
    in the same state meanwhile (then ours is held, as if the rival had announced first)."""
    clock = Clock()
    bi = intents(clock)
    mesh = SimpleNamespace(publish=lambda *a: None)
    assert bi.listened(7, 0, 600_000, 1.0) is None  # not announced: announce first
    bi.announce(mesh, 7, 0, 600_000)
    assert bi.listened(7, 0, 600_000, 1.0) is False  # listen on
    clock.t += 0.5
    hear(bi, RIVAL, 7, 0, 500_000)  # announced after us, lower
    clock.t += 0.5
    assert bi.listened(7, 0, 600_000, 1.0) is True
    assert bi.hold(7, 0, 600_000, step) is not None  # the caller checks the hold first
    assert bi.listened(7, 0, 590_000, 1.0) is None  # another price: a new announcement
    assert bi.listened(7, 1, 600_000, 1.0) is None  # another state: likewise
    bi.announce(mesh, 7, 1, 600_000)
    assert bi.listened(7, 1, 600_000, 0.0) is True  # no listening asked: send at once
