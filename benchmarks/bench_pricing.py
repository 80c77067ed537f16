"""Thin runner: `python benchmarks/bench_pricing.py [--robots R] [--tasks T] [--seed S]` (same as
`mob bench pricing`)."""

from __future__ import annotations

import sys

from mob.scripts.cli import app

if __name__ == "__main__":
    sys.exit(app(["bench", "pricing", *sys.argv[1:]]))
