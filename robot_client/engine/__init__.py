"""The make-or-buy engine, pure (no I/O): tasks, datasheets, cost model, Algorithms 1 and 2's pricing."""
