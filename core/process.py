"""Process helpers shared by every service that runs in the background (localnet, IPFS node,
robot daemons): is a pid still alive, and one process per state directory."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from mob.core.errors import InUseError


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


def hold_lock(path: Path) -> int:
    """Take the exclusive lock on `path` (created if missing) for this process and write our
    pid in it; returns the open descriptor - closing it (or dying, even by kill -9) releases
    the lock. Raises `InUseError` naming the holder's pid when another process has it."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        other = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise InUseError(f"{path.parent} is in use by another process (pid {other})") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    return fd


def lock_holder(path: Path) -> int | None:
    """The pid of the live process holding the `hold_lock` lock on `path` (None: nobody holds
    it; -1: held, pid unreadable). Never takes the lock."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:  # held: the holder wrote its pid
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
        return int(text) if text.isdigit() else -1
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)
