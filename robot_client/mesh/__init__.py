"""Mesh transport: signed Zenoh messages between the market's participants."""
