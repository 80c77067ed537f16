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
    from mob.core.errors import MobError
    from mob.robot_client.health.failure_policy import Unhealable, classify
    from mob.robot_client.robot.daemon import exit_unhealable, run_daemon

    try:
        run_daemon(cfg)
    except Unhealable as exc:
        return exit_unhealable(exc)
    except MobError as exc:
        fault = classify(exc)
        if fault is not None and not fault.transient:  # a corrupt journal found at start
            return exit_unhealable(Unhealable(fault.reason))
        sys.stderr.write(f"error: {exc}\n")  # bad config, a second daemon: one line, exit 2
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
