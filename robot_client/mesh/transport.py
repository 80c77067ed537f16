"""Signed market messages over Eclipse Zenoh.

Every message travels in an `Envelope` signed with the sender's Algorand ed25519 key: the sender
field *is* the Algorand address, so verification needs no key registry and no robot can speak for
another. Sessions use explicit `listen`/`connect` endpoints and never multicast scouting (it does
not work on loopback-only or emulated networks); shared memory can be switched off so traffic
really crosses an emulated link.

Key expressions (one market = one Template app id):

    mob/v1/<market>/jobs/<job_id>           job announcements (client -> robots)
    mob/v1/<market>/bids/<job_id>/<robot>    bid notices (robot -> client, informational)
    mob/v1/<market>/status/<robot>           robot status
    mob/v1/<market>/quote-asks/<job_id>      a bidder asks for quotes of a sub-job
    mob/v1/<market>/quotes/<job_id>/<robot>  a robot's signed quote for it (to the asker)
    mob/v1/<market>/alive/<robot>            liveliness tokens

A verified message is still only a hint (any key signs validly): each sender is rate limited
(`ratelimit.SenderLimiter`, after the signature check and before the handler), handlers that
find a hint false raise `MessageRejected("hint: ...")`, and every drop is counted by reason
class in bounded memory and logged in aggregate (`drops.DropLog`).
"""

from __future__ import annotations

import base64
import functools
import json
import logging
import os
import re
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, Literal

from algosdk import encoding
from nacl.exceptions import BadSignatureError
from nacl.signing import SigningKey, VerifyKey
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from mob.robot_client.errors import MessageRejected, TransportError
from mob.robot_client.mesh.drops import DEFAULT_LOG_INTERVAL_S, DropLog
from mob.robot_client.mesh.ratelimit import (
    DEFAULT_BURST,
    DEFAULT_MAX_SENDERS,
    DEFAULT_RATE_PER_S,
    SenderLimiter,
)

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
MAX_MESSAGE_BYTES = 64 * 1024
MAX_CLOCK_SKEW_S = 300.0  # messages older/newer than this are replays or from a broken clock
_DOMAIN = b"mob-zenoh-v1:"

MessageKind = Literal["job", "bid", "status", "quote_ask", "quote", "intent"]
KindName = Literal["map", "image", "process", "relay"]  # `TaskKind` values


# -- message bodies ------------------------------------------------------------------------
class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class JobAnnouncement(_Body):
    """A client announces a job it posted on chain (robots still verify it on chain)."""

    market: int = Field(ge=1, description="Template app id")
    job_id: int = Field(ge=0)
    kind: KindName
    cell: str = Field(min_length=15, max_length=16, pattern=r"^[0-9a-f]+$", description="H3 index")
    reserve_microalgo: int = Field(ge=0)
    bid_deadline: int = Field(ge=0, description="unix seconds")
    spec_cid: str = Field(default="", max_length=128)


class BidNotice(_Body):
    """A robot tells the mesh it bid (the bid itself is the on-chain transaction)."""

    market: int = Field(ge=1)
    job_id: int = Field(ge=0)
    price_microalgo: int = Field(ge=0)
    txid: str = Field(default="", max_length=64)


class BidIntent(_Body):
    """A robot tells the mesh the bid it is about to send (`contention="listen"`): a rival
    that would bid the same job in the same auction state holds its own, which the chain would
    refuse behind this one. It decides nothing: the bid itself is the on-chain transaction."""

    market: int = Field(ge=1)
    job_id: int = Field(ge=1)
    bid_count: int = Field(ge=0, description="the job's bid count the bid answers")
    price_microalgo: int = Field(gt=0, le=10**15)


class RobotStatus(_Body):
    market: int = Field(ge=1)
    state: Literal["idle", "bidding", "driving", "mapping", "buying", "delivering", "offline"]
    lat: float = Field(ge=-90, le=90)
    lon: float = Field(ge=-180, le=180)
    job_id: int | None = None
    battery_wh: float | None = Field(default=None, ge=0)


class QuoteAsk(_Body):
    """A robot bidding on `job_id` asks the others to quote a part it cannot make
    (Algorithm 1 QUOTES(subJobs)); the job must be OPEN on chain with that part in its spec."""

    market: int = Field(ge=1)
    job_id: int = Field(ge=1, description="the parent job, on chain")
    kind: KindName = Field(description="the part to quote")
    cell: str = Field(min_length=15, max_length=16, pattern=r"^[0-9a-f]+$", description="H3 index")


