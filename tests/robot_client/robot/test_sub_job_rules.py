"""The rules of sub-jobs without a chain (`sub_jobs`, the quote messages, the order fields);
the real thing runs between two daemons in `test_sub_jobs.py`."""

from __future__ import annotations

import base64
import json
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from algosdk import account
from hypothesis import given
from hypothesis import strategies as st

from mob.core.kinds import TaskKind
from mob.engine.task import SPLITTABLE, Task, TaskSpec
from mob.robot_client.chain.journal import TxnJournal
from mob.robot_client.customer import OrderRequest
from mob.robot_client.errors import MessageRejected
from mob.robot_client.mesh.transport import (
    QuoteAsk,
    SubJobQuote,
    Verifier,
    check_signed,
    sign_message,
)
from mob.robot_client.robot.config import SubJobPolicy
from mob.robot_client.robot.facts import Facts
from mob.robot_client.robot.sub_jobs import SubJobs, part_task, parts_of

CELL = "8cc0d5312b055ff"
APP = 1002


def _key() -> tuple[str, str]:
    sk, addr = account.generate_account()  # type: ignore[no-untyped-call]
    return str(sk), str(addr)


def _quote(to: str, **over: Any) -> SubJobQuote:
    fields: dict[str, Any] = {
        "market": APP,
        "job_id": 7,
        "kind": "image",
        "cell": CELL,
        "to": to,
        "price_microalgo": 5_000_000,
        "dt_s": 40.0,
        "risk": 0.5,
        "valid_until": int(time.time()) + 600,
    }
    fields.update(over)
    return SubJobQuote(**fields)


def _sub_jobs(tmp_path: Path, me: str) -> SubJobs:
    journal = TxnJournal(tmp_path / "journal.sqlite")
    ctx = SimpleNamespace(
        me=SimpleNamespace(address=me),
        tc=SimpleNamespace(app_id=APP),
        cfg=SimpleNamespace(sub_jobs=SubJobPolicy(), capacity=1, time_scale=50.0),
        facts=Facts(journal),
        mesh=None,
    )
    return SubJobs(ctx, books=None)


def test_a_signed_quote_verifies_later_and_a_changed_price_does_not() -> None:
    sk, addr = _key()
    _, asker = _key()
    raw = sign_message("quote", _quote(asker), sk)
    env, body = Verifier().verify(raw, "quote")
    assert env.sender == addr and isinstance(body, SubJobQuote)
    kept = env.model_dump_json().encode()  # what the asker journals and puts in the spec
    env2, body2 = check_signed(kept, "quote")  # long after: no clock or replay check
    assert body2 == body and env2.sender == addr
    forged = json.loads(kept)
    forged["body"]["price_microalgo"] += 1
    with pytest.raises(MessageRejected, match="sig"):
        check_signed(json.dumps(forged).encode(), "quote")
    with pytest.raises(MessageRejected, match="kind"):
        check_signed(kept, "quote_ask")


@pytest.mark.parametrize(
    ("over", "field"),
    [
        ({"price_microalgo": 0}, "price_microalgo"),
        ({"to": "short"}, "to"),
        ({"kind": "dance"}, "kind"),
        ({"cell": "XYZ"}, "cell"),
        ({"dt_s": -1.0}, "dt_s"),
    ],
)
def test_a_malformed_quote_names_its_field(over: dict[str, Any], field: str) -> None:
    sk, _ = _key()
    _, asker = _key()
    body = _quote(asker).model_dump(mode="json")
    body.update(over)
    raw = sign_message("quote", SubJobQuote.model_construct(**body), sk)
    with pytest.raises(MessageRejected, match=f"body.{field}"):
        Verifier().verify(raw, "quote")


