"""The customer: ordering a task end to end (Algorithm 2, journalled)."""
