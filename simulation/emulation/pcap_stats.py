"""What the emulated mesh carried, from ns-3's own 802.11 captures (one pcap per radio).

Each radio's pcap holds the frames it sent and the frames it received. A data frame carries
the 802.11s mesh control header, then LLC/SNAP and the host's IP packet. One IP packet is followed across
hops by its IP addresses, protocol, IP id and first transport bytes (ns-3 leaves the mesh
sequence number 0, so it cannot serve):

- sent: its first transmission by the source host's radio;
- delivered: received by the destination host's radio, addressed to it;
- delay: delivery time minus first transmission (ns-3 simulation time, both ends);
- hops: distinct radios that transmitted it;
- bytes on the wire: every transmission of every frame, retries and all hops included, plus
  the mesh's own management (beacons, peering, HWMP); payload: the transport payload of the
  packets delivered.

Per flow (IP source, destination, protocol, ports) the reachability series tau(t) in 1 s bins
is 1 when a packet sent in that second got through (thesis eq. 5.1 averages it over runs).
"""

from __future__ import annotations

import struct
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

LINKTYPE_IEEE802_11 = 105
LINKTYPE_RADIOTAP = 127
_ETH_IPV4 = 0x0800


@dataclass(frozen=True)
class Frame:
    t: float  # simulation seconds
    radio: int  # index of the capturing radio
    length: int  # bytes on the air (MAC frame)
    ftype: int  # 0 management, 1 control, 2 data
    retry: bool
    addr1: bytes  # receiver
    addr2: bytes | None  # transmitter
    ip: (
        tuple[str, str, int, int, int, int, int] | None
    )  # src, dst, proto, sport, dport, ident, payload


def read_pcap(path: Path, radio: int) -> list[Frame]:
    data = path.read_bytes()
    if len(data) < 24:
        return []
    magic = struct.unpack("<I", data[:4])[0]
    endian = "<" if magic in (0xA1B2C3D4, 0xA1B23C4D) else ">"
    nano = magic in (0xA1B23C4D, 0x4D3CB2A1)
    linktype = struct.unpack(endian + "I", data[20:24])[0]
    out: list[Frame] = []
    off = 24
    rec = struct.Struct(endian + "IIII")
    while off + 16 <= len(data):
        sec, frac, incl, orig = rec.unpack_from(data, off)
        off += 16
        pkt = data[off : off + incl]
        off += incl
        if linktype == LINKTYPE_RADIOTAP and len(pkt) >= 4:
            pkt = pkt[struct.unpack_from("<H", pkt, 2)[0] :]
        f = _parse_80211(pkt, sec + frac / (1e9 if nano else 1e6), radio, orig)
        if f is not None:
            out.append(f)
    return out


def _ip_str(b: bytes) -> str:
    return ".".join(str(x) for x in b)


def _parse_80211(p: bytes, t: float, radio: int, orig: int) -> Frame | None:
    if len(p) < 10:
        return None
    fc0, fc1 = p[0], p[1]
    ftype = (fc0 >> 2) & 3
    subtype = fc0 >> 4
    retry = bool(fc1 & 0x08)
    addr1 = p[4:10]
    addr2 = p[10:16] if len(p) >= 16 and not (ftype == 1 and subtype in (12, 13)) else None
    ip = None
    if ftype == 2 and len(p) >= 24:
        hdr = 24 + (6 if (fc1 & 3) == 3 else 0) + (2 if subtype & 8 else 0)
        if len(p) > hdr + 6:
            ae = p[hdr] & 3  # mesh control: flags, TTL, sequence (ns-3 leaves it 0), addresses
            llc = hdr + 6 + (6 * ae if ae < 3 else 0)
            if p[llc : llc + 3] == b"\xaa\xaa\x03" and len(p) >= llc + 8 + 20:
                eth = struct.unpack_from("!H", p, llc + 6)[0]
                q = llc + 8
                if eth == _ETH_IPV4:
                    ihl = (p[q] & 15) * 4
                    total = struct.unpack_from("!H", p, q + 2)[0]
                    proto = p[q + 9]
                    src, dst = _ip_str(p[q + 12 : q + 16]), _ip_str(p[q + 16 : q + 20])
                    sport = dport = 0
                    thl = 0
                    tp = q + ihl
                    if proto in (6, 17) and len(p) >= tp + 4:
                        sport, dport = struct.unpack_from("!HH", p, tp)
                        thl = (
                            8
                            if proto == 17
                            else ((p[tp + 12] >> 4) * 4 if len(p) > tp + 12 else 20)
                        )
                    payload = max(0, total - ihl - thl)
                    # the same IP packet on every hop: IP id plus the transport header and the
                    # first payload bytes (Linux sends unconnected UDP with DF and id 0)
                    ident = hash((p[q + 4 : q + 6], p[tp : tp + 24]))
                    ip = (src, dst, proto, sport, dport, ident, payload)
    return Frame(t, radio, orig, ftype, retry, addr1, addr2, ip)


