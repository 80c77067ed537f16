"""On-chain programs (PyTeal + Beaker): the Template auction and the Job escrow."""
