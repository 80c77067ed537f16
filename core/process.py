"""Process helpers shared by every service that runs in the background (localnet, IPFS node,
robot daemons): is a pid still alive?"""

from __future__ import annotations

import os


def pid_alive(pid: int | None) -> bool:
    """True while process `pid` exists and is not a zombie."""
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie child still answers kill(0); look at its state.
    try:
        with open(f"/proc/{pid}/stat") as f:
            # the command name in parentheses may contain spaces: the state follows the last ")"
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True
