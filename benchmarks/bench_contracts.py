"""Thin runner: `python benchmarks/bench_contracts.py [--seed N] [--bids N]` (= `mob bench contracts`)."""

from __future__ import annotations

import sys

from mob.scripts.cli import app

if __name__ == "__main__":
    app(["bench", "contracts", *sys.argv[1:]])
