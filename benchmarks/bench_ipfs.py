"""Run the map NFT benchmark: `python benchmarks/bench_ipfs.py [--samples N] [--seed S]` (= `mob bench ipfs`)."""

from __future__ import annotations

import sys

from mob.scripts.cli import app

if __name__ == "__main__":
    sys.exit(app(["bench", "ipfs", *sys.argv[1:]]))