@dataclass
class FlowStats:
    src: str
    dst: str
    proto: int
    sport: int
    dport: int
    sent: int = 0
    delivered: int = 0
    delays: list[float] = field(default_factory=list)
    hops: list[int] = field(default_factory=list)
    payload_bytes: int = 0
    wire_bytes: int = 0
    tau: dict[int, int] = field(default_factory=dict)  # second -> 0/1

    def summary(self) -> dict[str, Any]:
        d = sorted(self.delays)

        def q(x: float) -> float | None:
            return round(d[min(len(d) - 1, int(x * len(d)))] * 1000, 3) if d else None

        secs = sorted(self.tau)
        return {
            "flow": f"{self.src}:{self.sport} -> {self.dst}:{self.dport} "
            + {6: "tcp", 17: "udp"}.get(self.proto, str(self.proto)),
            "src": self.src,
            "dst": self.dst,
            "proto": self.proto,
            "sport": self.sport,
            "dport": self.dport,
            "sent": self.sent,
            "delivered": self.delivered,
            "delivery_ratio": round(self.delivered / self.sent, 4) if self.sent else None,
            "delay_ms_p50": q(0.5),
            "delay_ms_p95": q(0.95),
            "hops_min": min(self.hops) if self.hops else None,
            "hops_max": max(self.hops) if self.hops else None,
            "hops_mean": round(sum(self.hops) / len(self.hops), 3) if self.hops else None,
            "payload_bytes": self.payload_bytes,
            "wire_bytes": self.wire_bytes,
            "overhead": round(self.wire_bytes / self.payload_bytes, 3)
            if self.payload_bytes
            else None,
            "reachability": round(sum(self.tau.values()) / len(self.tau), 4) if self.tau else None,
            "tau": [[s, self.tau[s]] for s in secs],
        }


def mesh_stats(pcap_dir: Path, macs: dict[str, str], ips: dict[str, str]) -> dict[str, Any]:
    """Per-flow statistics of one run. `macs`: host -> radio MAC; `ips`: host -> mesh IP."""
    mac_of = {bytes.fromhex(m.replace(":", "")): h for h, m in macs.items()}
    host_of_ip = {ip: h for h, ip in ips.items()}
    hosts = list(macs)  # in ns-3 node order: pcaps are mesh-<node>-<device>.pcap
    radio_of = {h: k for k, h in enumerate(hosts)}
    frames: list[Frame] = []
    for k in radio_of.values():
        for path in sorted(pcap_dir.glob(f"mesh-{k}-*.pcap")):
            frames.extend(read_pcap(path, k))
    frames.sort(key=lambda f: f.t)
    radio_mac = {k: bytes.fromhex(macs[h].replace(":", "")) for h, k in radio_of.items()}
    flows: dict[tuple[str, str, int, int, int], FlowStats] = {}
    first_tx: dict[tuple[str, str, int, int], float] = {}
    txers: dict[tuple[str, str, int, int], set[bytes]] = defaultdict(set)
    delivered: set[tuple[str, str, int, int]] = set()
    pkt_flow: dict[tuple[str, str, int, int], tuple[str, str, int, int, int]] = {}
    wire_total = 0
    mgmt_bytes = 0
    for f in frames:
        own_tx = f.addr2 is not None and f.addr2 == radio_mac[f.radio]
        if own_tx:
            wire_total += f.length
            if f.ip is None:
                mgmt_bytes += f.length
        if f.ip is None:
            continue
        src, dst, proto, sport, dport, mseq, payload = f.ip
        fk = (src, dst, proto, sport, dport)
        pk = (src, dst, proto, mseq)
        fs = flows.get(fk)
        if fs is None:
            fs = flows[fk] = FlowStats(src, dst, proto, sport, dport)
        if own_tx:
            fs.wire_bytes += f.length
            assert f.addr2 is not None
            txers[pk].add(f.addr2)
            src_host = host_of_ip.get(src)
            if pk not in first_tx and src_host is not None and mac_of.get(f.addr2) == src_host:
                first_tx[pk] = f.t
                pkt_flow[pk] = fk
                fs.sent += 1
                fs.tau.setdefault(int(f.t), 0)
        else:
            dst_host = host_of_ip.get(dst)
            here = hosts[f.radio]
            if (
                pk in first_tx
                and pk not in delivered
                and dst_host is not None
                and here == dst_host
                and f.addr1 == radio_mac[f.radio]
            ):
                delivered.add(pk)
                fs.delivered += 1
                fs.delays.append(f.t - first_tx[pk])
                fs.payload_bytes += payload
                fs.tau[int(first_tx[pk])] = 1
    for pk in delivered:
        flows[pkt_flow[pk]].hops.append(len(txers[pk]))
    rows = [fs.summary() for fs in flows.values() if fs.sent]
    rows.sort(key=lambda r: (-r["sent"], r["flow"]))
    return {
        "frames": len(frames),
        "wire_bytes": wire_total,
        "management_bytes": mgmt_bytes,
        "flows": rows,
    }