def test_only_quotes_for_us_in_this_market_and_still_valid_are_kept(tmp_path: Path) -> None:
    _, me = _key()
    _, other = _key()
    sk, robot = _key()
    sj = _sub_jobs(tmp_path, me)

    def hear(body: SubJobQuote, sender_sk: str = sk) -> None:
        env, b = Verifier().verify(sign_message("quote", body, sender_sk), "quote")
        sj.heard_quote(env, b)

    with pytest.raises(MessageRejected, match="did not ask"):
        hear(_quote(me))  # no ask of ours for job 7 yet
    sj._asked[7] = time.monotonic()
    with pytest.raises(MessageRejected, match="market"):
        hear(_quote(me, market=APP + 1))
    with pytest.raises(MessageRejected, match="expired"):
        hear(_quote(me, valid_until=int(time.time()) - 1))
    hear(_quote(other))  # someone else's: ignored
    hear(_quote(me, price_microalgo=9_000_000))
    hear(_quote(me))  # the same robot again: its newest quote counts
    part = part_task(7, TaskKind.IMAGE, CELL)
    (q,) = sj.quotes(part, None)
    assert (q.provider, q.price_microalgo, q.dt_s) == (robot, 5_000_000, 40.0)
    # the whole job is priced by the Template's auction, never bought from a robot
    assert sj.quotes(Task(task_id="7", kind=TaskKind.PROCESS, cell=CELL), None) == ()
    # the bid keeps the signed quote it was priced on
    comp = SimpleNamespace(mode="buy", quote=q, task_id=part.task_id, kind=TaskKind.IMAGE)
    (state,) = sj.bought_parts(7, [comp])
    assert (state.provider, state.price_microalgo, state.order) == (robot, 5_000_000, "sub-7-image")
    env, body = check_signed(state.quote.encode(), "quote")
    assert env.sender == robot and body.price_microalgo == 5_000_000


def test_an_invited_robot_bids_what_it_quoted_while_the_quote_holds(tmp_path: Path) -> None:
    _, me = _key()
    _, client = _key()
    sj = _sub_jobs(tmp_path, me)
    quote = _quote(client, valid_until=1_000).model_dump(mode="json")
    sj.ctx.facts.set_quote(client, CELL, "image", quote)
    import h3

    def job(**over: Any) -> Any:
        f = {"client": client, "cell": h3.str_to_int(CELL), "kind": 1, "reserve": 5_000_000,
             "bid_deadline": 900}  # fmt: skip
        f.update(over)
        return SimpleNamespace(**f)

    assert sj.honoured_price(job()) == 5_000_000
    assert sj.honoured_price(job(reserve=4_999_999)) is None  # below the quote
    assert sj.honoured_price(job(bid_deadline=1_001)) is None  # requested after it expired
    assert sj.honoured_price(job(kind=0)) is None  # not the part quoted (a map)
    _, stranger = _key()
    assert sj.honoured_price(job(client=stranger)) is None  # not the robot we quoted


@given(st.sampled_from(list(TaskKind)), st.lists(st.sampled_from(list(TaskKind)), max_size=4))
def test_a_job_splits_only_into_the_parts_its_kind_allows(
    kind: TaskKind, parts: list[TaskKind]
) -> None:
    task = Task(task_id="3", kind=kind, cell=CELL, spec=TaskSpec(parts=tuple(parts)))
    got = parts_of(task)
    allowed = SPLITTABLE.get(kind, ())
    assert [p.kind for p in got] == [k for k in dict.fromkeys(parts) if k in allowed]
    assert all(p.task_id == f"3/{p.kind.value}" and p.cell == CELL for p in got)


def test_an_order_without_parts_keeps_its_spec_bytes() -> None:
    """Parts and the sub-job fields enter the spec only when set: every other order's spec
    hash (on chain) is what it always was."""
    plain = OrderRequest(kind="process", cell=CELL, reserve_microalgo=10)
    assert plain.spec_bytes() == b'{"cell":"8cc0d5312b055ff","kind":"process"}'
    split = OrderRequest(kind="process", cell=CELL, reserve_microalgo=10, parts=("image",))
    assert json.loads(split.spec_bytes())["parts"] == ["image"]
    _, robot = _key()
    q = base64.b64encode(b"{}").decode()
    sub = OrderRequest(kind="image", cell=CELL, reserve_microalgo=10, invited=robot,
                       parent_job=4, quote=q)  # fmt: skip
    spec = json.loads(sub.spec_bytes())
    assert (spec["parent_job"], spec["quote"]) == (4, q)
    assert sub.job_request("Qm", 100).invited == robot
    with pytest.raises(ValueError, match="invited"):
        OrderRequest(kind="image", cell=CELL, reserve_microalgo=10, parent_job=4)
    with pytest.raises(ValueError, match="invited"):
        OrderRequest(kind="image", cell=CELL, reserve_microalgo=10, invited="nope")


def test_a_quote_ask_is_a_small_signed_message() -> None:
    sk, addr = _key()
    raw = sign_message("quote_ask", QuoteAsk(market=APP, job_id=3, kind="image", cell=CELL), sk)
    env, body = Verifier().verify(raw, "quote_ask")
    assert env.sender == addr and body == QuoteAsk(market=APP, job_id=3, kind="image", cell=CELL)
    assert len(raw) < 1024