class SubJobQuote(_Body):
    """A robot's offer to do one part of `job_id` for the robot that asked (`to`). The
    envelope's signature makes it a commitment the asker keeps: it prices the quote into its
    bid and, if it wins, requests the part on chain as a job only this robot may bid on, at
    this price, before `valid_until`."""

    market: int = Field(ge=1)
    job_id: int = Field(ge=1)
    kind: KindName
    cell: str = Field(min_length=15, max_length=16, pattern=r"^[0-9a-f]+$")
    to: str = Field(min_length=58, max_length=58, description="the asking robot's address")
    price_microalgo: int = Field(gt=0, le=10**15)
    dt_s: float = Field(ge=0, le=30 * 86_400, description="simulated s the part takes")
    risk: float = Field(ge=0, le=100)
    valid_until: int = Field(ge=0, description="unix s: the sub-job must be requested by then")


BODY_TYPES: dict[str, type[_Body]] = {
    "job": JobAnnouncement,
    "bid": BidNotice,
    "status": RobotStatus,
    "quote_ask": QuoteAsk,
    "quote": SubJobQuote,
    "intent": BidIntent,
}


@functools.lru_cache(maxsize=4096)
def _valid_address(v: str) -> bool:
    return bool(encoding.is_valid_address(v))  # a checksum: remembered per sender


class Envelope(BaseModel):
    """Version, sender, time, nonce, body and the sender's signature over all of them."""

    model_config = ConfigDict(extra="forbid")

    v: int
    kind: MessageKind
    sender: str
    ts: float
    nonce: str = Field(min_length=16, max_length=64)
    body: dict[str, Any]
    sig: str = ""

    @field_validator("v")
    @classmethod
    def _version(cls, v: int) -> int:
        if v != PROTOCOL_VERSION:
            raise ValueError(
                f"unsupported protocol version {v} (this node speaks {PROTOCOL_VERSION})"
            )
        return v

    @field_validator("sender")
    @classmethod
    def _address(cls, v: str) -> str:
        if not _valid_address(v):
            raise ValueError("sender is not a valid Algorand address")
        return v

    def signing_bytes(self) -> bytes:
        unsigned = self.model_dump(exclude={"sig"})
        return _DOMAIN + json.dumps(unsigned, sort_keys=True, separators=(",", ":")).encode()


