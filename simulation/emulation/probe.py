"""Traffic probes run inside the hosts (`mob mesh exec HOST -- python -m ...probe ...`): Zenoh
pub/sub and UDP echo/ping, each message stamped with its send time (every namespace shares the
machine's clock, so one-way delays are exact). Used by the tests and `mob bench mesh`.

    python -m mob.simulation.emulation.probe zenoh-pub  --listen tcp/10.77.0.1:7447 --count 50
    python -m mob.simulation.emulation.probe zenoh-sub  --connect tcp/10.77.0.1:7447 --out F
    python -m mob.simulation.emulation.probe udp-echo   --bind 10.77.0.2
    python -m mob.simulation.emulation.probe udp-ping   --to 10.77.0.2 --count 20 --out F
    python -m mob.simulation.emulation.probe tcp-sink   --bind 10.77.0.2
    python -m mob.simulation.emulation.probe tcp-send   --to 10.77.0.2 --seconds 5 --out F
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import sys
import time
from pathlib import Path
from typing import Any

KEY = "mob/probe"
_HDR = struct.Struct("!Id")  # sequence number, send time (time.time())


def _zenoh_session(listen: list[str], connect: list[str]) -> Any:
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # off: > 3 KB messages would cross namespaces through shared memory, not the mesh
    conf.insert_json5("transport/shared_memory/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    return zenoh.open(conf)


def zenoh_pub(a: argparse.Namespace) -> None:
    s = _zenoh_session(a.listen, a.connect)
    pub = s.declare_publisher(a.key)
    time.sleep(a.warmup)
    pad = b"\0" * max(0, a.size - _HDR.size)
    for k in range(a.count):
        pub.put(_HDR.pack(k, time.time()) + pad)
        time.sleep(a.interval)
    time.sleep(a.linger)
    s.close()


def zenoh_sub(a: argparse.Namespace) -> None:
    s = _zenoh_session(a.listen, a.connect)
    got: list[dict[str, float]] = []

    def on(sample: Any) -> None:
        now = time.time()
        seq, sent = _HDR.unpack(bytes(sample.payload.to_bytes())[: _HDR.size])
        got.append({"seq": seq, "sent": sent, "recv": now, "delay_s": now - sent})

    sub = s.declare_subscriber(a.key, on)
    _ready(a)
    time.sleep(a.duration)
    sub.undeclare()
    s.close()
    _write(a.out, got)


def udp_echo(a: argparse.Namespace) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((a.bind, a.port))
    _ready(a)
    while True:
        data, addr = s.recvfrom(65535)
        s.sendto(data, addr)


def udp_ping(a: argparse.Namespace) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(a.timeout)
    out = []
    pad = b"\0" * max(0, a.size - _HDR.size)
    for k in range(a.count):
        t = time.time()
        s.sendto(_HDR.pack(k, t) + pad, (a.to, a.port))
        rec: dict[str, Any] = {"seq": k, "sent": t, "rtt_s": None}
        try:
            while True:
                data = s.recv(65535)
                seq, _ = _HDR.unpack(data[: _HDR.size])
                if seq == k:
                    rec["rtt_s"] = time.time() - t
                    break
        except TimeoutError:
            pass
        out.append(rec)
        time.sleep(a.interval)
    _write(a.out, out)


def tcp_sink(a: argparse.Namespace) -> None:
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind((a.bind, a.port))
    srv.listen(4)
    _ready(a)
    while True:
        c, _ = srv.accept()
        while c.recv(1 << 16):
            pass
        c.close()


def tcp_send(a: argparse.Namespace) -> None:
    c = socket.create_connection((a.to, a.port), timeout=a.timeout)
    buf = b"\0" * (1 << 15)
    sent = 0
    t0 = time.monotonic()
    while time.monotonic() - t0 < a.seconds:
        sent += c.send(buf)
    c.shutdown(socket.SHUT_WR)
    c.settimeout(a.timeout)
    try:
        c.recv(1)  # the sink closes after reading everything: the bytes got there
    except OSError:
        pass
    dt = time.monotonic() - t0
    c.close()
    _write(a.out, [{"bytes": sent, "seconds": dt, "mbit_s": sent * 8 / dt / 1e6}])


def _ready(a: argparse.Namespace) -> None:
    if getattr(a, "ready", None):
        Path(a.ready).write_text("ready")


def _write(out: str | None, rows: list[dict[str, Any]]) -> None:
    text = json.dumps(rows)
    if out:
        Path(out).write_text(text)
    else:
        print(text)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="probe")
    sp = p.add_subparsers(dest="cmd", required=True)
    for name in ("zenoh-pub", "zenoh-sub"):
        q = sp.add_parser(name)
        q.add_argument("--listen", action="append", default=[])
        q.add_argument("--connect", action="append", default=[])
        q.add_argument("--key", default=KEY)
        q.add_argument("--out")
        q.add_argument("--ready")
        if name == "zenoh-pub":
            q.add_argument("--count", type=int, default=50)
            q.add_argument("--interval", type=float, default=0.1)
            q.add_argument("--size", type=int, default=256)
            q.add_argument("--warmup", type=float, default=1.0)
            q.add_argument("--linger", type=float, default=1.0)
        else:
            q.add_argument("--duration", type=float, default=10.0)
    for name in ("udp-echo", "tcp-sink"):
        q = sp.add_parser(name)
        q.add_argument("--bind", required=True)
        q.add_argument("--port", type=int, default=9999)
        q.add_argument("--ready")
    for name in ("udp-ping", "tcp-send"):
        q = sp.add_parser(name)
        q.add_argument("--to", required=True)
        q.add_argument("--port", type=int, default=9999)
        q.add_argument("--count", type=int, default=20)
        q.add_argument("--interval", type=float, default=0.1)
        q.add_argument("--size", type=int, default=64)
        q.add_argument("--timeout", type=float, default=1.0)
        q.add_argument("--seconds", type=float, default=5.0)
        q.add_argument("--out")
    a = p.parse_args(argv)
    {
        "zenoh-pub": zenoh_pub,
        "zenoh-sub": zenoh_sub,
        "udp-echo": udp_echo,
        "udp-ping": udp_ping,
        "tcp-sink": tcp_sink,
        "tcp-send": tcp_send,
    }[a.cmd](a)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
