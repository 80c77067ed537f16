"""One process per state directory: `hold_lock` refuses a second holder, `lock_holder` names
the live one without taking the lock, and the kernel releases it with the descriptor."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mob.core.errors import InUseError
from mob.core.process import hold_lock, lock_holder


def test_a_second_holder_is_refused_naming_the_first(tmp_path: Path) -> None:
    lock = tmp_path / "daemon.lock"
    assert lock_holder(lock) is None  # no file yet
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from pathlib import Path; from mob.core.process import hold_lock;"
            f" hold_lock(Path({str(lock)!r})); print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        assert lock_holder(lock) == holder.pid
        with pytest.raises(InUseError, match=f"pid {holder.pid}"):
            hold_lock(lock)
    finally:
        holder.kill()
        holder.wait()
    assert lock_holder(lock) is None  # died: the kernel released it
    fd = hold_lock(lock)
    try:
        assert lock.read_text() == str(os.getpid())
    finally:
        os.close(fd)
