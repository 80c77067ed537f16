"""`python -m mob.robot_client.robot CONFIG.json`: one robot daemon per process (used by the
market demo and the tests; users run `mob robot run`)."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from mob.robot_client.robot.config import DaemonConfig


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        sys.stderr.write("usage: python -m mob.robot_client.robot CONFIG.json\n")
        return 2
    cfg = DaemonConfig.model_validate_json(Path(argv[0]).read_text())
    logging.basicConfig(
        level=logging.INFO,
        format=f"%(asctime)s {cfg.datasheet} %(name)s %(levelname)s %(message)s",
    )
    from mob.robot_client.robot.daemon import run_daemon

    run_daemon(cfg)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
