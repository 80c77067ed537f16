"""Signed Zenoh messages between real sessions on loopback."""

from __future__ import annotations

import json
import threading

import pytest
from algosdk import account

from mob.core.net import free_port
from mob.robot_client.errors import MessageRejected
from mob.robot_client.mesh.transport import (
    MAX_MESSAGE_BYTES,
    BidNotice,
    Envelope,
    JobAnnouncement,
    MeshConfig,
    MeshSessions,
    MeshTransport,
    Verifier,
    key_expr,
    sign_message,
)
from tests.waiting import wait_until

pytestmark = pytest.mark.integration  # real Zenoh sessions

JOB = JobAnnouncement(
    market=1001,
    job_id=7,
    kind="map",
    cell="8c2a100d2a2b1ff",
    reserve_microalgo=5_000_000,
    bid_deadline=1_800_000_000,
)


def test_sign_and_verify_roundtrip() -> None:
    sk, addr = account.generate_account()
    env, body = Verifier().verify(sign_message("job", JOB, sk), "job")
    assert env.sender == addr and body == JOB


def test_forged_signature_and_impersonation_are_rejected() -> None:
    sk, _ = account.generate_account()
    _, victim = account.generate_account()
    raw = json.loads(sign_message("job", JOB, sk))
    raw["sender"] = victim  # speak for another robot
    with pytest.raises(MessageRejected, match="sig"):
        Verifier().verify(json.dumps(raw).encode())
    raw = json.loads(sign_message("job", JOB, sk))
    raw["body"]["reserve_microalgo"] = 1  # tamper with the body
    with pytest.raises(MessageRejected, match="sig"):
        Verifier().verify(json.dumps(raw).encode())


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda m: m.update(v=2), "v"),
        (lambda m: m.update(kind="gossip"), "kind"),
        (lambda m: m.update(sender="NOT-AN-ADDRESS"), "sender"),
        (lambda m: m.update(extra=1), "extra"),
    ],
)
def test_malformed_envelopes_name_the_field(mutate, field: str) -> None:  # type: ignore[no-untyped-def]
    sk, _ = account.generate_account()
    raw = json.loads(sign_message("job", JOB, sk))
    mutate(raw)
    with pytest.raises(MessageRejected, match=field):
        Verifier().verify(json.dumps(raw).encode())


def test_replay_oversize_and_bad_body_rejected() -> None:
    sk, _ = account.generate_account()
    v = Verifier()
    data = sign_message("job", JOB, sk)
    v.verify(data)
    with pytest.raises(MessageRejected, match="replay"):
        v.verify(data)
    with pytest.raises(MessageRejected, match="size"):
        v.verify(b"{" + b" " * MAX_MESSAGE_BYTES + b"}")
    # A correctly signed envelope whose body breaks the schema.
    import base64

    from nacl.signing import SigningKey

    signing = SigningKey(base64.b64decode(sk)[:32])
    env = Envelope.model_validate(
        {**json.loads(sign_message("job", JOB, sk)), "body": {**JOB.model_dump(), "kind": "dance"}}
    )
    env.sig = base64.b64encode(signing.sign(env.signing_bytes()).signature).decode()
    with pytest.raises(MessageRejected, match=r"body\.kind"):
        Verifier().verify(env.model_dump_json().encode())


def test_two_real_sessions_deliver_only_verified_messages() -> None:
    port = free_port()
    sk_client, client_addr = account.generate_account()
    sk_robot, _ = account.generate_account()
    got: list[tuple[str, object]] = []
    event = threading.Event()
    listener_cfg = MeshConfig(listen=[f"tcp/127.0.0.1:{port}"])
    speaker_cfg = MeshConfig(connect=[f"tcp/127.0.0.1:{port}"])
    with (
        MeshTransport(listener_cfg, sk_robot) as robot,
        MeshTransport(speaker_cfg, sk_client) as client,
    ):
        ready = threading.Event()
        probe = JOB.model_copy(update={"job_id": 0})

        def on_job(env: Envelope, body: object) -> None:
            if body == probe:  # the readiness probe below, not part of the exchange
                ready.set()
                return
            got.append((env.sender, body))
            event.set()

        robot.subscribe(key_expr(1001, "job", "**"), "job", on_job)
        # the sessions connect and the subscription propagates: probe until one arrives
        wait_until(
            lambda: client.publish(key_expr(1001, "job", 0), "job", probe) or ready.wait(0.1),
            10,
            "the subscription to reach the speaker",
        )
        # A forged message straight onto the wire is dropped and logged, not delivered.
        client.session.put(key_expr(1001, "job", 7), b'{"v":1,"kind":"job"}')
        client.publish(key_expr(1001, "job", 7), "job", JOB)
        assert event.wait(5)
        # the forged put went first on the same session: it is dropped by now
        wait_until(lambda: len(robot.dropped) == 1, 5, "the forged message to be dropped")
        assert got == [(client_addr, JOB)]
        assert len(robot.dropped) == 1
        # Wrong kind on the job topic is dropped too.
        client.publish(
            key_expr(1001, "job", 8), "bid", BidNotice(market=1001, job_id=8, price_microalgo=1)
        )
        wait_until(lambda: len(robot.dropped) == 2, 5, "the wrong kind to be dropped")
        assert len(got) == 1 and "kind" in robot.dropped[-1]


