"""Run the localnet benchmark: `python benchmarks/bench_localnet.py [--seed S]` (= `mob bench localnet`)."""

from __future__ import annotations

import sys

from mob.scripts.cli import app

if __name__ == "__main__":
    sys.exit(app(["bench", "localnet", *sys.argv[1:]]))
