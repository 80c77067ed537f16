"""Thin runner: `python benchmarks/bench_sim.py [--seed S] [--max-robots N]` (same as
`mob bench sim`)."""

from __future__ import annotations

import argparse
import json

from mob.simulation.bench import run_bench


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-robots", type=int, default=1000)
    a = p.parse_args()
    print(json.dumps(run_bench(a.seed, a.max_robots).model_dump(), indent=2))


if __name__ == "__main__":
    main()
