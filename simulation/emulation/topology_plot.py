"""Pictures of the emulated mesh over the DEM at chosen moments (thesis Figs 5.7 / 5.17 style):
hosts, radio links coloured by received power (the model's), and the routes in use - the
transmitter -> receiver hops that carried IP data in ns-3's captures around that moment."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .pcap_stats import read_pcap
from .radio_link import build_terrain
from .scenario import MeshScenario


def hops_in_use(
    pcap_dir: Path, macs: dict[str, str], t_from: float, t_to: float
) -> dict[tuple[str, str], int]:
    """(transmitter, receiver) host pairs and how many IP data frames the receiver got over
    that hop in the window (received frames, not attempts: a radio retrying a peer that is
    gone transmits without anyone hearing it)."""
    host_of = {bytes.fromhex(m.replace(":", "")): h for h, m in macs.items()}
    out: dict[tuple[str, str], int] = {}
    for k, host in enumerate(macs):
        for path in sorted(pcap_dir.glob(f"mesh-{k}-*.pcap")):
            for f in read_pcap(path, k):
                if f.ip is None or f.addr2 is None or not (t_from <= f.t <= t_to):
                    continue
                tx = host_of.get(f.addr2)
                if tx is None or tx == host:  # our own transmission, not a reception
                    continue
                out[(tx, host)] = out.get((tx, host), 0) + 1
    return out


def draw_topology(
    scenario: MeshScenario,
    snapshot: dict[str, Any],
    out: Path,
    routes: dict[tuple[str, str], int] | None = None,
    extent_m: float | None = None,
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors

    terrain = build_terrain(scenario.terrain)
    pos: dict[str, list[float]] = snapshot.get("positions", {})
    xs = [p[0] for p in pos.values()] or [0.0]
    ys = [p[1] for p in pos.values()] or [0.0]
    half = extent_m or max(60.0, 1.3 * max(max(map(abs, xs)), max(map(abs, ys))))
    fig, ax = plt.subplots(figsize=(7, 7))
    x0, y0, x1, y1 = terrain.bounds
    h = terrain.heights
    gy, gx = np.gradient(h, terrain.resolution_m)
    shade = 0.5 + 0.5 * (-gx - gy) / np.sqrt(1 + gx**2 + gy**2)  # light from the north-west
    ax.imshow(shade, origin="lower", extent=(x0, x1, y0, y1), cmap="gray", vmin=0, vmax=1)
    ax.imshow(
        np.ma.masked_less(h - h.min(), 0.5),
        origin="lower",
        extent=(x0, x1, y0, y1),
        cmap="copper",
        alpha=0.5,
    )
    norm = colors.Normalize(vmin=scenario.radio.threshold_dbm, vmax=-50.0)
    cmap = matplotlib.colormaps["viridis"]
    for ln in snapshot.get("links", []):
        a, b = pos.get(ln["a"]), pos.get(ln["b"])
        if a is None or b is None or not ln.get("up"):
            continue
        ax.plot(
            [a[0], b[0]],
            [a[1], b[1]],
            color=cmap(norm(ln["rx_dbm"] or -100)),
            lw=5,
            alpha=0.8,
            zorder=2,
            solid_capstyle="round",
        )
    for (t, r), n in (routes or {}).items():
        a, b = pos.get(t), pos.get(r)
        if a is None or b is None:
            continue
        ax.annotate(
            "",
            xy=(b[0], b[1]),
            xytext=(a[0], a[1]),
            zorder=3,
            arrowprops={
                "arrowstyle": "->",
                "color": "red",
                "lw": 1 + min(3.0, n / 50.0),
                "alpha": 0.8,
            },
        )
    roles = {h.name: h.role for h in scenario.hosts}
    for name, p in pos.items():
        marker = {"lander": "s", "relay": "^"}.get(roles.get(name, "robot"), "o")
        ax.plot(p[0], p[1], marker, color="white", mec="black", ms=10, zorder=4)
        ax.annotate(
            name,
            (p[0], p[1]),
            xytext=(6, 6),
            textcoords="offset points",
            color="white",
            fontsize=10,
            weight="bold",
            zorder=5,
        )
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_xlabel("east of the lander, m")
    ax.set_ylabel("north of the lander, m")
    ax.set_title(f"{snapshot.get('label', '')} (t = {snapshot.get('sim_time_s', 0):.1f} s)")
    sm = cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, shrink=0.7, label="received power, dBm (links up)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
