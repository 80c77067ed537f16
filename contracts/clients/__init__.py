"""Off-chain clients: the only place that composes transaction groups for the apps."""
