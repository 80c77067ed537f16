"""Tools over the whole market: the demo, market and pricing benchmarks, the allocation chain bridge."""
