"""Status files of the emulator's processes: JSON, replaced atomically, read by `mob mesh status`."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from mob.core.process import pid_alive

__all__ = ["pid_alive", "read_status", "write_status"]


def write_status(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, sort_keys=True))
    os.replace(tmp, path)


def read_status(path: Path) -> dict[str, Any]:
    """The last status written, or {} when there is none (yet)."""
    try:
        data = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}
