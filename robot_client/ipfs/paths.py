"""Where an embedded IPFS node keeps its data and publishes its RPC address: read by the
client (to find the node) and written by the node, so neither imports the other."""

from __future__ import annotations

from pathlib import Path

from mob.core.settings import mob_home

#: The file in a node's data dir that holds its RPC URL while it runs.
API_FILE = "api"


def default_data_dir() -> Path:
    return mob_home() / "ipfs"


def read_api_file(data_dir: Path) -> str | None:
    """The RPC URL of a node started under `data_dir`, if its api file exists."""
    path = Path(data_dir) / API_FILE
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return text or None