def sign_message(kind: MessageKind, body: _Body, private_key: str) -> bytes:
    """Serialise and sign `body` with an algosdk private key (base64 seed||pk)."""
    raw = base64.b64decode(private_key)
    signing = SigningKey(raw[:32])
    sender = str(encoding.encode_address(bytes(signing.verify_key)))
    env = Envelope(
        v=PROTOCOL_VERSION,
        kind=kind,
        sender=sender,
        ts=time.time(),
        nonce=os.urandom(12).hex(),
        body=body.model_dump(mode="json"),
    )
    env.sig = base64.b64encode(signing.sign(env.signing_bytes()).signature).decode()
    data = env.model_dump_json().encode()
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageRejected(f"message of {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
    return data


def _signature_ok(sender: str, signed: bytes, sig_b64: str) -> bool:
    try:
        sig = base64.b64decode(sig_b64, validate=True)
        VerifyKey(bytes(encoding.decode_address(sender))).verify(signed, sig)
    except (BadSignatureError, ValueError):
        return False
    return True


def _first_error(exc: ValidationError, prefix: str = "") -> str:
    first = exc.errors()[0]
    field = prefix + ".".join(str(p) for p in first["loc"])
    return f"{field or 'message'}: {first['msg']}"


# Schema, signature and body of a message are pure functions of its bytes, and every agent of
# a fleet receives every message: each is parsed and checked once per process (at a hundred
# agents, parsing the same status messages a hundred times was the fleet's busiest code).
# The clock-skew and replay checks stay with each agent's Verifier.
@functools.lru_cache(maxsize=4096)
def _parsed(data: bytes) -> tuple[Envelope, bool] | str:
    """The envelope and whether its signature verifies, or the schema error."""
    try:
        env = Envelope.model_validate_json(data)
    except ValidationError as exc:
        return _first_error(exc)
    return env, _signature_ok(env.sender, env.signing_bytes(), env.sig)


@functools.lru_cache(maxsize=4096)
def _body_of(data: bytes) -> _Body | str:
    """The typed body of a message `_parsed` accepted, or the body's schema error."""
    parsed = _parsed(data)
    assert not isinstance(parsed, str)
    try:
        return BODY_TYPES[parsed[0].kind].model_validate(parsed[0].body)
    except ValidationError as exc:
        return _first_error(exc, "body.")


class Verifier:
    """Checks size, schema, signature, clock skew and replays of incoming messages."""

    def __init__(self, max_skew_s: float = MAX_CLOCK_SKEW_S, memory: int = 10_000) -> None:
        self.max_skew_s = max_skew_s
        self._seen: OrderedDict[tuple[str, str], float] = OrderedDict()
        self._memory = memory
        self._lock = threading.Lock()

    def verify(
        self, data: bytes, expected_kind: MessageKind | None = None
    ) -> tuple[Envelope, _Body]:
        if len(data) > MAX_MESSAGE_BYTES:
            raise MessageRejected(f"size: {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
        parsed = _parsed(data)
        if isinstance(parsed, str):
            raise MessageRejected(parsed)
        env, signed_ok = parsed
        if expected_kind is not None and env.kind != expected_kind:
            raise MessageRejected(f"kind: expected {expected_kind!r}, got {env.kind!r}")
        if not signed_ok:
            raise MessageRejected(f"sig: signature does not verify for sender {env.sender}")
        now = time.time()
        if abs(now - env.ts) > self.max_skew_s:
            raise MessageRejected(f"ts: {env.ts:.0f} is more than {self.max_skew_s:.0f} s from now")
        with self._lock:
            key = (env.sender, env.nonce)
            if key in self._seen:
                raise MessageRejected(f"nonce: replay of message {env.nonce} from {env.sender}")
            self._seen[key] = env.ts
            while len(self._seen) > self._memory:
                self._seen.popitem(last=False)
        body = _body_of(data)
        if isinstance(body, str):
            raise MessageRejected(body)
        return env, body


# -- Zenoh session -------------------------------------------------------------------------
class MeshConfig(BaseModel):
    """Zenoh session settings: explicit endpoints, no multicast scouting."""

    model_config = ConfigDict(extra="forbid")

    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = Field(default_factory=list)
    connect: list[str] = Field(default_factory=list)
    shared_memory: bool = False  # off: traffic must cross (emulated) links, not shared pages
    # per-sender limit of verified messages delivered to handlers (None: no limit, benches)
    sender_rate_per_s: float | None = Field(default=DEFAULT_RATE_PER_S, ge=0)
    sender_burst: int = Field(default=DEFAULT_BURST, ge=1)
    max_senders: int = Field(default=DEFAULT_MAX_SENDERS, ge=1, description="buckets kept")
    drop_log_interval_s: float = Field(default=DEFAULT_LOG_INTERVAL_S, gt=0)

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, v: list[str]) -> list[str]:
        for ep in v:
            if not ep.startswith(("tcp/", "udp/", "quic/", "tls/", "unixsock-stream/")):
                raise ValueError(f"endpoint {ep!r} must look like tcp/127.0.0.1:7447")
        return v

    def zenoh_config(self) -> Any:
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/shared_memory/enabled", json.dumps(self.shared_memory))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        return conf


def key_expr(market: int, kind: MessageKind, *parts: str | int) -> str:
    section = {
        "job": "jobs",
        "bid": "bids",
        "status": "status",
        "quote_ask": "quote-asks",
        "quote": "quotes",
        "intent": "intents",
    }[kind]
    return "/".join(["mob", f"v{PROTOCOL_VERSION}", str(market), section, *map(str, parts)])


Handler = Callable[[Envelope, Any], None]


def _reason(exc: BaseException) -> str:
    """Zenoh's error text without the Rust source path it ends each cause with."""
    return re.sub(r"\s+at /\S+\.rs:\d+\.?", "", str(exc)).strip()


class MeshTransport:
    """A Zenoh session that publishes signed messages and delivers only verified ones."""

    def __init__(
        self, config: MeshConfig, private_key: str | None = None, session: Any = None
    ) -> None:
        """`session`: an open Zenoh session to publish and subscribe on instead of opening one
        (a fleet's agents share one per router: `MeshSessions`); it is left open by `close`."""
        import zenoh

        self.config = config
        self.private_key = private_key
        self.verifier = Verifier()
        self.limiter = (
            None
            if config.sender_rate_per_s is None
            else SenderLimiter(config.sender_rate_per_s, config.sender_burst, config.max_senders)
        )
        self.drops = DropLog(log, config.drop_log_interval_s)
        self._owns_session = session is None
        try:
            self.session = zenoh.open(config.zenoh_config()) if session is None else session
        except Exception as exc:
            raise TransportError(f"cannot open Zenoh session: {_reason(exc)}") from exc
        self._subs: list[Any] = []
        self._tokens: list[Any] = []

    def __enter__(self) -> MeshTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def dropped(self) -> list[str]:
        """The last reasons of dropped messages, newest last (bounded: `drops.total` counts
        them all, `drops.by_reason` by class)."""
        return self.drops.reasons()

    def close(self) -> None:
        self.drops.flush()
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # already closed with the session
                pass
        self._subs.clear()
        for tok in self._tokens:
            try:
                tok.undeclare()
            except Exception:  # already closed with the session
                pass
        self._tokens.clear()
        if self._owns_session and not self.session.is_closed():
            try:
                self.session.close()
            except Exception as exc:  # zenoh's close can time out under load: we are leaving
                log.warning("zenoh session close: %s", _reason(exc))

    def publish(self, key: str, kind: MessageKind, body: _Body) -> None:
        if not self.private_key:
            raise TransportError("this transport has no signing key; it can only listen")
        self.session.put(key, sign_message(kind, body, self.private_key))

    def subscribe(self, key: str, kind: MessageKind, handler: Handler) -> None:
        """Call `handler(envelope, body)` for every verified message on `key` (wildcards ok)
        whose sender is within its rate limit; a handler raising `MessageRejected` drops the
        message (counted like the others)."""

        def on_sample(sample: Any) -> None:
            data = bytes(sample.payload.to_bytes())
            try:
                env, body = self.verifier.verify(data, kind)
                if self.limiter is not None and not self.limiter.allow(env.sender):
                    raise MessageRejected(f"rate: sender {env.sender} is over its rate limit")
                handler(env, body)
            except MessageRejected as exc:
                self.drops.drop(str(exc), str(sample.key_expr))
            except Exception:
                log.exception("handler failed for message on %s", sample.key_expr)

        self._subs.append(self.session.declare_subscriber(key, on_sample))

    def connected(self) -> bool:
        """Whether the session reaches any router or peer right now (Zenoh reconnects by
        itself when a router comes back)."""
        info = self.session.info
        return bool(list(info.routers_zid()) or list(info.peers_zid()))

    def declare_alive(self, key: str) -> None:
        self._tokens.append(self.session.liveliness().declare_token(key))

    def alive(self, prefix: str, timeout_s: float = 1.0) -> list[str]:
        replies = self.session.liveliness().get(prefix, timeout=timeout_s)
        return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)


