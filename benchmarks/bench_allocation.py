"""Thin runner: `python benchmarks/bench_allocation.py [--seed S] [--scenarios N]` (same as
`mob bench allocation --json`)."""

from __future__ import annotations

import argparse
import json

from mob.simulation.allocation.bench import run_bench


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenarios", type=int, default=3)
    a = p.parse_args()
    print(json.dumps(run_bench(a.seed, a.scenarios).model_dump(), indent=2))


if __name__ == "__main__":
    main()
