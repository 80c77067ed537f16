"""Where mob keeps its data: one base directory for every service (localnet, IPFS, robots,
orders), so that they always land in the same tree."""

from __future__ import annotations

import os
from pathlib import Path


def mob_home() -> Path:
    """Base data directory: $MOB_HOME, else $XDG_DATA_HOME/mob, else ~/.local/share/mob."""
    if os.environ.get("MOB_HOME"):
        return Path(os.environ["MOB_HOME"]).expanduser()
    xdg = os.environ.get("XDG_DATA_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".local" / "share"
    return base / "mob"
