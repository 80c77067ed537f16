"""Market participants: datasheets, cost model, make-or-buy, daemons, transport, maps."""
