"""Network namespaces and tap devices, through iproute2 (`ip`), as root.

Only addresses inside namespaces the emulator creates are ever configured; nothing here routes
to the machine's own interfaces. Every call checks its result and raises `EmulationError`
naming the command, so a half-built mesh is torn down instead of left behind.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import struct
import subprocess
from pathlib import Path

from mob.simulation.errors import EmulationError, EmulationUnavailable

TUNSETIFF = 0x400454CA
IFF_TAP = 0x0002
IFF_NO_PI = 0x1000


def check_available() -> None:
    """Raise `EmulationUnavailable` (with the reason) unless namespaces and taps work here."""
    if os.geteuid() != 0:
        raise EmulationUnavailable("mesh emulation needs root (network namespaces, tap devices)")
    if not Path("/dev/net/tun").exists():
        raise EmulationUnavailable("mesh emulation needs /dev/net/tun (tap devices)")
    if shutil.which("ip") is None:
        raise EmulationUnavailable("mesh emulation needs iproute2's `ip` command")
    probe = f"mobprobe{os.getpid() % 100000}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        raise EmulationUnavailable(f"network namespaces do not work here: {r.stderr.strip()}")
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)


def ip(*args: str, netns: str | None = None, check: bool = True) -> str:
    cmd = ["ip", *(["-n", netns] if netns else []), *args]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if check and r.returncode != 0:
        raise EmulationError(f"{' '.join(cmd)}: {r.stderr.strip() or r.returncode}")
    return r.stdout


def list_netns() -> list[str]:
    out = ip("netns", "list", check=False)
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def add_netns(name: str) -> None:
    ip("netns", "add", name)
    ip("link", "set", "lo", "up", netns=name)


def del_netns(name: str) -> None:
    """Delete a namespace; its processes must be gone first (see `pids_in`)."""
    if name in list_netns():
        ip("netns", "del", name, check=False)


def pids_in(name: str) -> list[int]:
    """Processes whose network namespace is `name` (`ip netns pids`)."""
    out = ip("netns", "pids", name, check=False)
    return [int(p) for p in out.split() if p.isdigit()]


def add_tap(name: str, mac: str | None = None) -> None:
    ip("tuntap", "add", "dev", name, "mode", "tap")
    if mac:
        ip("link", "set", name, "address", mac)


def del_link(name: str) -> None:
    ip("link", "del", name, check=False)


def links() -> list[str]:
    out = ip("-o", "link", "show", check=False)
    return [line.split(":")[1].strip().split("@")[0] for line in out.splitlines() if ":" in line]


def move_and_configure(tap: str, netns: str, new_name: str, cidr: str) -> None:
    """Move a tap (its fd stays open in the emulator) into a host and give it its address."""
    ip("link", "set", tap, "netns", netns)
    ip("link", "set", tap, "name", new_name, netns=netns)
    ip("addr", "add", cidr, "dev", new_name, netns=netns)
    ip("link", "set", new_name, "up", netns=netns)


def mac_of(dev: str, netns: str) -> str:
    out = ip("-o", "link", "show", dev, netns=netns)
    parts = out.split()
    return parts[parts.index("link/ether") + 1]


def static_neighbour(netns: str, dev: str, peer_ip: str, peer_mac: str) -> None:
    """A permanent ARP entry: a point-to-point link with seconds of delay cannot resolve
    addresses (Linux gives up after ~3 s of unanswered ARP probes: "no route to host")."""
    ip("neigh", "replace", peer_ip, "lladdr", peer_mac, "dev", dev, "nud", "permanent", netns=netns)


def open_tap(name: str) -> int:
    """Create (or attach to) tap `name` and return its fd (frames without packet info)."""
    fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
    try:
        fcntl.ioctl(fd, TUNSETIFF, struct.pack("16sH", name.encode(), IFF_TAP | IFF_NO_PI))
    except OSError as exc:
        os.close(fd)
        raise EmulationError(f"tap {name}: {exc}") from exc
    return fd


def exec_argv(netns: str, argv: list[str]) -> list[str]:
    """The argv that runs `argv` inside host namespace `netns`."""
    return ["ip", "netns", "exec", netns, *argv]