def test_endpoint_validation() -> None:
    with pytest.raises(ValueError, match="endpoint"):
        MeshConfig(listen=["127.0.0.1:7447"])


def test_a_flood_from_one_key_is_rate_limited_counted_and_logged_in_aggregate(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """10 000 validly signed notices from one stranger: the handler sees at most burst +
    rate * t of them, the rest are counted as `rate` drops in bounded memory, and the log
    gets a handful of lines, not one per message."""
    import logging
    import time

    port = free_port()
    sk, stranger = account.generate_account()
    cfg = MeshConfig(listen=[f"tcp/127.0.0.1:{port}"], sender_rate_per_s=5.0, sender_burst=10)
    got: list[int] = []
    with (
        caplog.at_level(logging.INFO, logger="mob.robot_client.mesh"),
        MeshTransport(cfg) as listener,
        MeshTransport(MeshConfig(connect=[f"tcp/127.0.0.1:{port}"]), sk) as flooder,
    ):
        listener.subscribe(key_expr(1001, "bid", "**"), "bid", lambda e, b: got.append(b.job_id))
        probe = BidNotice(market=1001, job_id=0, price_microalgo=1)

        def heard() -> bool:
            flooder.publish(key_expr(1001, "bid", 0, "x"), "bid", probe)
            return bool(got)

        wait_until(heard, 10, "the subscription to reach the flooder")
        t0 = time.monotonic()
        payloads = [
            sign_message("bid", BidNotice(market=1001, job_id=7, price_microalgo=i), sk)
            for i in range(10_000)
        ]
        import zenoh

        for data in payloads:
            # BLOCK: zenoh's default (DROP) sheds puts when its queue is full, and on a loaded
            # machine that was 589 of 10 000 once - not what this test is about
            flooder.session.put(
                key_expr(1001, "bid", 7, "x"),
                data,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        # everything that arrives is either delivered or dropped; wait until it settles (no
        # change for 2 s: a starved listener delivers in bursts)
        last, still_since = -1, time.monotonic()
        while time.monotonic() - still_since < 2.0 and time.monotonic() - t0 < 60:
            n = len(got) + listener.drops.total
            if n != last:
                last, still_since = n, time.monotonic()
            time.sleep(0.1)
        elapsed = time.monotonic() - t0
        delivered = [j for j in got if j == 7]
        assert len(delivered) <= 10 + 5.0 * elapsed + 1
        assert listener.drops.total >= 10_000 - len(delivered) - 50  # exact when measured
        assert set(listener.drops.stats()) == {"rate"}
        assert len(listener.dropped) <= 20 and stranger in listener.dropped[-1]
    lines = [r for r in caplog.records if "dropped" in r.getMessage()]
    assert 1 <= len(lines) <= 3, [r.getMessage() for r in lines]
    assert "rate" in lines[-1].getMessage()


def test_agents_sharing_one_session_hear_each_other_and_the_peers_beyond() -> None:
    # A fleet's agents share one session per router (MeshSessions); each keeps its key and
    # subscriptions, hears the others on the same session and a peer on its own session, and
    # closing one agent's transport leaves the others' subscriptions working.
    port = free_port()
    peer_cfg = MeshConfig(listen=[f"tcp/127.0.0.1:{port}"])
    agent_cfg = MeshConfig(connect=[f"tcp/127.0.0.1:{port}"])
    sessions = MeshSessions()
    keys = [account.generate_account() for _ in range(3)]
    heard: dict[str, list[str]] = {"a": [], "b": [], "peer": []}
    try:
        with MeshTransport(peer_cfg, keys[2][0]) as peer:
            shared = sessions.session_for(agent_cfg)
            assert sessions.session_for(agent_cfg) is shared and len(sessions) == 1
            assert sessions.session_for(peer_cfg) is None  # a listener keeps its own port
            a = MeshTransport(agent_cfg, keys[0][0], session=shared)
            b = MeshTransport(agent_cfg, keys[1][0], session=shared)
            for name, t in (("a", a), ("b", b), ("peer", peer)):
                t.subscribe(
                    key_expr(1001, "job", "**"),
                    "job",
                    lambda env, _body, n=name: heard[n].append(env.sender),
                )
            wait_until(
                lambda: a.publish(key_expr(1001, "job", 0), "job", JOB) or bool(heard["peer"]),
                10,
                "the peer to hear the shared session",
            )
            b.publish(key_expr(1001, "job", 7), "job", JOB)
            peer.publish(key_expr(1001, "job", 7), "job", JOB)
            wait_until(lambda: keys[1][1] in heard["a"], 5, "agent a to hear agent b")
            wait_until(lambda: keys[2][1] in heard["b"], 5, "agent b to hear the peer")
            assert keys[0][1] in heard["b"] and keys[1][1] in heard["peer"]
            a.close()  # one agent leaves: the session stays open for the other
            assert not shared.is_closed()
            n = len(heard["b"])
            peer.publish(key_expr(1001, "job", 9), "job", JOB)
            wait_until(lambda: len(heard["b"]) > n, 5, "agent b to hear after a left")
            b.close()
    finally:
        sessions.close()
    assert len(sessions) == 0