class MeshSessions:
    """One Zenoh session per distinct client configuration, shared by the transports of one
    process (`mob robot fleet`'s agents): a session holds its links, queues and buffers
    (~3.5 MB); its transports keep their own keys, subscriptions, verifier and rate limits,
    and a message one agent publishes reaches the others' subscriptions in the same session
    as it reaches every other peer. Configurations that listen (a port each) are not shared."""

    def __init__(self) -> None:
        self._sessions: dict[str, Any] = {}
        self._lock = threading.Lock()

    def session_for(self, config: MeshConfig) -> Any:
        """The shared session of `config`, opened on first use; None when it listens."""
        if config.listen:
            return None
        import zenoh

        key = config.model_dump_json()
        with self._lock:
            if key not in self._sessions:
                try:
                    self._sessions[key] = zenoh.open(config.zenoh_config())
                except Exception as exc:
                    raise TransportError(f"cannot open Zenoh session: {_reason(exc)}") from exc
            return self._sessions[key]

    def __len__(self) -> int:
        return len(self._sessions)

    def close(self) -> None:
        with self._lock:
            for s in self._sessions.values():
                try:
                    s.close()
                except Exception as exc:  # under load close can time out: we are leaving
                    log.warning("zenoh session close: %s", _reason(exc))
            self._sessions.clear()


def run_router(
    listen: list[str],
    stop: threading.Event | None = None,
    on_listening: Callable[[], None] | None = None,
) -> None:
    """Run a Zenoh router session until `stop` is set (or forever); `on_listening` once the
    session is open (a port in use fails before it)."""
    cfg = MeshConfig(mode="router", listen=listen)
    with MeshTransport(cfg) as _t:
        log.info("zenoh router listening on %s", ", ".join(listen))
        if on_listening is not None:
            on_listening()
        (stop or threading.Event()).wait()


def check_signed(data: bytes, kind: MessageKind) -> tuple[Envelope, _Body]:
    """Schema and signature of a message kept as evidence (a signed quote read back from a
    journal or a job spec): no clock or replay check, it is read long after it was sent."""
    return Verifier(max_skew_s=float("inf")).verify(data, kind)
