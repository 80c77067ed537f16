"""Contract tools: build, ABI argument audit, opcode budget, benchmarks, solvency, tealer."""
