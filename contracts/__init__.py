"""Smart contracts (PyTeal + Beaker) of the mob market and their typed clients."""
